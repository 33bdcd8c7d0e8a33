"""Acquisition: the paper's pair of upper confidence bounds with decaying betas (eq. 13)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]


def decayed_beta(beta0: float, gamma: float, t: int) -> float:
    """``beta_t = gamma^t beta_0`` (eq. decay)."""
    return float(beta0 * gamma**t)


def ucb(mean: Array, var: Array, beta: float) -> Array:
    """``m(x) + sqrt(beta) c(x)`` (eq. 12)."""
    return mean + np.sqrt(beta) * np.sqrt(np.maximum(var, 0.0))


def select_pair(mean: Array, var: Array, beta0: float, beta1: float, exclude_same_as: Mask | None = None) -> tuple[int, int]:
    """Indices of ``x_{t,0}`` (UCB with ``beta0``) and ``x_{t,1}`` (UCB with ``beta1``).

    ``x_{t,1}`` is never the candidate chosen for ``x_{t,0}``; pass ``exclude_same_as``
    (a boolean mask) to also rule out candidates identical to it.
    """
    i0 = int(np.argmax(ucb(mean, var, beta0)))
    s1 = ucb(mean, var, beta1)
    s1[i0] = -np.inf
    if exclude_same_as is not None:
        s1[exclude_same_as] = -np.inf
    return i0, int(np.argmax(s1))
