"""Laptop side of exo-pbbo: the preference GP, PbBO and its baselines, simulated wearers."""

from pbbo.optimizer import PAPER_SETTINGS, PbBO, RandomSearch
from pbbo.preference_gp import PreferenceGP

__all__ = ["PAPER_SETTINGS", "PbBO", "PreferenceGP", "RandomSearch"]
