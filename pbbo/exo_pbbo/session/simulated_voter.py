"""A simulated wearer's votes, on what it felt (:meth:`exo_pbbo.wearers.SimulatedWearer.vote_curves`)."""

from __future__ import annotations

import uuid
from collections.abc import Mapping

import numpy as np

from exo_pbbo.session.runner import Comparison
from exo_pbbo.session.vote_intake import VoteIntake, WalkAgain
from exo_pbbo.wearers import SimulatedWearer

CHOICE = {1: "A", -1: "B", 0: "none"}


class SimulatedVoter:
    """A :class:`exo_pbbo.session.vote_intake.VoteSource`: the wearer compares the interaction
    torque it felt on A and B (the delivered curves, not the proposed parameters) against its
    own hidden ideal, with probit noise and a just-noticeable difference."""

    def __init__(self, wearer: SimulatedWearer, intake: VoteIntake) -> None:
        self.wearer, self.intake = wearer, intake

    def collect(self, cur: Comparison, felt: Mapping[str, np.ndarray], walk_again: WalkAgain) -> None:
        choice = CHOICE[self.wearer.vote_curves(felt["A"], felt["B"])]
        self.intake.record(uuid.uuid4().hex, cur.idx, choice)
