"""The laptop side of exo-pbbo: the preference GP, PbBO and its baselines, simulated wearers,
sessions and their store, study tools.

``from exo_pbbo import PbBO`` works; the names are imported on first use, so that the ``exo``
command's start does not pay for numpy and scipy.
"""

from __future__ import annotations

from typing import Any

__all__ = ["PAPER_SETTINGS", "PbBO", "PreferenceGP", "RandomSearch"]


def __getattr__(name: str) -> Any:
    if name == "PreferenceGP":
        from exo_pbbo.preference_gp import PreferenceGP

        return PreferenceGP
    if name in ("PAPER_SETTINGS", "PbBO", "RandomSearch"):
        from exo_pbbo import optimizer

        return getattr(optimizer, name)
    raise AttributeError(f"module 'exo_pbbo' has no attribute {name!r}")
