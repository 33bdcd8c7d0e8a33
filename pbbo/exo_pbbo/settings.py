"""Typed settings of the laptop side (``config/pbbo.yaml``), built by the one loader."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from exo_protocol.config_loader import ConfigError, config_file, load_yaml, setting
from exo_protocol.safe_bounds import SafeBounds


@dataclass(frozen=True)
class OptimizerSettings:
    """Hyperparameters of :class:`pbbo.PbBO`; every key is a constructor keyword.

    ``theta`` applies in ``kernel_space`` coordinates: ``unit`` maps each safe range to
    [0, 1]; ``raw`` uses % and Nm as they are (the paper's statement of theta = 0.1).
    """

    theta: float = setting(8.0, gt=0, doc="kernel inverse squared length scale, in kernel_space")
    sigma_n: float = setting(0.1, gt=0, doc="probit noise of the latent utility")
    kernel: str = setting(
        "rbf", choices=("anchored", "rbf"), doc="rbf: plain squared exponential; anchored: the paper's eq. 4, f(x_init) = 0"
    )
    kernel_space: str = setting("unit", choices=("unit", "raw"))
    beta0: float = setting(6.0, ge=0, doc="beta_{0,0}, exploration of x_{t,0} (paper 2.5)")
    beta1: float = setting(0.0, ge=0, doc="beta_{0,1}, smaller: exploitation of x_{t,1} (0: pure exploitation)")
    gamma: float = setting(0.99, gt=0, le=1)
    n_candidates: int = setting(2000, ge=2, le=1_000_000)
    f_s: float = setting(0.9, ge=0, le=1, doc="share of candidates drawn from omega_t")
    adaptive_sampling: bool = setting(True, doc="false: the paper's No-W / GP-UCB ablation")
    adaptive_from_votes: int = setting(
        10,
        ge=0,
        le=1000,
        doc="a session from scratch proposes from uniform candidates (No-W's) until it has this many votes, then from omega_t too;"
        " the recommendation looks among omega_t's candidates throughout (0: omega_t from the start, the paper)",
    )
    softmax_temperature: float = setting(0.5, gt=0)
    softmax_normalize: bool = setting(True, doc="divide mu by its std before the softmax")
    min_sampling_std: float = setting(0.05, ge=0, le=1, doc="floor on omega_t's std, share of range")
    out_of_bounds: str = setting("resample", choices=("resample", "clip"), doc="omega_t draws outside the box")
    candidate_mix: str = setting(
        "augment",
        choices=("augment", "share"),
        doc="share: f_s of n_candidates from omega_t, rest uniform; augment: n uniform plus f_s*n from omega_t",
    )
    include_observed: bool = setting(True, doc="observed points are candidates too")
    min_pair_distance: float = setting(
        0.2, ge=0, le=1, doc="x_{t,1} at least this far from x_{t,0}: RMS of the difference as a share of each safe range (paper 0)"
    )
    hyperparameters: str = setting(
        "evidence",
        choices=("fixed", "evidence"),
        doc="fixed: theta and sigma_n as given (paper); evidence: chosen per vote on a grid around them by Laplace evidence + prior",
    )
    theta_factors: list[float] = setting([0.25, 0.5, 1.0, 2.0], gt=0, max_len=9, doc="theta grid, multiples of theta")
    sigma_factors: list[float] = setting([1.0, 2.0, 4.0], gt=0, max_len=9, doc="sigma_n grid, multiples of sigma_n")
    hyper_prior_sd: float = setting(1.0, gt=0, le=10, doc="width (natural-log units) of the log-normal prior on theta and sigma_n")
    hyper_min_votes: int = setting(4, ge=1, le=1000, doc="GP votes (a 'no preference' counts 2) before the grid is used")
    prior_weighting: str = setting(
        "evidence",
        choices=("evidence", "fixed"),
        doc="votes carried from other speeds: fixed: at their own noise; evidence: their noise factor chosen per vote"
        " by how well they predict the session's votes",
    )
    prior_noise_factors: list[float] = setting(
        [1.0, 3.0, 10.0, 0.0], ge=0, max_len=9, doc="evidence: candidate factors on the carried votes' noise (0: without them)"
    )
    prior_min_votes: int = setting(
        2, ge=1, le=1000, doc="evidence: the session's own GP votes before the factor is chosen (until then the first factor)"
    )
    prior_drop_after: int = setting(
        14, ge=0, le=1000, doc="evidence: the carried votes are left out once the session has this many GP votes of its own (0: never)"
    )
    recommend: str = setting(
        "robust",
        choices=("robust", "mean", "lcb", "last"),
        doc="robust: max posterior mean once two votes support it; mean: max posterior mean; lcb: max mean - kappa*std;"
        " last: Algorithm 2's last x_{t,0} (paper)",
    )
    recommend_pool: str = setting(
        "candidates", choices=("observed", "candidates"), doc="where best() looks: observed points, or also this iteration's candidates"
    )
    recommend_kappa: float = setting(1.0, ge=0, le=10, doc="std multiplier of the lcb recommendation (latent units)")
    support_radius: float = setting(0.05, gt=0, le=1, doc="robust: a vote supports a point within this RMS share of the ranges")

    def validate(self) -> None:
        for name in ("theta_factors", "sigma_factors", "prior_noise_factors"):
            if not getattr(self, name):
                raise ConfigError(name, "expected at least one factor (use [1.0] for the configured value alone)")


@dataclass(frozen=True)
class SpeedPriorSettings:
    """How a speed-aware session carries the wearer's earlier speeds over (:mod:`exo_pbbo.speed_prior`)."""

    noise_scale: float = setting(2.0, gt=0, le=100, doc="probit noise of a transported vote, in multiples of sigma_n")
    speed_scale_mps: float = setting(0.4, gt=0, le=10, doc="m/s: a vote from |dv| away has its noise times (1 + |dv| / this)")
    trend_shrink: float = setting(0.5, ge=0, le=1, doc="share of the least-squares optimum-vs-speed slope used to extrapolate")


@dataclass(frozen=True)
class EarlyStopSettings:
    """When a session stops before ``votes`` (:mod:`exo_pbbo.early_stop`)."""

    when: str = setting(
        "never", choices=("never", "speed_aware", "always"), doc="speed_aware: in speed-aware sessions only (the main rule: `stopping`)"
    )
    min_votes: int = setting(6, ge=1, le=1000, doc="never before this many votes")
    expected_va: float = setting(0.9, gt=0, le=1, doc="stop once the model's expected validation accuracy is at least this")
    patience: int = setting(2, ge=1, le=100, doc="... on this many votes in a row")


@dataclass(frozen=True)
class StoppingSettings:
    """When a session's optimization votes end (:mod:`exo_pbbo.stopping`); ``votes`` is the maximum."""

    rule: str = setting(
        "settled", choices=("settled", "fixed"), doc="settled: once the recommendation is settled; fixed: always `votes` (the paper)"
    )
    min_votes: int = setting(4, ge=1, le=1000, doc="settled: never before this many votes")
    jnd_nm: float = setting(
        0.6, gt=0, le=10, doc="settled: Nm, RMS over the gait cycle of the change of the recommended torque curve that counts as a move"
    )
    settled_votes: int = setting(4, ge=1, le=100, doc="settled: votes the recommendation must have stayed within jnd_nm")
    p_beats: float = setting(0.7, ge=0.5, lt=1, doc="settled: the model's probability that it beats the next candidate, at least")
    typical_votes: int = setting(13, ge=1, le=1000, doc="the votes a session usually takes, for 'likely done in about N'")


@dataclass(frozen=True)
class ProtocolSettings:
    """The paper's session protocol, and the speed-aware variant."""

    votes: int = setting(20, ge=1, le=1000)
    validation_pairs: int = setting(5, ge=0, le=100)
    speeds_mps: list[float] = setting([0.6, 1.0, 1.4], gt=0, le=3.0)
    strides_per_trial: int = setting(10, ge=1, le=200)
    min_speed_mps: float = setting(0.3, gt=0, le=3.0, doc="m/s, the slowest speed a session may be run at")
    max_speed_mps: float = setting(2.0, gt=0, le=3.0, doc="m/s, the fastest")
    speed_margin_mps: float = setting(0.15, gt=0, le=1.0, doc="m/s: the daemon's speed this far from the session's pauses it")
    speed_strides: int = setting(3, ge=1, le=50, doc="strides in a row at the wrong speed before the pause")
    walking_budget_s: float = setting(900.0, ge=0, le=7200, doc="s of walking before a break (the paper: 15 min; 0: none)")
    break_s: float = setting(300.0, ge=0, le=3600, doc="s of rest (the paper: 5 min)")
    walking_budget_per: str = setting(
        "wearer_day", choices=("wearer_day", "session"),
        doc="wearer_day: a session goes on from the wearer's walking that day since their last rest; session: from 0",
    )  # fmt: skip
    break_assist: str = setting("table", choices=("table", "off"), doc="assistance during a break or a pause")
    break_resume: str = setting("manual", choices=("manual", "auto"), doc="after a break: wait for resume, or go on")
    accept_min_va: float = setting(
        0.5, ge=0, le=1, doc="a session whose validation accuracy is below this is not written into the table without confirmation"
    )
    speed_aware: bool = setting(True, doc="start from a prior built from the wearer's earlier finished sessions (other speeds)")
    speed_prior: SpeedPriorSettings = setting(SpeedPriorSettings())
    early_stop: EarlyStopSettings = setting(EarlyStopSettings())
    stopping: StoppingSettings = setting(StoppingSettings())

    def validate(self) -> None:
        if self.min_speed_mps >= self.max_speed_mps:
            raise ConfigError("max_speed_mps", f"expected more than min_speed_mps ({self.min_speed_mps})")
        for i, v in enumerate(self.speeds_mps):
            if not self.min_speed_mps <= v <= self.max_speed_mps:
                raise ConfigError(f"speeds_mps[{i}]", f"{v} m/s is outside [min_speed_mps, max_speed_mps]")


@dataclass(frozen=True)
class PbBOConfig:
    optimizer: OptimizerSettings = setting(OptimizerSettings())
    safe_bounds: SafeBounds = setting(SafeBounds())
    initial_profile: list[float] = setting([15.0, 5.0, 37.0, 1.0, 65.0, -9.0], length=6)
    protocol: ProtocolSettings = setting(ProtocolSettings())

    def validate(self) -> None:
        why = self.safe_bounds.violations(self.initial_profile)
        if why:
            raise ConfigError("initial_profile", "must lie inside safe_bounds: " + "; ".join(why))


def load_pbbo_config(path: str | Path | None = None) -> PbBOConfig:
    """Load ``config/pbbo.yaml`` (or ``path``)."""
    return load_yaml(PbBOConfig, path or config_file("pbbo.yaml"))
