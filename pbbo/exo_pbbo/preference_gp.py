"""Preference Gaussian process with a Laplace posterior (paper eqs. 7-11, Appendix A).

The MAP of eq. 8, ``min_f  -sum_k log Phi(z_k) + 1/2 f^T Sigma^-1 f``, is found by Newton's
method with the analytic gradient ``Sigma^-1 f + G`` and Hessian ``Sigma^-1 + W`` of
Appendix A. The iteration is written so that ``Sigma`` is never inverted: the Newton
update ``f <- (Sigma^-1 + W)^-1 (W f + grad log p)`` lies in the span ``f = Sigma A^T beta``
(``A`` the vote difference matrix of :mod:`exo_pbbo.likelihood`), and with the Woodbury
identity every solve is with ``B = I + S^1/2 A Sigma A^T S^1/2`` (m x m, eigenvalues >= 1,
``S`` the per-vote curvature). That keeps the fit exact and stable for duplicate points,
the anchored kernel's zero row at x0, 50 identical votes or contradictory ones.

Prediction (eq. 11). Variance: ``c^2 = k** - k^T (Sigma + W^-1)^-1 k`` as in the paper,
evaluated through ``B``. Mean: the Laplace predictive mean ``m = k^T Sigma^-1 mu_pos``
(= ``k^T A^T beta``), which reproduces the posterior mean at the observed points. The paper
prints ``k^T (Sigma + sigma_n^2 I)^-1 mu``, a shrunk variant that disagrees with its own
mu at the data; we use the standard form and note the choice here.

Evidence. After a fit, :attr:`PreferenceGP.log_evidence` is the Laplace approximation of
the log marginal likelihood of the votes, ``-psi(f_hat) - 1/2 log|B|`` (``psi`` the
objective of eq. 8 at the MAP), which :mod:`exo_pbbo.hyperparameters` compares across
lengthscales and noise levels.

Vote weights. A vote may carry a noise multiplier ``scale`` (its probit noise is
``scale * sigma_n``): votes transported from another walking speed
(:mod:`exo_pbbo.speed_prior`) count as softer evidence than the wearer's own votes today.
"""

from __future__ import annotations

from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import cho_solve, cholesky, solve_triangular

from exo_pbbo.kernels import RBF
from exo_pbbo.likelihood import ProbitPreferenceLikelihood

Array = NDArray[np.float64]


