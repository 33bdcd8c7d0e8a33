"""Checks of the figures the reports draw: what a reader sees overlapping."""

from __future__ import annotations

from typing import Any

import numpy as np


def label_overlaps(fig: Any) -> tuple[list[str], int]:
    """Draw ``fig`` and return (each text of an axes that overlaps a bar, whisker, line or point of
    its axes or leaves the axes, the number of text-artist pairs checked)."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    bad, checked = [], 0
    for ax in fig.axes:
        frame = ax.get_window_extent(r)
        artists = [a.get_window_extent(r) for a in [*ax.lines, *ax.collections, *ax.patches]]
        artists = [a for a in artists if np.all(np.isfinite(a.get_points()))]  # an empty artist has no box
        for t in ax.texts:
            box = t.get_window_extent(r)
            if not (frame.contains(box.x0, box.y0) and frame.contains(box.x1, box.y1)):
                bad.append(f"{ax.get_title()}: {t.get_text()!r} leaves the axes")
            for a in artists:
                checked += 1
                if box.overlaps(a):
                    bad.append(f"{ax.get_title()}: {t.get_text()!r} overlaps {a}")
    return bad, checked
