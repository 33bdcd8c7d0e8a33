"""Quantities in words for people: durations as a clinician reads them."""

from __future__ import annotations

import math


def duration_words(seconds: float) -> str:
    """``seconds`` as "45 s", "2 min 30 s" or "15 min" (rounded to the second; "0 s" below)."""
    if not math.isfinite(seconds) or seconds < 0.5:
        return "0 s"
    s = round(seconds)
    m, s = divmod(s, 60)
    if not m:
        return f"{s} s"
    return f"{m} min" if not s else f"{m} min {s} s"
