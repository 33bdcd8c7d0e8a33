"""A walk recorded tick by tick beside the simulated wearer's truth, for its figures and its picture.

:class:`WalkRecorder` is an observer of the control loop: per tick (or per ``every`` ticks)
the daemon's sample (commands, desired, estimated and true torques in Nm, joint convention
flexion +; angles rad; the speed estimate m/s; the walking gate's assistance share 0-1)
beside the walker's truth (speed m/s, activity, kind of stride, slope as rise over run,
distance m). ``exo bench outdoor`` computes its figures from it; ``exo daemon sim
--walk-file`` saves it for ``exo demo``'s picture of the route.
"""

from __future__ import annotations

import array
import math
import os
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from exo_daemon.control.observers import TickSample
from exo_daemon.simulation.outdoor_walk import RouteWalker
from exo_daemon.simulation.walker import Walker

ACTIVITY = {"stand": 0, "sit": 1, "walk": 2}
STRIDES = ("none", "normal", "first", "slowing", "last", "curb", "stumble", "turn")
GATE = ("", "standing", "starting", "walking", "stopping")
WALK_FILE_MAX_ROWS = 360_000  # an hour at 100 samples/s, 69 MB: a longer walk is thinned (WalkRecorder's max_rows)
COLUMNS = (
    "t u_l u_r td_l td_r th_l th_r tt_l tt_r q_l q_r qd_l qd_r speed speed_true share gate activity stride slope rate_hit strides"
    " event distance"
).split()


#: the demo's route (``exo demo``: ``exo daemon sim --route``): the paper's 800 m slow / normal / fast walk
DEMO_ROUTE = "demo"


class _DemoRoute:
    """The name and length of the demo's route, as a :class:`Route` describes itself."""

    def __init__(self, length_m: float, seed: int) -> None:
        self.name, self.length_m, self.seed = DEMO_ROUTE, length_m, seed

    def describe(self) -> str:
        return f"{DEMO_ROUTE} (seed {self.seed}, {self.length_m:.0f} m; slow / normal / fast as exo demo walks it, no stops)"


class DemoWalkView:
    """The demo's walker (:class:`exo_daemon.simulation.walker.Walker` on the 800 m route) seen
    as a :class:`RouteWalker` by the recorder and the figures: always walking, normal strides
    on flat ground, finished once it has walked the route's length."""

    def __init__(self, walker: Walker, length_m: float, seed: int) -> None:
        self.w = walker
        self.route = _DemoRoute(length_m, seed)
        self.activity, self.stride_kind, self.slope = "walk", "normal", 0.0
        self.log: list[tuple[float, str]] = [(0.0, "walk")]
        self._finished: float | None = None

    speed = property(lambda self: self.w.speed)
    distance = property(lambda self: self.w.distance)
    strides = property(lambda self: self.w.strides)
    stride_starts = property(lambda self: self.w.stride_starts)
    stride_kinds = property(lambda self: ["normal"] * len(self.w.stride_starts))
    stride_slopes = property(lambda self: [0.0] * len(self.w.stride_starts))

    @property
    def finished_at(self) -> float | None:
        if self._finished is None and self.w.distance >= self.route.length_m:
            self._finished = self.w.t
        return self._finished