class PreferenceGP:
    """Latent-utility GP fitted to pairwise votes. Add votes, then :meth:`fit`.

    Points are stored once each (an identical parameter vector seen again reuses its
    column), votes as index pairs with ``pref`` in {+1, -1}; "no preference" is
    added by the caller as two opposite votes (the paper's rule).
    """

    def __init__(self, kernel: RBF, likelihood: ProbitPreferenceLikelihood, max_newton: int = 100) -> None:
        self.kernel = kernel
        self.likelihood = likelihood
        self.max_newton = max_newton
        self._points: list[Array] = []
        self._index: dict[bytes, int] = {}
        self._i0: list[int] = []
        self._i1: list[int] = []
        self._prefs: list[float] = []
        self._scales: list[float] = []
        self._distances: tuple[Array, ...] | None = None
        self._beta = np.zeros(0)
        self._fitted = False
        self.newton_iterations = 0

    # --- data -------------------------------------------------------------------
    def _point_index(self, x: Array) -> int:
        key = np.ascontiguousarray(x, dtype=float).tobytes()
        idx = self._index.get(key)
        if idx is None:
            idx = len(self._points)
            self._points.append(np.array(x, dtype=float))
            self._index[key] = idx
        return idx

    def add_vote(self, x0: ArrayLike, x1: ArrayLike, pref: int, scale: float = 1.0) -> None:
        """One vote: ``pref=+1`` means x0 was preferred, ``-1`` means x1 was.

        ``scale`` (> 0, dimensionless) multiplies this vote's probit noise ``sigma_n``.
        """
        if pref not in (1, -1):
            raise ValueError(f"a GP vote must be +1 or -1, got {pref!r}")
        if not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
            raise ValueError(f"a vote's noise scale must be a finite number > 0, got {scale!r}")
        self._i0.append(self._point_index(np.asarray(x0, dtype=float)))
        self._i1.append(self._point_index(np.asarray(x1, dtype=float)))
        self._prefs.append(float(pref))
        self._scales.append(float(scale))
        self._fitted = False

    def with_hyperparameters(self, kernel: RBF, likelihood: ProbitPreferenceLikelihood) -> PreferenceGP:
        """A GP over the same points and votes with another kernel and likelihood (not yet fitted)."""
        gp = PreferenceGP(kernel, likelihood, self.max_newton)
        gp._points = list(self._points)
        gp._index = dict(self._index)
        gp._i0, gp._i1 = list(self._i0), list(self._i1)
        gp._prefs, gp._scales = list(self._prefs), list(self._scales)
        gp._distances = self._kernel_distances()  # shared: the points are the same
        return gp

    def without_votes(self, drop: set[int]) -> PreferenceGP:
        """A GP over the same points without the votes numbered in ``drop`` (not yet fitted)."""
        gp = PreferenceGP(self.kernel, self.likelihood, self.max_newton)
        gp._points, gp._index = list(self._points), dict(self._index)
        keep = [k for k in range(self.n_votes) if k not in drop]
        gp._i0, gp._i1 = [self._i0[k] for k in keep], [self._i1[k] for k in keep]
        gp._prefs, gp._scales = [self._prefs[k] for k in keep], [self._scales[k] for k in keep]
        gp._distances = self._kernel_distances()
        return gp

    def with_scaled_votes(self, first_n: int, factor: float) -> PreferenceGP:
        """A GP over the same points and votes with the noise of votes ``0 .. first_n-1`` times ``factor`` (> 0)."""
        if not (np.isfinite(factor) and factor > 0):
            raise ValueError(f"a noise factor must be a finite number > 0, got {factor!r}")
        gp = self.with_hyperparameters(self.kernel, self.likelihood)
        gp._scales = [s * factor if k < first_n else s for k, s in enumerate(self._scales)]
        return gp

    def vote_points(self, k: int) -> tuple[Array, Array]:
        """The two points of vote ``k``."""
        return self._points[self._i0[k]], self._points[self._i1[k]]

    def _kernel_distances(self) -> tuple[Array, ...]:
        if self._distances is None or self._distances[0].shape[0] != len(self._points):
            self._distances = self.kernel.distances(self.points)
        return self._distances

    @property
    def points(self) -> Array:
        """Distinct observed points, shape (N, d)."""
        return np.array(self._points) if self._points else np.zeros((0, len(self.kernel.space.offset)))

    @property
    def n_votes(self) -> int:
        return len(self._prefs)

    # --- fit ----------------------------------------------------------------------
    def _design_cross(self, k_cols: Array) -> Array:
        """``A k`` for kernel columns ``k_cols`` of shape (N, n) -> (m, n)."""
        i0, i1 = np.array(self._i0), np.array(self._i1)
        c = np.array(self._prefs) / (np.sqrt(2.0) * self.likelihood.sigma_n * np.array(self._scales))
        return c[:, None] * (k_cols[i0] - k_cols[i1])

    def fit(self, start: Array | None = None) -> PreferenceGP:
        """MAP by damped Newton (Appendix A); cached until a vote is added.

        ``start``: initial ``beta`` (one value per vote), e.g. the solution of a neighbouring
        hyperparameter; the default starts from zero, so the fit is a function of the votes.
        """
        if self._fitted:
            return self
        m = self.n_votes
        self._K = self.kernel.gram(self._kernel_distances()) if m else np.zeros((0, 0))
        if m == 0:
            self._beta = np.zeros(0)
            self._Kz = np.zeros((0, 0))
            self._fitted = True
            self._finish(np.zeros(0))
            return self
        AK = self._design_cross(self._K)  # (m, N) = A Sigma
        Kz = self._design_cross(AK.T)  # (m, m) = A Sigma A^T
        Kz = 0.5 * (Kz + Kz.T)
        self._AK, self._Kz = AK, Kz
        # From zero unless the caller gives a start computed from the same votes: the fit is
        # then a function of the votes alone, and a replayed session reproduces it bit for bit.
        beta = np.zeros(m) if start is None or len(start) != m else np.array(start, dtype=float)
        lik = self.likelihood

        def objective(b: Array) -> float:
            z = Kz @ b
            return -lik.log_lik(z) + 0.5 * float(b @ z)

        psi = objective(beta)
        self.newton_iterations = 0
        for _ in range(self.max_newton):
            self.newton_iterations += 1
            z = Kz @ beta
            r = lik.dlog_dz(z)
            s = lik.neg_d2log_dz2(z)
            sq = np.sqrt(s)
            B = np.eye(m) + sq[:, None] * Kz * sq[None, :]
            L = cholesky(B, lower=True, check_finite=False)
            c = s * z + r
            target = c - sq * cho_solve((L, True), sq * (Kz @ c), check_finite=False)
            step = target - beta
            t = 1.0
            new_psi = objective(beta + step)
            while new_psi > psi + 1e-12 and t > 1e-6:  # backtracking keeps Newton monotone
                t *= 0.5
                new_psi = objective(beta + t * step)
            beta = beta + t * step
            done = abs(psi - new_psi) < 1e-10 * max(1.0, abs(psi))
            psi = new_psi
            if done:
                break
        self._beta = beta
        self._fitted = True
        self._finish(beta)
        return self

    def _finish(self, beta: Array) -> None:
        m = len(beta)
        if m == 0:
            self._L = np.zeros((0, 0))
            self._sq = np.zeros(0)
            self.mu = np.zeros(len(self._points))
            self.neg_log_posterior = 0.0
            self.log_evidence = 0.0
            return
        z = self._Kz @ beta
        self._sq = np.sqrt(self.likelihood.neg_d2log_dz2(z))
        B = np.eye(m) + self._sq[:, None] * self._Kz * self._sq[None, :]
        self._L = cholesky(B, lower=True, check_finite=False)
        self.mu = self._AK.T @ beta  # posterior mean mu_pos at the observed points
        self.neg_log_posterior = -self.likelihood.log_lik(z) + 0.5 * float(beta @ z)
        self.log_evidence = -self.neg_log_posterior - float(np.sum(np.log(np.diag(self._L))))

    @property
    def beta(self) -> Array:
        """The fitted ``beta`` (``f = Sigma A^T beta``), one value per vote."""
        self.fit()
        return self._beta.copy()

    # --- prediction ---------------------------------------------------------------
    @overload
    def predict(self, x: ArrayLike, return_var: Literal[True] = True) -> tuple[Array, Array]: ...
    @overload
    def predict(self, x: ArrayLike, return_var: Literal[False]) -> tuple[Array, None]: ...
    def predict(self, x: ArrayLike, return_var: bool = True) -> tuple[Array, Array | None]:
        """Predictive mean and variance of the latent utility at ``x`` (n, d) (eq. 11)."""
        self.fit()
        x = np.atleast_2d(np.asarray(x, dtype=float))
        prior = self.kernel.diag(x)
        if self.n_votes == 0:
            return np.zeros(len(x)), (prior if return_var else None)
        kx = self.kernel(self.points, x)  # (N, n)
        akx = self._design_cross(kx)  # (m, n)
        mean = akx.T @ self._beta
        if not return_var:
            return mean, None
        v = solve_triangular(self._L, self._sq[:, None] * akx, lower=True, check_finite=False)
        var = np.maximum(prior - np.einsum("ij,ij->j", v, v), 0.0)
        return mean, var

    def predict_joint(self, x: ArrayLike) -> tuple[Array, Array]:
        """Predictive mean (n,) and full covariance (n, n) of the latent utility at ``x`` (n, d).

        For a few points (the cost is that of :meth:`predict` plus an n x n product)."""
        self.fit()
        x = np.atleast_2d(np.asarray(x, dtype=float))
        prior = self.kernel(x, x)
        if self.n_votes == 0:
            return np.zeros(len(x)), prior
        akx = self._design_cross(self.kernel(self.points, x))
        v = solve_triangular(self._L, self._sq[:, None] * akx, lower=True, check_finite=False)
        return akx.T @ self._beta, prior - v.T @ v

    def predict_cross(self, x: ArrayLike, y: ArrayLike) -> Array:
        """Posterior covariance (len(x), len(y)) of the latent utility between ``x`` and ``y``."""
        self.fit()
        x = np.atleast_2d(np.asarray(x, dtype=float))
        y = np.atleast_2d(np.asarray(y, dtype=float))
        prior = self.kernel(x, y)
        if self.n_votes == 0:
            return prior
        vx = solve_triangular(self._L, self._sq[:, None] * self._design_cross(self.kernel(self.points, x)), lower=True, check_finite=False)
        vy = solve_triangular(self._L, self._sq[:, None] * self._design_cross(self.kernel(self.points, y)), lower=True, check_finite=False)
        return prior - vx.T @ vy

    # --- derivatives (for tests and diagnostics) -------------------------------------
    def objective_f(self, f: Array) -> tuple[float, Array, Array]:
        """Eq. 8 in f-space with its gradient and Hessian (Appendix A); needs Sigma invertible."""
        prefs = np.array(self._prefs) / np.array(self._scales)
        A = self.likelihood.design(np.array(self._i0), np.array(self._i1), prefs, len(self._points))
        K = self.kernel(self.points, self.points)
        Kinv = np.linalg.inv(K)
        z = A @ f
        val = -self.likelihood.log_lik(z) + 0.5 * f @ Kinv @ f
        grad = Kinv @ f - A.T @ self.likelihood.dlog_dz(z)
        hess = Kinv + A.T @ (self.likelihood.neg_d2log_dz2(z)[:, None] * A)
        return float(val), grad, hess
