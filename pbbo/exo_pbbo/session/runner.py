"""The paper's session protocol over a stored session, independent of any transport.

``votes`` optimization comparisons (PbBO proposes A and B), then ``validation_pairs``
blind comparisons of the recommendation against random safe profiles (which one is the
optimized profile is stored, never shown), then VA = C_opt / C_total.

Everything is a function of the stored votes: the model is rebuilt by replaying them,
PbBO's proposals depend only on (seed, votes), and the validation pairs on (seed,
recommendation). So after a crash the runner resumes at the same comparison with the
same pair, and a vote is never counted twice.

Speed-aware sessions (``protocol.speed_aware``) start from a prior built from the wearer's
sessions that had finished before this one was created (:mod:`exo_pbbo.speed_prior`). The
optimization votes end when the stopping rule says so (``protocol.stopping``,
:mod:`exo_pbbo.stopping`: once the recommendation is settled, or the paper's fixed count) or,
if it is on, when the model's expected validation accuracy is high (``protocol.early_stop``,
:mod:`exo_pbbo.early_stop`); all are functions of the store, so a replay stops at the same vote.
"""

from __future__ import annotations

import copy
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from exo_pbbo.early_stop import ConfidenceStop
from exo_pbbo.optimizer import PbBO
from exo_pbbo.session.store import SessionStore, VoteRow
from exo_pbbo.settings import PbBOConfig
from exo_pbbo.speed_prior import EarlierSession, speed_prior
from exo_pbbo.stopping import StoppingRule, StopState, rule_for
from exo_pbbo.validation import ValidationPair, validation_accuracy, validation_pairs
from exo_protocol import wire
from exo_protocol.config_loader import build, to_dict

CHOICES = {"A": 1, "B": -1, "none": 0}

#: Settings a stored session may lack, with the value that reproduces it. A key missing from
#: the stored settings would otherwise take today's default, and the replayed model would
#: not be the one the wearer voted with.
STORED_WITHOUT: dict[tuple[str, str], Any] = {("optimizer", "prior_drop_after"): 0, ("protocol", "stopping"): {"rule": "fixed"}}


