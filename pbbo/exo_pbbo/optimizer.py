"""Optimizers with one interface: ``propose() -> (x0, x1)``, ``observe(x0, x1, pref)``, ``best()``.

:class:`PbBO` is the paper's method (Algorithm 1) built from swappable parts: a kernel
(:mod:`exo_pbbo.kernels`), a likelihood (:mod:`exo_pbbo.likelihood`), the Laplace GP
(:mod:`exo_pbbo.preference_gp`), the choice of its length scale and noise from the votes
(:mod:`exo_pbbo.hyperparameters`), candidate sampling (:mod:`exo_pbbo.sampling`) and the two-beta
UCB (:mod:`exo_pbbo.acquisition`), set by :class:`exo_pbbo.settings.OptimizerSettings`. A prior
(:class:`exo_pbbo.vote_prior.VotePrior`; :mod:`exo_pbbo.speed_prior` builds one from the wearer's
earlier speeds) carries votes over, weighted by how well they predict the session's own votes
(:mod:`exo_pbbo.prior_weight`). :class:`RandomSearch` is the baseline.

Determinism: the candidates of a proposal are drawn from a generator seeded with
``(seed, number of votes observed)``, so the next pair depends only on the seed and the
votes, never on how many times ``propose`` was called. A session rebuilt from its store
therefore proposes exactly what it would have proposed before a crash.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator, Mapping, MutableMapping
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from exo_pbbo import acquisition, sampling
from exo_pbbo.hyperparameters import EvidenceGrid, Selection
from exo_pbbo.kernels import RBF, AnchoredRBF, KernelSpace
from exo_pbbo.likelihood import ProbitPreferenceLikelihood
from exo_pbbo.preference_gp import PreferenceGP
from exo_pbbo.prior_weight import PriorWeighting
from exo_pbbo.settings import OptimizerSettings, PbBOConfig
from exo_pbbo.vote_prior import VotePrior
from exo_protocol.config_loader import build, to_dict
from exo_protocol.seeds import check_seed

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]
F = TypeVar("F", bound=Callable[..., Any])
_BLAS: list[Any] = []


def _one_blas_thread(fn: F) -> F:
    """Run ``fn`` with the BLAS on one thread (through threadpoolctl, when it is installed).

    The optimizer's matrices are small (tens of votes by a few thousand candidates): a
    multi-threaded BLAS spends more time handing them between threads than computing, and
    on a busy two-core laptop that tripled the vote -> next proposal time.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if not _BLAS:
            try:
                from threadpoolctl import ThreadpoolController

                _BLAS.append(ThreadpoolController())
            except ImportError:
                _BLAS.append(None)
        limit = contextlib.nullcontext() if _BLAS[0] is None else _BLAS[0].limit(limits=1, user_api="blas")
        with limit:
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


#: The paper's exact configuration (Table 2, eq. 4, theta in raw units, one-hot-prone softmax,
#: fixed hyperparameters, Algorithm 2's recommendation: the last proposed x).
PAPER_SETTINGS: dict[str, Any] = dict(
    theta=0.1,
    sigma_n=0.1,
    kernel="anchored",
    kernel_space="raw",
    beta0=2.5,
    beta1=0.25,
    gamma=0.99,
    f_s=0.9,
    adaptive_from_votes=0,
    softmax_temperature=1.0,
    softmax_normalize=False,
    min_sampling_std=0.0,
    include_observed=False,
    out_of_bounds="clip",
    candidate_mix="share",
    hyperparameters="fixed",
    min_pair_distance=0.0,
    recommend="last",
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


#: Settings the constructor builds the model from (kernel, likelihood, hyperparameter grid,
#: prior weighting); the others are read at every call. See :class:`SettingsByKey`.
BUILT_WITH = frozenset(
    {
        "theta", "sigma_n", "kernel", "kernel_space", "hyperparameters", "theta_factors", "sigma_factors",
        "hyper_prior_sd", "prior_weighting", "prior_noise_factors", "prior_min_votes", "prior_drop_after",
    }
)  # fmt: skip


def with_changes(settings: OptimizerSettings, changes: Mapping[str, Any]) -> OptimizerSettings:
    """``settings`` with ``changes`` (keys of :class:`OptimizerSettings`; numpy scalars taken as
    Python numbers), checked by the rules of ``pbbo.yaml``: a :class:`ValueError` names the key."""
    plain = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in changes.items()}
    return build(OptimizerSettings, to_dict(settings) | plain, "PbBO")


