"""Covariance functions for the preference GP, pure numpy.

Both kernels compute distances in a *kernel space* given by an affine map of the raw
parameters, ``z = (x - offset) / scale``:

* ``space="unit"`` (the product default): each coordinate of the safe bounds is mapped
  to [0, 1], so ``theta`` means the same smoothness for a % coordinate as for an Nm one;
* ``space="raw"``: ``z = x``, theta applies to raw units (%, Nm), as the paper states its
  ``theta = 0.1`` (its toy example uses x in [-10, 10]^4 directly).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def _sqdist(a: Array, b: Array) -> Array:
    d = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    return np.maximum(d, 0.0)


@dataclass(frozen=True)
class KernelSpace:
    """Affine map ``z = (x - offset) / scale`` into the space where theta applies."""

    offset: Array
    scale: Array

    @classmethod
    def for_bounds(cls, bounds: Array, space: str) -> KernelSpace:
        bounds = np.asarray(bounds, dtype=float)
        if space == "unit":
            return cls(bounds[:, 0].copy(), bounds[:, 1] - bounds[:, 0])
        if space == "raw":
            return cls(np.zeros(len(bounds)), np.ones(len(bounds)))
        raise ValueError(f"kernel space must be 'unit' or 'raw', got {space!r}")

    def __call__(self, x: Array) -> Array:
        return (np.atleast_2d(x) - self.offset) / self.scale


class RBF:
    """Plain squared-exponential ``k(xi, xj) = exp(-theta |zi - zj|^2)``; ``k(x, x) = 1``."""

    def __init__(self, theta: float, space: KernelSpace) -> None:
        if not theta > 0:
            raise ValueError(f"theta must be > 0, got {theta}")
        self.theta = float(theta)
        self.space = space

    def __call__(self, xa: Array, xb: Array) -> Array:
        return np.exp(-self.theta * _sqdist(self.space(xa), self.space(xb)))

    def distances(self, x: Array) -> tuple[Array, ...]:
        """What :meth:`gram` needs of the points ``x`` and not of theta (squared distances)."""
        z = self.space(x)
        return (_sqdist(z, z),)

    def gram(self, parts: tuple[Array, ...]) -> Array:
        """``k(x, x)`` from :meth:`distances`: one pass per theta on a grid of them."""
        return np.exp(-self.theta * parts[0])

    def diag(self, x: Array) -> Array:
        return np.ones(np.atleast_2d(x).shape[0])

    def with_theta(self, theta: float) -> RBF:
        """The same kernel with another ``theta`` (inverse squared length scale, kernel space)."""
        return RBF(theta, self.space)


class AnchoredRBF(RBF):
    """The paper's modified RBF (eq. 4), anchored at the initial point ``x0``.

    ``k(xi, xj) = exp(-theta|xi-xj|^2) - exp(-theta|xi-x0|^2 - theta|xj-x0|^2)``: the GP of
    the latent utility is pinned to ``f(x0) = 0`` (variance 0 at the anchor), so the model
    learns utility *relative to the initial profile*. Preferences only carry differences,
    so this removes the unidentifiable constant offset.
    """

    def __init__(self, theta: float, space: KernelSpace, anchor: Array) -> None:
        super().__init__(theta, space)
        self.anchor = np.asarray(anchor, dtype=float).reshape(1, -1)

    def _to_anchor(self, x: Array) -> Array:
        return _sqdist(self.space(x), self.space(self.anchor))[:, 0]

    def __call__(self, xa: Array, xb: Array) -> Array:
        da, db = self._to_anchor(xa), self._to_anchor(xb)
        return super().__call__(xa, xb) - np.exp(-self.theta * (da[:, None] + db[None, :]))

    def distances(self, x: Array) -> tuple[Array, ...]:
        d0 = self._to_anchor(x)
        return super().distances(x) + (d0[:, None] + d0[None, :],)

    def gram(self, parts: tuple[Array, ...]) -> Array:
        return np.exp(-self.theta * parts[0]) - np.exp(-self.theta * parts[1])

    def diag(self, x: Array) -> Array:
        return 1.0 - np.exp(-2.0 * self.theta * self._to_anchor(x))

    def with_theta(self, theta: float) -> AnchoredRBF:
        return AnchoredRBF(theta, self.space, self.anchor[0])
