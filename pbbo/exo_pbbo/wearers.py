"""Simulated wearers: hidden ideal profile(s), a felt cost, probit noise and a JND.

A wearer compares what it *felt* over a trial: a torque curve against phase (desired
curves in the algorithm benchmark; the delivered interaction torque in a simulated
session). Its utility is minus a felt cost in Nm, so the noise and the just-noticeable
difference are in Nm too:

* with probability ``lapse`` the answer is a coin flip (A or B), otherwise
* ``P(prefer A) = Phi((u_A - u_B) / noise_nm)``, and
* a noisy difference below ``jnd_nm`` is answered "no preference" (0).

The kinds (``kind=``, :data:`KIND_SPECS`) differ in how the cost is measured and in how
the wearer answers. They are split **by kind** into :data:`TUNING_KINDS`, the only ones
the optimizer's defaults may be tuned on, and :data:`HELD_OUT_KINDS`, on which results are
reported; whole categories (asymmetric tolerance, aversion to fast torque changes, drift,
frequent "no preference") appear only in the held-out set.

Speed: :class:`SpeedTrend` moves a wearer's ideal smoothly (linearly, plus a small
curvature) with walking speed, as the paper's optimized profiles do (larger flexion
and extension torques at higher speeds); :meth:`SimulatedWearer.at_speed` gives the same
wearer at another speed.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from exo_protocol.profile_curve import torque_curves
from exo_protocol.safe_bounds import SafeBounds

Array = NDArray[np.float64]
PHASE_GRID = np.linspace(0.0, 100.0, 101)
#: Where the paper's optimized parameters fell across its five subjects (a in %, b in Nm).
PAPER_OPTIMA = np.array([[5, 25], [2, 8], [27, 45], [0, 3], [50, 80], [-12, -8]], dtype=float)
#: Ideals are drawn uniformly in the safe box shrunk by this share of each range on each side.
IDEAL_MARGIN = 0.05


@dataclass(frozen=True)
class KindSpec:
    """How a kind of wearer measures the felt cost (Nm) and answers.

    ``norm_p``: the cost is ``(mean_phase w |d|^p)^(1/p)`` of the curve difference ``d``
    (Nm), with the phase weighting ``w`` a bump of height ``weight_gain`` centred at
    ``weight_centre_pct`` (width ``weight_width_pct``), normalised to mean 1.
    ``over_gain``/``under_gain`` scale ``d`` where the curve gives more/less torque than
    the ideal in the ideal's direction. ``peak_weight`` (Nm per Nm) adds the peak flexion
    or extension torque beyond the ideal's own (plus ``peak_slack_nm``); ``rate_weight``
    (Nm per Nm/%) adds the steepest torque change beyond the ideal's steepest.
    ``drift_share``: the ideal moves by this share of each safe range over
    ``drift_votes`` votes, in a random direction.
    """

    norm_p: float = 2.0
    weight_centre_pct: float = 50.0
    weight_width_pct: float = 15.0
    weight_gain: float = 0.0
    over_gain: float = 1.0
    under_gain: float = 1.0
    peak_weight: float = 0.0
    peak_slack_nm: float = 0.5
    rate_weight: float = 0.0
    bimodal: bool = False
    noise_nm: float = 0.3
    jnd_nm: float = 0.15
    lapse: float = 0.0
    drift_share: float = 0.0
    drift_votes: int = 20
    summary: str = ""


KIND_SPECS: dict[str, KindSpec] = {
    # tuning set
    "rmse": KindSpec(summary="RMS distance to one ideal curve"),
    "phase_weighted": KindSpec(weight_gain=2.0, weight_centre_pct=60.0, summary="RMS, 3x as sensitive around push-off (45-75 %)"),
    "peak_averse": KindSpec(peak_weight=0.6, summary="RMS plus dislike of peak torque beyond the ideal's"),
    "bimodal": KindSpec(bimodal=True, summary="two acceptable ideals, the nearer counts"),
    "inconsistent": KindSpec(noise_nm=0.7, lapse=0.1, summary="RMS, 0.7 Nm noise and 10 % random answers"),
    # held-out set
    "l1_early": KindSpec(
        norm_p=1.0,
        weight_gain=2.0,
        weight_centre_pct=15.0,
        weight_width_pct=12.0,
        summary="mean absolute distance, 3x as sensitive in early stance (5-25 %)",
    ),  # fmt: skip
    "worst_phase": KindSpec(norm_p=6.0, summary="L6 norm: the phase that feels worst dominates"),
    "rate_averse": KindSpec(rate_weight=3.0, summary="RMS plus dislike of torque changes steeper than the ideal's"),
    "asymmetric": KindSpec(over_gain=2.0, under_gain=0.6, summary="too much torque costs 3.3x as much as too little"),
    "drifting": KindSpec(drift_share=0.15, summary="ideal drifts 15 % of each range over a 20-vote session"),
    "indifferent": KindSpec(jnd_nm=0.6, summary="RMS, answers 'no preference' below 0.6 Nm"),
}
TUNING_KINDS: tuple[str, ...] = ("rmse", "phase_weighted", "peak_averse", "bimodal", "inconsistent")
HELD_OUT_KINDS: tuple[str, ...] = ("l1_early", "worst_phase", "rate_averse", "asymmetric", "drifting", "indifferent")
KINDS: tuple[str, ...] = TUNING_KINDS + HELD_OUT_KINDS
WEARER_SETS: dict[str, tuple[str, ...]] = {"tuning": TUNING_KINDS, "held-out": HELD_OUT_KINDS}
#: Each set's wearer seeds start here: different seeds too, not only different kinds.
SET_SEED_OFFSET: dict[str, int] = {"tuning": 0, "held-out": 100_000}


def draw_ideal(rng: np.random.Generator, ranges: Array | None = None, margin: float = IDEAL_MARGIN) -> Array:
    """A parameter vector uniform in ``ranges`` (d, 2; default the safe box) shrunk by ``margin``."""
    r = SafeBounds().array() if ranges is None else np.asarray(ranges, dtype=float)
    lo = r[:, 0] + margin * (r[:, 1] - r[:, 0])
    hi = r[:, 1] - margin * (r[:, 1] - r[:, 0])
    return lo + (hi - lo) * rng.random(len(r))


@dataclass(frozen=True)
class SpeedTrend:
    """How a wearer's ideal changes with walking speed ``v`` (m/s) around ``v_ref``.

    ``ideal(v) = ideal(v_ref) + slope (v - v_ref) + curvature (v - v_ref)^2``, per parameter
    (units of the parameter per m/s and per (m/s)^2), clipped into the safe box.
    """

    slope: Array
    curvature: Array
    v_ref: float = 1.0

    @classmethod
    def random(cls, rng: np.random.Generator) -> SpeedTrend:
        """A trend like the paper's subjects: flexion and extension peaks grow with speed."""
        slope = np.array(
            [
                rng.uniform(-6, -1),
                rng.uniform(1.5, 4.0),
                rng.uniform(-5, 5),
                rng.uniform(-1.5, 1.5),
                rng.uniform(-6, 2),
                rng.uniform(-5, -2),
            ],
        )
        curvature = rng.uniform(-0.25, 0.25, 6) * np.abs(slope)
        return cls(slope, curvature)

    def shift(self, v: float) -> Array:
        dv = float(v) - self.v_ref
        return self.slope * dv + self.curvature * dv * dv