class PbBO:
    """Preference-based Bayesian optimization (the paper's Algorithm 1).

    Args:
        bounds: (d, 2) safe box; every proposal lies inside it.
        seed: makes proposals reproducible.
        x_init: (d,) the initial profile (the anchor of ``kernel: anchored``), the first
            proposal's ``x_{1,0}``; defaults to the centre of the bounds (or to the prior's start).
        prior: votes carried over from elsewhere (:class:`exo_pbbo.vote_prior.VotePrior`, e.g.
            the wearer's earlier walking speeds), added before the session's own votes,
            each with its own noise multiplier; its ``x_start`` is the default ``x_init``.
        settings: the hyperparameters (``optimizer`` of ``config/pbbo.yaml``); default
            :class:`exo_pbbo.settings.OptimizerSettings`'s defaults.
        **hyperparameters: fields of :class:`exo_pbbo.settings.OptimizerSettings` that replace
            those of ``settings``, checked by the same rules (:func:`with_changes`).

    Attributes:
        config: the settings in use, typed (:class:`exo_pbbo.settings.OptimizerSettings`).
        settings: ``config`` by key (:class:`SettingsByKey`).
    """

    def __init__(
        self,
        bounds: ArrayLike,
        seed: int = 0,
        x_init: ArrayLike | None = None,
        prior: VotePrior | None = None,
        settings: OptimizerSettings | None = None,
        **hyperparameters: Any,
    ) -> None:
        self.bounds = check_bounds(bounds)
        self.seed = check_seed(seed)
        self.config: OptimizerSettings = with_changes(OptimizerSettings() if settings is None else settings, hyperparameters)
        c = self.config
        self.prior = prior
        if x_init is None and prior is not None and prior.x_start is not None:
            x_init = prior.x_start
        self.x_init = self.bounds.mean(axis=1) if x_init is None else check_point(x_init, self.bounds, "x_init")
        space = KernelSpace.for_bounds(self.bounds, c.kernel_space)
        kernel: RBF = AnchoredRBF(c.theta, space, self.x_init) if c.kernel == "anchored" else RBF(c.theta, space)
        #: Holds the votes (the prior's, then the session's) at the configured theta and sigma_n.
        self.data = PreferenceGP(kernel, ProbitPreferenceLikelihood(c.sigma_n))
        if prior is not None:
            for a, b, p, scale in prior.votes:
                xa, xb = check_point(a, self.bounds, "prior vote x0"), check_point(b, self.bounds, "prior vote x1")
                self.data.add_vote(xa, xb, p, scale)
        self._weighting: PriorWeighting | None = None
        if self.data.n_votes and c.prior_weighting == "evidence":
            self._weighting = PriorWeighting.for_prior(self.data, tuple(c.prior_noise_factors), c.prior_min_votes, c.prior_drop_after)
        self._weighted: tuple[int, float | None, PreferenceGP] | None = None
        self._grid: EvidenceGrid | None = None
        if c.hyperparameters == "evidence":
            self._grid = EvidenceGrid(c.theta, c.sigma_n, tuple(c.theta_factors), tuple(c.sigma_factors), c.hyper_prior_sd)
        self._selection: Selection | None = None
        self._selected_at = -1
        self.history: list[tuple[Array, Array, int]] = []

    @classmethod
    def from_config(cls, config: PbBOConfig, seed: int = 0, prior: VotePrior | None = None, **overrides: Any) -> PbBO:
        """Build from a :class:`exo_pbbo.settings.PbBOConfig` (``config/pbbo.yaml``): its safe
        bounds, ``initial_profile`` and ``optimizer`` settings, with ``overrides`` replacing some.

        With a ``prior`` that has a start, the session starts there instead of at the
        configured ``initial_profile``.
        """
        x_init = prior.x_start if prior is not None and prior.x_start is not None else config.initial_profile
        return cls(config.safe_bounds.array(), seed=seed, x_init=x_init, prior=prior, settings=config.optimizer, **overrides)

    @property
    def settings(self) -> SettingsByKey:
        """:attr:`config` by key, e.g. ``opt.settings["recommend"] = "mean"`` (see :class:`SettingsByKey`)."""
        return SettingsByKey(self)

    @settings.setter
    def settings(self, values: Mapping[str, Any]) -> None:
        """Change the settings named in ``values`` (the others stay), as :meth:`SettingsByKey.update`."""
        self.config = self._changed(values)

    def _changed(self, changes: Mapping[str, Any]) -> OptimizerSettings:
        new = with_changes(self.config, changes)
        fixed = [k for k in sorted(BUILT_WITH) if getattr(new, k) != getattr(self.config, k)]
        if fixed:
            raise ValueError(f"PbBO.{fixed[0]}: fixed once the model is built (make a new PbBO with it)")
        return new

    @classmethod
    def paper(cls, bounds: ArrayLike, seed: int = 0, **overrides: Any) -> PbBO:
        """The paper's exact configuration (:data:`PAPER_SETTINGS`), overridable."""
        return cls(bounds, seed=seed, **(PAPER_SETTINGS | overrides))

    @property
    def t(self) -> int:
        """Number of pairs observed so far in this session (the ``t`` of ``beta_t``)."""
        return len(self.history)

    def _votes(self) -> tuple[float | None, PreferenceGP]:
        """The votes the model is fitted to, at the configured hyperparameters (fitted), and the
        noise factor of the carried votes among them (None without a prior or with ``fixed``)."""
        if self._weighted is None or self._weighted[0] != self.data.n_votes:
            if self._weighting is None:
                self._weighted = (self.data.n_votes, None, self.data.fit())
            else:
                factor, votes, _ = self._weighting.choose(self.data)
                self._weighted = (self.data.n_votes, factor, votes)
        return self._weighted[1], self._weighted[2]

    @property
    def prior_factor(self) -> float | None:
        """The factor on the carried votes' noise used now (0: left out; None: no weighting)."""
        return self._votes()[0]

    @property
    def gp(self) -> PreferenceGP:
        """The fitted model: the (weighted) votes at the configured or the learned hyperparameters."""
        _, votes = self._votes()
        if self._grid is None or votes.n_votes < self.config.hyper_min_votes:
            return votes
        if self._selected_at != self.data.n_votes:
            self._selection = self._grid.select(votes)
            self._selected_at = self.data.n_votes
        assert self._selection is not None
        return self._selection.model

    @property
    def hyperparameters(self) -> dict[str, float]:
        """The ``theta`` and ``sigma_n`` the model uses now (learned or configured)."""
        gp = self.gp
        return {"theta": gp.kernel.theta, "sigma_n": gp.likelihood.sigma_n}

    def _rng(self, purpose: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.t, purpose])

    def proposes_uniform(self) -> bool:
        """Whether this iteration's proposal draws its candidates uniformly only (No-W's): with
        ``adaptive_from_votes``, a session with no carried votes until it has that many votes."""
        c = self.config
        carried = self.data.n_votes - sum(2 if p == 0 else 1 for _, _, p in self.history)
        return not c.adaptive_sampling or (carried == 0 and self.t < c.adaptive_from_votes)

    def candidates(self, for_proposal: bool = False) -> Array:
        """This iteration's candidate set: share ``f_s`` from omega_t, the rest uniform.

        ``for_proposal``: the set :meth:`propose` scores, uniform only while
        :meth:`proposes_uniform`; the recommendation's pool always has omega_t's share.
        """
        c = self.config
        rng = self._rng(0)
        n = c.n_candidates
        gp = self.gp
        pts = gp.points
        adaptive = c.adaptive_sampling and not (for_proposal and self.proposes_uniform())
        if adaptive and len(pts) >= 2:
            n_adapt = int(round(c.f_s * n))
            w = sampling.softmax_weights(gp.fit().mu, c.softmax_temperature, c.softmax_normalize)
            mean, cov = sampling.fit_sampling_gaussian(pts, w, self.bounds, c.min_sampling_std)
            n_uniform = n if c.candidate_mix == "augment" else n - n_adapt
            local = sampling.gaussian(mean, cov, self.bounds, n_adapt, rng, c.out_of_bounds)
            cand = np.vstack([local, sampling.uniform(self.bounds, n_uniform, rng)])
        else:
            cand = sampling.uniform(self.bounds, n, rng)
        if c.include_observed and len(pts):
            cand = np.vstack([cand, pts])
        return cand

    @_one_blas_thread
    def propose(self) -> tuple[Array, Array]:
        """The next pair ``(x_{t,0}, x_{t,1})``, both inside the bounds and never equal."""
        c = self.config
        cand = self.candidates(for_proposal=True)
        mean, var = self.gp.predict(cand)
        if self.t == 0:
            # The first pair starts from the initial profile; its partner by UCB (eq. 13).
            score = acquisition.ucb(mean, var, c.beta1)
            score[self._too_close(cand, self.x_init)] = -np.inf
            return self.x_init.copy(), cand[int(np.argmax(score))].copy()
        b0 = acquisition.decayed_beta(c.beta0, c.gamma, self.t)
        b1 = acquisition.decayed_beta(c.beta1, c.gamma, self.t)
        i0 = int(np.argmax(acquisition.ucb(mean, var, b0)))
        _, i1 = acquisition.select_pair(mean, var, b0, b1, exclude_same_as=self._too_close(cand, cand[i0]))
        return cand[i0].copy(), cand[i1].copy()

    def _too_close(self, cand: Array, x: Array) -> Mask:
        """Mask of candidates nearer to ``x`` than ``min_pair_distance`` (and those equal to it).

        The distance is the RMS over coordinates of the difference as a share of each safe
        range. If every candidate is too close, only the ones equal to ``x`` are masked.
        """
        same = np.all(cand == x, axis=1)
        delta = self.config.min_pair_distance
        if delta <= 0:
            return same
        span = self.bounds[:, 1] - self.bounds[:, 0]
        dist = np.sqrt(np.mean(((cand - x) / span) ** 2, axis=1))
        close = dist < delta
        return same if close.all() else close | same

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
            self.data.add_vote(a, b, 1)
            self.data.add_vote(a, b, -1)
        else:
            self.data.add_vote(a, b, p)
        self.history.append((a, b, p))

    def recommendation_pool(self) -> Array:
        """The points :meth:`best` chooses among (``recommend_pool``)."""
        pts = self.gp.points
        if self.config.recommend_pool == "candidates":
            pts = np.vstack([pts, self.candidates()])
        return pts

    @_one_blas_thread
    def best(self) -> Array:
        """The recommendation now (``recommend``).

        ``robust``: the pool's point of highest posterior mean once two of the session's
        votes support it (:meth:`_confirmed`); ``mean``: that point, supported or not;
        ``lcb``: the point of highest ``mean - recommend_kappa * std``; ``last``: the paper's
        Algorithm 2, the last observed ``x_{t,0}``. Before any vote: the initial profile, unless
        prior votes already shape the model (then the rule applies to them; ``last`` keeps the
        initial profile).
        """
        rule = self.config.recommend
        if not self.history and (self._votes()[1].n_votes == 0 or rule == "last"):
            return self.x_init.copy()
        if rule == "last":
            return self.history[-1][0].copy()
        pts = self.recommendation_pool()
        mean, var = self.gp.predict(pts)
        if rule == "lcb":
            mean = mean - self.config.recommend_kappa * np.sqrt(var)
        x = pts[int(np.argmax(mean))]
        if rule == "robust":
            x = self._confirmed(x, pts)
        return x.copy()

    def _confirmed(self, x: Array, pts: Array) -> Array:
        """``x`` if at least two of the session's votes support it, else the best without its one vote.

        A vote supports ``x`` if one of its profiles lies within ``support_radius`` of it (RMS
        share of the ranges). A point that a single vote put on top (often a lucky one: a
        mediocre profile that beat the incumbent once) is recommended only once a second
        vote confirms it; until then the recommendation is the model's best without that
        vote. The incumbent ``x_{t,1}`` is the model's best, so the next pair asks for that
        confirmation. Cost: at most one more fit.
        """
        span = self.bounds[:, 1] - self.bounds[:, 0]
        radius = self.config.support_radius
        _, votes = self._votes()
        first_own = votes.n_votes - sum(2 if p == 0 else 1 for _, _, p in self.history)
        support: dict[int, list[int]] = {}  # session vote -> its GP votes
        session_vote = 0
        k = first_own
        for _, _, p in self.history:
            ks = [k, k + 1] if p == 0 else [k]
            a, b = votes.vote_points(k)
            if min(np.sqrt(np.mean(((a - x) / span) ** 2)), np.sqrt(np.mean(((b - x) / span) ** 2))) < radius:
                support[session_vote] = ks
            session_vote += 1
            k += len(ks)
        if len(support) != 1:
            return x
        (drop,) = support.values()
        sel = self.gp
        reduced = votes.without_votes(set(drop)).with_hyperparameters(sel.kernel, sel.likelihood).fit()
        mean, _ = reduced.predict(pts, return_var=False)
        return pts[int(np.argmax(mean))]

    @_one_blas_thread
    def predict(self, x: ArrayLike) -> tuple[Array, Array]:
        """Posterior mean and standard deviation of the latent utility at ``x`` (n, d)."""
        mean, var = self.gp.predict(x)
        assert var is not None
        return mean, np.sqrt(var)


