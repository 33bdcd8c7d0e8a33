"""Optimizers with one interface: ``propose() -> (x0, x1)``, ``observe(x0, x1, pref)``, ``best()``.

:class:`PbBO` is the paper's method (Algorithm 1) built from swappable parts: a kernel
(:mod:`pbbo.kernels`), a likelihood (:mod:`pbbo.likelihood`), the Laplace GP
(:mod:`pbbo.preference_gp`), candidate sampling (:mod:`pbbo.sampling`) and the two-beta
UCB (:mod:`pbbo.acquisition`). :class:`RandomSearch` is the baseline.

Determinism: the candidates of a proposal are drawn from a generator seeded with
``(seed, number of votes observed)``, so the next pair depends only on the seed and the
votes, never on how many times ``propose`` was called. A session rebuilt from its store
therefore proposes exactly what it would have proposed before a crash.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pbbo import acquisition, sampling
from pbbo.kernels import RBF, AnchoredRBF, KernelSpace
from pbbo.likelihood import ProbitPreferenceLikelihood
from pbbo.preference_gp import PreferenceGP
from pbbo.settings import OptimizerSettings
from shared.config_loader import build, to_dict

Array = NDArray[np.float64]
_DEFAULTS = OptimizerSettings()

#: The paper's exact configuration (Table 2, eq. 4, theta in raw units, one-hot-prone softmax).
PAPER_SETTINGS: dict[str, Any] = dict(
    theta=0.1,
    sigma_n=0.1,
    kernel="anchored",
    kernel_space="raw",
    beta0=2.5,
    beta1=0.25,
    gamma=0.99,
    f_s=0.9,
    softmax_temperature=1.0,
    softmax_normalize=False,
    min_sampling_std=0.0,
    include_observed=False,
    out_of_bounds="clip",
    candidate_mix="share",
    recommend="observed",
)


def check_bounds(bounds: ArrayLike) -> Array:
    """Validate ``bounds`` (d, 2) with finite ``low < high``; return a float copy."""
    arr = np.asarray(bounds, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0:
        raise ValueError(f"bounds must have shape (d, 2) with d >= 1, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("bounds must be finite")
    if not np.all(arr[:, 0] < arr[:, 1]):
        bad = int(np.argmax(~(arr[:, 0] < arr[:, 1])))
        raise ValueError(f"bounds row {bad} must have low < high, got {arr[bad].tolist()}")
    return arr.copy()


def check_point(x: ArrayLike, bounds: Array, name: str) -> Array:
    """Validate that ``x`` is a finite vector of shape (d,) inside ``bounds``."""
    arr = np.asarray(x, dtype=float)
    d = len(bounds)
    if arr.shape != (d,):
        raise ValueError(f"{name} must have shape ({d},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    tol = 1e-9 * (bounds[:, 1] - bounds[:, 0])
    out = (arr < bounds[:, 0] - tol) | (arr > bounds[:, 1] + tol)
    if np.any(out):
        i = int(np.argmax(out))
        raise ValueError(f"{name}[{i}] = {arr[i]:g} is outside the bounds [{bounds[i, 0]:g}, {bounds[i, 1]:g}]")
    return np.clip(arr, bounds[:, 0], bounds[:, 1])


def check_pref(pref: Any) -> int:
    if isinstance(pref, bool) or not isinstance(pref, (int, np.integer)) or int(pref) not in (-1, 0, 1):
        raise ValueError(f"pref must be +1 (x0 preferred), -1 (x1 preferred) or 0 (no preference), got {pref!r}")
    return int(pref)


class PbBO:
    """Preference-based Bayesian optimization (the paper's Algorithm 1).

    Args:
        bounds: (d, 2) safe box; every proposal lies inside it.
        seed: makes proposals reproducible.
        x_init: the initial profile, the kernel's anchor and the first proposal's
            ``x_{1,0}``; defaults to the centre of the bounds.
        **hyperparameters: any key of :class:`pbbo.settings.OptimizerSettings`.
    """

    def __init__(self, bounds: ArrayLike, seed: int = 0, x_init: ArrayLike | None = None, **hyperparameters: Any) -> None:
        self.bounds = check_bounds(bounds)
        self.seed = int(seed)
        # One engine checks every hyperparameter (unknown key, type, range), as for pbbo.yaml.
        plain = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in hyperparameters.items()}
        self.config: OptimizerSettings = build(OptimizerSettings, to_dict(_DEFAULTS) | plain, "PbBO")
        self.settings: dict[str, Any] = to_dict(self.config)
        s = self.settings
        centre = self.bounds.mean(axis=1)
        self.x_init = centre if x_init is None else check_point(x_init, self.bounds, "x_init")
        space = KernelSpace.for_bounds(self.bounds, s["kernel_space"])
        kernel: RBF = AnchoredRBF(s["theta"], space, self.x_init) if s["kernel"] == "anchored" else RBF(s["theta"], space)
        self.gp = PreferenceGP(kernel, ProbitPreferenceLikelihood(s["sigma_n"]))
        self.history: list[tuple[Array, Array, int]] = []

    @classmethod
    def from_config(cls, config: Any, seed: int = 0, **overrides: Any) -> PbBO:
        """Build from a :class:`pbbo.settings.PbBOConfig` (``config/pbbo.yaml``)."""
        return cls(config.safe_bounds.array(), seed=seed, x_init=config.initial_profile, **(to_dict(config.optimizer) | overrides))

    @classmethod
    def paper(cls, bounds: ArrayLike, seed: int = 0, **overrides: Any) -> PbBO:
        """The paper's exact configuration (:data:`PAPER_SETTINGS`), overridable."""
        return cls(bounds, seed=seed, **(PAPER_SETTINGS | overrides))

    @property
    def t(self) -> int:
        """Number of pairs observed so far (the ``t`` of ``beta_t``)."""
        return len(self.history)

    def _rng(self, purpose: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.t, purpose])

    def candidates(self) -> Array:
        """This iteration's candidate set: share ``f_s`` from omega_t, the rest uniform."""
        s = self.settings
        rng = self._rng(0)
        n = int(s["n_candidates"])
        pts = self.gp.points
        if s["adaptive_sampling"] and len(pts) >= 2:
            n_adapt = int(round(s["f_s"] * n))
            w = sampling.softmax_weights(self.gp.fit().mu, s["softmax_temperature"], s["softmax_normalize"])
            mean, cov = sampling.fit_sampling_gaussian(pts, w, self.bounds, s["min_sampling_std"])
            n_uniform = n if s["candidate_mix"] == "augment" else n - n_adapt
            local = sampling.gaussian(mean, cov, self.bounds, n_adapt, rng, s["out_of_bounds"])
            cand = np.vstack([local, sampling.uniform(self.bounds, n_uniform, rng)])
        else:
            cand = sampling.uniform(self.bounds, n, rng)
        if s["include_observed"] and len(pts):
            cand = np.vstack([cand, pts])
        return cand

    def propose(self) -> tuple[Array, Array]:
        """The next pair ``(x_{t,0}, x_{t,1})``, both inside the bounds and never equal."""
        s = self.settings
        cand = self.candidates()
        if self.t == 0:
            # The first pair starts from the initial profile; its partner by UCB (eq. 13).
            mean, var = self.gp.predict(cand)
            same = np.all(cand == self.x_init, axis=1)
            score = acquisition.ucb(mean, var, s["beta1"])
            score[same] = -np.inf
            return self.x_init.copy(), cand[int(np.argmax(score))].copy()
        mean, var = self.gp.predict(cand)
        b0 = acquisition.decayed_beta(s["beta0"], s["gamma"], self.t)
        b1 = acquisition.decayed_beta(s["beta1"], s["gamma"], self.t)
        i0 = int(np.argmax(acquisition.ucb(mean, var, b0)))
        same = np.all(cand == cand[i0], axis=1)
        _, i1 = acquisition.select_pair(mean, var, b0, b1, exclude_same_as=same)
        return cand[i0].copy(), cand[i1].copy()

    def observe(self, x0: ArrayLike, x1: ArrayLike, pref: int) -> None:
        """Record a vote on any pair: +1 x0 preferred, -1 x1 preferred, 0 no preference.

        Nothing is changed if any argument is invalid.
        """
        p = check_pref(pref)
        a = check_point(x0, self.bounds, "x0")
        b = check_point(x1, self.bounds, "x1")
        if np.array_equal(a, b):
            raise ValueError("x0 and x1 are the same point; a vote needs two different profiles")
        if p == 0:  # the paper's rule: no preference = two opposite votes
            self.gp.add_vote(a, b, 1)
            self.gp.add_vote(a, b, -1)
        else:
            self.gp.add_vote(a, b, p)
        self.history.append((a, b, p))

    def best(self) -> Array:
        """The recommendation now: the point of highest posterior mean (see ``recommend``)."""
        if not self.history:
            return self.x_init.copy()
        rule = self.settings["recommend"]
        if rule == "last":
            return self.history[-1][0].copy()
        pts = self.gp.points
        if rule == "candidates":
            pts = np.vstack([pts, self.candidates()])
        mean, var = self.gp.predict(pts)
        if rule == "lcb":
            mean = mean - np.sqrt(var)
        return pts[int(np.argmax(mean))].copy()

    def predict(self, x: ArrayLike) -> tuple[Array, Array]:
        """Posterior mean and standard deviation of the latent utility at ``x`` (n, d)."""
        mean, var = self.gp.predict(x)
        assert var is not None
        return mean, np.sqrt(var)