class WalkRecorder:
    """One compact row per tick, or per ``every`` ticks (arrays of doubles): the daemon's
    sample beside the walker's truth (:data:`COLUMNS`). ``limiters`` (the legs' torque
    limiters) give ``rate_hit``; without them it is NaN. Runs inside the control tick: a few
    appends, nothing that blocks.

    ``max_rows`` bounds the memory of a walk with no end (``--duration 0``): when the columns
    reach it, every other row is dropped and from then on half as many are kept (``every``
    doubles), so the whole walk stays, drawn at a coarser step; None keeps every row (the
    benchmark's figures need the full rate). 24 columns of doubles: 192 bytes a row."""

    def __init__(
        self, walker: RouteWalker | DemoWalkView, limiters: Sequence[Any] = (), every: int = 1, max_rows: int | None = None
    ) -> None:
        if max_rows is not None and max_rows < 2:
            raise ValueError(f"max_rows must be at least 2, got {max_rows}")
        self.walker = walker
        self.limiters = list(limiters)
        self.every = max(1, int(every))
        self.max_rows = max_rows
        self._n = 0
        self.cols: dict[str, array.array[float]] = {c: array.array("d") for c in COLUMNS}
        self.request_stop: Callable[[], None] | None = None  # the loop's: called at the route's end

    def offer(self, s: TickSample) -> None:
        self._n += 1
        if self._n % self.every:  # not recorded: only the route's end is watched
            self._stop_at_the_end(s)
            return
        c, w = self.cols, self.walker
        lg, rg = s.legs["left"], s.legs["right"]
        for key, v in (
            ("t", s.t),
            ("u_l", lg.u),
            ("u_r", rg.u),
            ("td_l", lg.tau_d),
            ("td_r", rg.tau_d),
            ("th_l", lg.tau_hat),
            ("th_r", rg.tau_hat),
            ("tt_l", lg.tau_true if lg.tau_true is not None else math.nan),
            ("tt_r", rg.tau_true if rg.tau_true is not None else math.nan),
            ("q_l", lg.q),
            ("q_r", rg.q),
            ("qd_l", lg.qd),
            ("qd_r", rg.qd),
            ("speed", s.speed if s.speed is not None else math.nan),
            ("speed_true", w.speed),
            ("share", s.assist_share),
            ("gate", GATE.index(s.walking)),
            ("activity", ACTIVITY[w.activity]),
            ("stride", STRIDES.index(w.stride_kind)),
            ("slope", w.slope),
            ("rate_hit", float(any(lim.state.limited == "rate" for lim in self.limiters)) if self.limiters else math.nan),
            ("strides", w.strides),
            ("event", float(s.gait_event)),
            ("distance", w.distance),
        ):
            c[key].append(v)
        if self.max_rows is not None and len(c["t"]) >= self.max_rows:
            self._thin()
        self._stop_at_the_end(s)

    def _thin(self) -> None:
        """Every other row dropped, and half as many kept from now on (see ``max_rows``)."""
        first = (len(self.cols["t"]) - 1) % 2  # the row just taken stays, so the step is even throughout
        for key, col in self.cols.items():
            self.cols[key] = array.array("d", col[first::2])
        self._n = 0  # the next kept row is the new ``every`` ticks after this one
        self.every *= 2

    def _stop_at_the_end(self, s: TickSample) -> None:
        w = self.walker
        if w.finished_at is not None and self.request_stop is not None and s.t > w.finished_at + 3.0:
            self.request_stop()
            self.request_stop = None

    def arrays(self) -> dict[str, np.ndarray]:
        """The columns recorded so far, one array each (a view: copy before the walk goes on)."""
        return {k: np.frombuffer(v, dtype=float) for k, v in self.cols.items()}

    def save(self, path: Path) -> Path:
        """The columns into ``path`` (a compressed ``.npz``; :func:`load_walk` reads it back),
        written beside it first and renamed, so a reader never finds half a file. A symlink
        is followed (its target is written, the link kept); what could not be written is
        removed (``OSError`` then)."""
        path = Path(os.path.realpath(path))
        tmp = path.with_name(path.name + ".part")
        try:
            with tmp.open("wb") as f:
                np.savez_compressed(f, **self.arrays())  # type: ignore[arg-type]  # numpy's stub takes a name for allow_pickle
            tmp.replace(path)
        except OSError:
            tmp.unlink(missing_ok=True)
            raise
        return path


def load_walk(path: Path) -> dict[str, np.ndarray]:
    """The columns :meth:`WalkRecorder.save` wrote; ``ValueError`` naming the file and what is
    wrong (not an ``.npz`` of numbers, a column missing, columns of different lengths);
    ``OSError`` if it cannot be read at all."""
    try:
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise ValueError("one array, not an .npz of columns")
        with z:
            cols = {k: np.asarray(z[k], dtype=float) for k in z.files}
    except (ValueError, TypeError, EOFError, zipfile.BadZipFile) as err:
        raise ValueError(f"{path}: not a walk record ({err})") from None
    missing = [c for c in COLUMNS if c not in cols]
    if missing:
        raise ValueError(f"{path}: not a walk record (no {', '.join(missing)})")
    lengths = {len(cols[c]) if cols[c].ndim == 1 else -1 for c in COLUMNS}
    if len(lengths) > 1 or -1 in lengths:
        raise ValueError(f"{path}: not a walk record (its columns are not one row per sample: {sorted(lengths)})")
    return cols


def walk_view(walker: Walker | RouteWalker, length_m: float, seed: int) -> RouteWalker | DemoWalkView:
    """``walker`` as the recorder and the figures see it: a route's walker as it is, the
    treadmill-and-route :class:`Walker` of the 800 m route as a :class:`DemoWalkView`."""
    return walker if isinstance(walker, RouteWalker) else DemoWalkView(walker, length_m, seed)