def stored_settings(settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` as stored with a session, completed by :data:`STORED_WITHOUT` where a key is missing."""
    out = copy.deepcopy(settings)
    for (section, key), value in STORED_WITHOUT.items():
        if isinstance(out.get(section), dict):
            out[section].setdefault(key, value)
    return out


def earlier_sessions(store: SessionStore, session_id: int) -> list[EarlierSession]:
    """The wearer's sessions in ``store`` that had finished before session ``session_id`` was created.

    Same wearer, status done, a stored recommendation, finished no later than this session's
    creation (so the prior of a session never changes after it starts, and a replay rebuilds
    the same one).
    """
    info = store.session(session_id)
    out = []
    for s in store.sessions(info["wearer"]):
        if s["id"] == session_id or s["status"] != "done" or s["best"] is None or s["finished"] is None:
            continue
        if s["finished"] > info["created"]:
            continue
        votes = [(np.array(v.x_a, dtype=float), np.array(v.x_b, dtype=float), int(v.pref)) for v in store.votes(s["id"]) if v.kind == "opt"]
        out.append(EarlierSession(float(s["speed_mps"]), votes, np.array(s["best"], dtype=float)))
    return out


@dataclass(frozen=True)
class Comparison:
    idx: int  # 0-based over optimization then validation
    kind: str  # opt | val
    a: list[float]
    b: list[float]
    optimized_is_a: bool | None = None  # validation only; never sent to the panel


class SessionRunner:
    def __init__(self, store: SessionStore, session_id: int) -> None:
        self.store = store
        self.session_id = session_id
        info = store.session(session_id)
        self.info = info
        self.config: PbBOConfig = build(PbBOConfig, stored_settings(info["settings"]))
        self.n_opt = self.config.protocol.votes  # lowered by the stopping rules, when they fire
        self.n_val = self.config.protocol.validation_pairs
        self.opt, self.stop_rule = self._build_optimizer()
        self.stopping: StoppingRule = rule_for(self.config.protocol.stopping, self.n_opt)
        self._stop_state: StopState = self.stopping.state(0)
        self._lock = threading.RLock()
        self._val_pairs: list[ValidationPair] | None = None
        self._votes: list[VoteRow] = []
        for v in store.votes(session_id):  # replay: the same model as before any crash
            self._apply(v)

    @classmethod
    def create(cls, store: SessionStore, wearer: str, speed_mps: float, config: PbBOConfig, seed: int = 0) -> SessionRunner:
        return cls(store, store.create_session(wearer, speed_mps, seed, to_dict(config)))

    def _build_optimizer(self) -> tuple[PbBO, ConfidenceStop | None]:
        """PbBO for this session: from scratch, or from the wearer's earlier speeds; and its stop rule."""
        proto, seed = self.config.protocol, int(self.info["seed"])
        prior = None
        if proto.speed_aware:
            sessions = earlier_sessions(self.store, self.session_id)
            prior = speed_prior(sessions, float(self.info["speed_mps"]), self.config.safe_bounds.array(), proto.speed_prior)
        rule = None
        es = proto.early_stop
        if es.when == "always" or (es.when == "speed_aware" and proto.speed_aware):
            rule = ConfidenceStop(self.config.safe_bounds.array(), es.min_votes, es.expected_va, es.patience, seed=seed)
        return PbBO.from_config(self.config, seed=seed, prior=prior), rule

    def _apply(self, v: VoteRow) -> None:
        if v.kind == "opt":
            self.opt.observe(np.array(v.x_a), np.array(v.x_b), v.pref)
            if self.opt.t <= self.n_opt:
                self._stop_state = self.stopping.update(self.opt)
                if self._stop_state.stop:
                    self.n_opt = self.opt.t
            if self.stop_rule is not None and self.opt.t < self.n_opt and self.stop_rule.update(self.opt):
                self.n_opt = self.opt.t
                self._stop_state = StopState(
                    self.opt.t,
                    True,
                    self.opt.t,
                    f"stopped after {self.opt.t} comparisons: the model's expected validation accuracy"
                    f" is {self.stop_rule.last_eva:.2f} (at least {self.stop_rule.expected_va:g} for {self.stop_rule.patience} votes)",
                )
        self._votes.append(v)

    @property
    def stopping_text(self) -> str:
        """For the clinician: "likely done in about N comparisons" while the optimization votes go
        on, then why they ended."""
        return self._stop_state.text(self.n_val)

    @property
    def stop_state(self) -> StopState:
        """The stopping rule's state after the votes so far."""
        return self._stop_state

    @property
    def total(self) -> int:
        return self.n_opt + self.n_val

    @property
    def votes_stored(self) -> int:
        return len(self._votes)

    @property
    def done(self) -> bool:
        return len(self._votes) >= self.total

    def _validation(self) -> list[ValidationPair]:
        if self._val_pairs is None:
            rng = np.random.default_rng([int(self.info["seed"]), 1])
            self._val_pairs = validation_pairs(self.opt.best(), self.config.safe_bounds.array(), self.n_val, rng)
        return self._val_pairs

    def current(self) -> Comparison | None:
        """The comparison to run now, or None when the session is complete."""
        with self._lock:
            k = len(self._votes)
            if k < self.n_opt:
                a, b = self.opt.propose()
                return Comparison(k, "opt", [float(v) for v in a], [float(v) for v in b])
            if k < self.total:
                p = self._validation()[k - self.n_opt]
                return Comparison(k, "val", [float(v) for v in p.a], [float(v) for v in p.b], p.optimized_is_a)
            return None

    def record(self, vote_id: str, idx: int, choice: str) -> tuple[bool, bool]:
        """Store a vote for comparison ``idx``; returns ``(stored, duplicate)``.

        A repeated ``vote_id`` is acknowledged as a duplicate and changes nothing; a vote
        for another comparison than the current one is refused with ``wire.Refused`` (code ``stale``).
        """
        if choice not in CHOICES:
            raise ValueError(f"choice must be 'A', 'B' or 'none', got {choice!r}")
        with self._lock:
            if self.store.has_vote(vote_id):
                return False, True
            cur = self.current()
            if cur is None:
                raise wire.Refused(wire.Code.STALE, "the session is complete: no comparison is waiting for a vote")
            if idx != cur.idx:
                raise wire.Refused(wire.Code.STALE, f"vote for comparison {idx} refused: the current comparison is {cur.idx}")
            row = VoteRow(vote_id, self.session_id, cur.idx, cur.kind, cur.a, cur.b, CHOICES[choice], cur.optimized_is_a, time.time())
            if not self.store.add_vote(row):  # committed before the model sees it
                return False, True
            self._apply(row)
            if self.done:
                self.store.finish(self.session_id, self.va(), self.best())
            return True, False

    def best(self) -> list[float]:
        """The recommendation after the optimization votes (the model's best now)."""
        return [float(v) for v in self.opt.best()]

    def va(self) -> float | None:
        vals = [v for v in self._votes if v.kind == "val"]
        if not vals:
            return None
        pairs = [ValidationPair(np.array(v.x_a), np.array(v.x_b), bool(v.optimized_is_a)) for v in vals]
        return validation_accuracy(pairs, [v.pref for v in vals])

    def past_proposals(self) -> list[list[float]]:
        return [x for v in self._votes if v.kind == "opt" for x in (v.x_a, v.x_b)]