class RandomSearch:
    """Baseline: uniform random pairs; recommends the winner most often preferred."""

    def __init__(self, bounds: ArrayLike, seed: int = 0, x_init: ArrayLike | None = None, **_: Any) -> None:
        self.bounds = check_bounds(bounds)
        self.seed = int(seed)
        self.x_init = self.bounds.mean(axis=1) if x_init is None else check_point(x_init, self.bounds, "x_init")
        self.history: list[tuple[Array, Array, int]] = []
        self._wins: dict[bytes, list[Any]] = {}

    def propose(self) -> tuple[Array, Array]:
        rng = np.random.default_rng([self.seed, len(self.history)])
        pts = sampling.uniform(self.bounds, 2, rng)
        return pts[0], pts[1]

    def observe(self, x0: ArrayLike, x1: ArrayLike, pref: int) -> None:
        p = check_pref(pref)
        a = check_point(x0, self.bounds, "x0")
        b = check_point(x1, self.bounds, "x1")
        self.history.append((a, b, p))
        for x, score in ((a, p), (b, -p)):
            entry = self._wins.setdefault(x.tobytes(), [x, 0])
            entry[1] += score

    def best(self) -> Array:
        if not self._wins:
            return self.x_init.copy()
        x, _ = max(self._wins.values(), key=lambda e: e[1])
        return np.array(x)