class SettingsByKey(MutableMapping[str, Any]):
    """A :class:`PbBO`'s settings by key: reading gives ``opt.config``'s value (lists as copies);
    writing replaces ``opt.config`` with a checked copy, so a wrong value is refused at once.

    Keys read at every call (``recommend``, ``n_candidates``, ``beta0``, ...) take effect at
    the next call. Keys the model was built from (:data:`BUILT_WITH`) cannot change: a
    :class:`ValueError` says so, where a silent change would leave the model as it was.
    """

    def __init__(self, opt: PbBO) -> None:
        self._opt = opt

    def __getitem__(self, key: str) -> Any:
        if key not in _KEYS:
            raise KeyError(key)
        return to_dict(getattr(self._opt.config, key))

    def __setitem__(self, key: str, value: Any) -> None:
        self._opt.config = self._opt._changed({key: value})

    def __delitem__(self, key: str) -> None:
        raise TypeError(f"PbBO.{key}: a setting cannot be removed, only changed")

    def __iter__(self) -> Iterator[str]:
        return iter(_KEYS)

    def __len__(self) -> int:
        return len(_KEYS)


_KEYS = tuple(to_dict(OptimizerSettings()))


class RandomSearch:
    """Baseline: uniform random pairs; recommends the winner most often preferred."""

    def __init__(self, bounds: ArrayLike, seed: int = 0, x_init: ArrayLike | None = None, **_: Any) -> None:
        self.bounds = check_bounds(bounds)
        self.seed = check_seed(seed)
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
