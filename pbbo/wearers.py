"""Simulated wearers: a hidden ideal profile, a felt cost, probit noise and a JND.

A wearer compares what it *felt* over a trial: a torque curve against phase (desired
curves in the algorithm benchmark; the delivered interaction torque in a simulated
session). Its utility is minus a felt cost in Nm, so the noise and the just-noticeable
difference are in Nm too:

* ``P(prefer A) = Phi((u_A - u_B) / noise_nm)``, then
* a noisy difference below ``jnd_nm`` is answered "no preference" (0).

Kinds (``kind=``): ``rmse`` (plain RMS distance to the ideal curve), ``phase_weighted``
(more sensitive around push-off and early swing, 45-75 % of the cycle), ``comfort``
(RMS plus a penalty on peak torque above a comfort limit), ``bimodal`` (two acceptable
ideals, the nearer counts).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared.profile_curve import torque_curves

Array = NDArray[np.float64]
PHASE_GRID = np.linspace(0.0, 100.0, 101)
#: Where the paper's optimized parameters fell across its five subjects (a in %, b in Nm).
PAPER_OPTIMA = np.array([[5, 25], [2, 8], [27, 45], [0, 3], [50, 80], [-12, -8]], dtype=float)
KINDS = ("rmse", "phase_weighted", "comfort", "bimodal")


def draw_ideal(rng: np.random.Generator, ranges: Array = PAPER_OPTIMA) -> Array:
    return ranges[:, 0] + (ranges[:, 1] - ranges[:, 0]) * rng.random(len(ranges))


@dataclass
class SimulatedWearer:
    """A wearer with hidden ideal profile(s). ``seed`` drives its vote noise."""

    ideal: Array
    kind: str = "rmse"
    noise_nm: float = 0.3
    jnd_nm: float = 0.15
    comfort_peak_nm: float = 11.0
    comfort_weight: float = 0.3
    second_ideal: Array | None = None
    seed: int = 0
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"wearer kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "bimodal" and self.second_ideal is None:
            raise ValueError("a bimodal wearer needs second_ideal")
        self.rng = np.random.default_rng(self.seed)
        w = np.ones_like(PHASE_GRID)
        if self.kind == "phase_weighted":
            w = 1.0 + 2.0 * np.exp(-(((PHASE_GRID - 60.0) / 15.0) ** 2))
        self._w = w / w.mean()
        ideals = [self.ideal] + ([self.second_ideal] if self.kind == "bimodal" else [])
        self._ideal_curves = torque_curves(np.array(ideals), PHASE_GRID)

    @classmethod
    def random(cls, seed: int, kind: str = "rmse", **kw: float) -> SimulatedWearer:
        rng = np.random.default_rng([seed, 7])
        second = draw_ideal(rng) if kind == "bimodal" else None
        return cls(ideal=draw_ideal(rng), kind=kind, second_ideal=second, seed=seed, **kw)

    def cost_of_curves(self, curves: ArrayLike, phase: ArrayLike = PHASE_GRID) -> Array:
        """Felt cost (Nm) of curves (n, p) sampled at ``phase`` (p,) %."""
        c = np.atleast_2d(np.asarray(curves, dtype=float))
        ph = np.asarray(phase, dtype=float)
        if not np.array_equal(ph, PHASE_GRID):
            c = np.array([np.interp(PHASE_GRID, ph, row, period=100.0) for row in c])
        d = c[:, None, :] - self._ideal_curves[None, :, :]
        cost = np.sqrt((self._w * d * d).mean(axis=2)).min(axis=1)
        if self.kind == "comfort":
            peak = np.abs(c).max(axis=1)
            cost = cost + self.comfort_weight * np.maximum(peak - self.comfort_peak_nm, 0.0)
        return cost

    def utility(self, xs: ArrayLike) -> Array:
        """True utility (minus felt cost, Nm) of parameter sets (n, 6)."""
        return -self.cost_of_curves(torque_curves(np.atleast_2d(xs), PHASE_GRID))

    def vote_curves(self, curve_a: ArrayLike, curve_b: ArrayLike, phase: ArrayLike = PHASE_GRID) -> int:
        """+1 A preferred, -1 B preferred, 0 no preference, from what was felt."""
        ua, ub = -self.cost_of_curves(np.vstack([curve_a, curve_b]), phase)
        diff = ua - ub + self.noise_nm * self.rng.standard_normal()
        if abs(diff) < self.jnd_nm:
            return 0
        return 1 if diff > 0 else -1

    def vote(self, x_a: ArrayLike, x_b: ArrayLike) -> int:
        """Vote on two parameter sets by their desired curves."""
        curves = torque_curves(np.vstack([x_a, x_b]), PHASE_GRID)
        return self.vote_curves(curves[0], curves[1])

    @property
    def best_utility(self) -> float:
        return float(self.utility(np.atleast_2d(self.ideal))[0])