@dataclass
class SimulatedWearer:
    """A wearer of one kind with hidden ideal profile(s). ``seed`` drives its vote noise.

    ``noise_nm``, ``jnd_nm`` and ``lapse`` default to the kind's (:data:`KIND_SPECS`).
    """

    ideal: Array
    kind: str = "rmse"
    noise_nm: float | None = None
    jnd_nm: float | None = None
    lapse: float | None = None
    second_ideal: Array | None = None
    drift_direction: Array | None = None
    seed: int = 0
    votes_cast: int = field(default=0, init=False)
    rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.kind not in KIND_SPECS:
            raise ValueError(f"wearer kind must be one of {KINDS}, got {self.kind!r}")
        self.spec = KIND_SPECS[self.kind]
        if self.spec.bimodal and self.second_ideal is None:
            raise ValueError(f"a {self.kind!r} wearer needs second_ideal")
        self.ideal = np.asarray(self.ideal, dtype=float)
        if self.ideal.shape != (6,) or not np.all(np.isfinite(self.ideal)):
            raise ValueError(f"ideal must be 6 finite numbers [a1, b1, a2, b2, a3, b3], got {np.asarray(self.ideal).tolist()}")
        self.noise_nm = self.spec.noise_nm if self.noise_nm is None else float(self.noise_nm)
        self.jnd_nm = self.spec.jnd_nm if self.jnd_nm is None else float(self.jnd_nm)
        self.lapse = self.spec.lapse if self.lapse is None else float(self.lapse)
        if self.noise_nm < 0 or self.jnd_nm < 0 or not 0.0 <= self.lapse <= 1.0:
            raise ValueError(f"need noise_nm >= 0, jnd_nm >= 0 and 0 <= lapse <= 1, got {self.noise_nm}, {self.jnd_nm}, {self.lapse}")
        if self.spec.drift_share > 0 and self.drift_direction is None:
            raise ValueError(f"a {self.kind!r} wearer needs drift_direction")
        self.rng = np.random.default_rng(self.seed)
        s = self.spec
        w = 1.0 + s.weight_gain * np.exp(-(((PHASE_GRID - s.weight_centre_pct) / s.weight_width_pct) ** 2))
        self._w = w / w.mean()
        self._set_ideal_curves()

    def _ideals(self) -> Array:
        base = [self.ideal] + ([self.second_ideal] if self.spec.bimodal else [])
        ideals = np.array(base, dtype=float)
        if self.spec.drift_share > 0:
            box = SafeBounds().array()
            frac = min(self.votes_cast / self.spec.drift_votes, 1.0)
            assert self.drift_direction is not None  # checked in __post_init__
            ideals = ideals + frac * self.spec.drift_share * (box[:, 1] - box[:, 0]) * self.drift_direction
            ideals = np.clip(ideals, box[:, 0], box[:, 1])
        return ideals

    def _set_ideal_curves(self) -> None:
        self._ideal_curves = torque_curves(self._ideals(), PHASE_GRID)
        self._ideal_peaks = np.stack([self._ideal_curves.max(axis=1), self._ideal_curves.min(axis=1)], axis=1)
        self._ideal_rate = np.abs(np.diff(self._ideal_curves, axis=1)).max(axis=1) / (PHASE_GRID[1] - PHASE_GRID[0])

    @classmethod
    def random(cls, seed: int, kind: str = "rmse", **kw: float) -> SimulatedWearer:
        """A wearer of ``kind`` with an ideal uniform in the safe box (5 % margin), from ``seed``."""
        if kind not in KIND_SPECS:
            raise ValueError(f"wearer kind must be one of {KINDS}, got {kind!r}")
        rng = np.random.default_rng([seed, 7])
        ideal = draw_ideal(rng)
        second = draw_ideal(rng) if KIND_SPECS[kind].bimodal else None
        direction = None
        if KIND_SPECS[kind].drift_share > 0:
            direction = rng.standard_normal(6)
            direction /= np.abs(direction).max()
        return cls(ideal=ideal, kind=kind, second_ideal=second, drift_direction=direction, seed=seed, **kw)

    def at_speed(self, trend: SpeedTrend, v: float, seed: int | None = None) -> SimulatedWearer:
        """This wearer at walking speed ``v`` (m/s): every ideal moved by ``trend``, votes reset."""
        box = SafeBounds().array()
        move = trend.shift(v)
        second = None if self.second_ideal is None else np.clip(self.second_ideal + move, box[:, 0], box[:, 1])
        ideal = np.clip(self.ideal + move, box[:, 0], box[:, 1])
        return replace(self, ideal=ideal, second_ideal=second, seed=self.seed if seed is None else seed)

    # --- cost and votes -----------------------------------------------------------
    def cost_of_curves(self, curves: ArrayLike, phase: ArrayLike = PHASE_GRID) -> Array:
        """Felt cost (Nm) of curves (n, p) sampled at ``phase`` (p,) %, now (after the votes so far)."""
        c = np.atleast_2d(np.asarray(curves, dtype=float))
        ph = np.asarray(phase, dtype=float)
        if not np.array_equal(ph, PHASE_GRID):
            c = np.array([np.interp(PHASE_GRID, ph, row, period=100.0) for row in c])
        s = self.spec
        ideal = self._ideal_curves[None, :, :]
        d = c[:, None, :] - ideal
        if s.over_gain != 1.0 or s.under_gain != 1.0:
            more = d * np.sign(ideal) > 0  # more torque than the ideal, in the ideal's direction
            d = np.where(more, s.over_gain, s.under_gain) * d
        cost = ((self._w * np.abs(d) ** s.norm_p).mean(axis=2)) ** (1.0 / s.norm_p)  # (n, ideals)
        if s.peak_weight > 0:
            flex = np.maximum(c.max(axis=1)[:, None] - self._ideal_peaks[None, :, 0] - s.peak_slack_nm, 0.0)
            ext = np.maximum(self._ideal_peaks[None, :, 1] - c.min(axis=1)[:, None] - s.peak_slack_nm, 0.0)
            cost = cost + s.peak_weight * (flex + ext)
        if s.rate_weight > 0:
            rate = np.abs(np.diff(c, axis=1)).max(axis=1) / (PHASE_GRID[1] - PHASE_GRID[0])
            cost = cost + s.rate_weight * np.maximum(rate[:, None] - self._ideal_rate[None, :], 0.0)
        return cost.min(axis=1)

    def utility(self, xs: ArrayLike) -> Array:
        """True utility now (minus felt cost, Nm) of parameter sets (n, 6)."""
        return -self.cost_of_curves(torque_curves(np.atleast_2d(xs), PHASE_GRID))

    def vote_curves(self, curve_a: ArrayLike, curve_b: ArrayLike, phase: ArrayLike = PHASE_GRID) -> int:
        """+1 A preferred, -1 B preferred, 0 no preference, from what was felt."""
        ua, ub = -self.cost_of_curves(np.vstack([curve_a, curve_b]), phase)
        lapse_draw, noise_draw = self.rng.random(), self.rng.standard_normal()
        self.votes_cast += 1
        if self.spec.drift_share > 0:
            self._set_ideal_curves()
        assert self.lapse is not None and self.noise_nm is not None  # resolved in __post_init__
        if lapse_draw < self.lapse:
            return 1 if noise_draw > 0 else -1
        diff = ua - ub + self.noise_nm * noise_draw
        if abs(diff) < self.jnd_nm:
            return 0
        return 1 if diff > 0 else -1

    def vote(self, x_a: ArrayLike, x_b: ArrayLike) -> int:
        """Vote on two parameter sets by their desired curves."""
        curves = torque_curves(np.vstack([x_a, x_b]), PHASE_GRID)
        return self.vote_curves(curves[0], curves[1])

    @property
    def best_utility(self) -> float:
        """Utility now of the best ideal (0 Nm of cost for every kind)."""
        ideals = self._ideals()
        return float(self.utility(ideals).max())


def wearer_set(name: str, n_wearers: int, first_seed: int = 0) -> list[SimulatedWearer]:
    """``n_wearers`` wearers cycling through the kinds of set ``name`` ('tuning' or 'held-out')."""
    if name not in WEARER_SETS:
        raise ValueError(f"wearer set must be one of {tuple(WEARER_SETS)}, got {name!r}")
    if n_wearers < 1:
        raise ValueError(f"n_wearers must be >= 1, got {n_wearers}")
    kinds = WEARER_SETS[name]
    offset = SET_SEED_OFFSET[name]
    return [SimulatedWearer.random(offset + first_seed + i, kind=kinds[i % len(kinds)]) for i in range(n_wearers)]
