"""The probit preference likelihood (paper eqs. 5-6, Appendix A), pure numpy/scipy.

For vote ``k`` on the pair ``(x_k0, x_k1)`` with ``p_k = +1`` (x_k0 preferred) or ``-1``,
``z_k = p_k (f(x_k0) - f(x_k1)) / (sqrt(2) sigma_n)`` and ``P = Phi(z_k)``. Written with a
difference matrix ``A`` (one row per vote, +1 at x_k0's column and -1 at x_k1's, scaled
by ``p_k / (sqrt(2) sigma_n)``) so that ``z = A f``. Everything goes through
``log_ndtr``, so no vote, however contradicted, overflows or gives NaN.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.special import log_ndtr

Array = NDArray[np.float64]
_LOG_SQRT_2PI = 0.5 * np.log(2.0 * np.pi)


def inverse_mills(z: Array) -> Array:
    """``phi(z) / Phi(z)``, stable for very negative z (where it tends to -z)."""
    return np.exp(-0.5 * z * z - _LOG_SQRT_2PI - log_ndtr(z))


class ProbitPreferenceLikelihood:
    """``P(x0 > x1 | f) = Phi((f(x0) - f(x1)) / (sqrt(2) sigma_n))``."""

    def __init__(self, sigma_n: float) -> None:
        if not sigma_n > 0:
            raise ValueError(f"sigma_n must be > 0, got {sigma_n}")
        self.sigma_n = float(sigma_n)

    def with_sigma(self, sigma_n: float) -> ProbitPreferenceLikelihood:
        """The same likelihood with another noise ``sigma_n`` (latent-utility units)."""
        return ProbitPreferenceLikelihood(sigma_n)

    def design(self, i0: NDArray[np.int64], i1: NDArray[np.int64], prefs: Array, n_points: int) -> Array:
        """The (m, n_points) matrix ``A`` with ``z = A f``."""
        m = len(prefs)
        a = np.zeros((m, n_points))
        c = np.asarray(prefs, dtype=float) / (np.sqrt(2.0) * self.sigma_n)
        rows = np.arange(m)
        np.add.at(a, (rows, i0), c)
        np.add.at(a, (rows, i1), -c)
        return a

    @staticmethod
    def log_lik(z: Array) -> float:
        """``sum_k log Phi(z_k)``."""
        return float(np.sum(log_ndtr(z)))

    @staticmethod
    def dlog_dz(z: Array) -> Array:
        """First derivative of ``log Phi`` at z (positive)."""
        return inverse_mills(z)

    @staticmethod
    def neg_d2log_dz2(z: Array) -> Array:
        """``-d^2 log Phi / dz^2 = r (z + r)`` with ``r = phi/Phi``; always in (0, 1]."""
        r = inverse_mills(z)
        return np.clip(r * (z + r), 1e-12, 1.0)
