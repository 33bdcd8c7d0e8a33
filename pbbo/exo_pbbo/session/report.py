"""PNG figures of stored sessions, like the paper's: the proposals' torque curves over the
iterations (Fig. 5a), validation outcomes (Fig. 5c), optimized parameters per speed (Fig. 7)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from exo_pbbo.session.store import SessionStore
from exo_protocol.profile_curve import torque_curves

PHASE = np.linspace(0, 100, 201)


def profile_label(s: dict) -> str:
    """A session's curve in the per-speed figure: "kim 0.6 m/s (session 3, VA 1.00, accepted)"."""
    va = "" if s["va"] is None else f", VA {s['va']:.2f}"
    return f"{s['wearer']} {s['speed_mps']:g} m/s (session {s['id']}{va}{', accepted' if s['accepted'] else ''})"


def write_report(
    store: SessionStore, out: Path, session_id: int | None = None, progress: Callable[[int, int], None] | None = None
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    sessions = [store.session(session_id)] if session_id is not None else store.sessions()
    paths = []
    for i, s in enumerate(sessions):
        if progress is not None:
            progress(i, len(sessions))
        votes = store.votes(s["id"])
        opt = [v for v in votes if v.kind == "opt"]
        val = [v for v in votes if v.kind == "val"]
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        cmap = plt.get_cmap("viridis")
        for i, v in enumerate(opt):
            curves = torque_curves(np.array([v.x_a, v.x_b]), PHASE)
            for c in curves:
                axes[0].plot(PHASE, c, color=cmap(i / max(len(opt) - 1, 1)), lw=0.8, alpha=0.7)
        if s["best"]:
            axes[0].plot(PHASE, torque_curves(np.array([s["best"]]), PHASE)[0], "r", lw=2.5, label="optimized")
            axes[0].legend()
        axes[0].set(xlabel="gait cycle (%)", ylabel="interaction torque (Nm)", title=f"session {s['id']}: proposals (dark = early)")
        won = [1 if v.pref == (1 if v.optimized_is_a else -1) else 0 for v in val]
        axes[1].bar(range(1, len(won) + 1), won, color=["tab:green" if w else "tab:gray" for w in won])
        va = "" if s["va"] is None else f" VA = {s['va']:.2f}"
        axes[1].set(xlabel="validation pair", ylabel="optimized preferred", ylim=(0, 1.2), title=f"validation{va}")
        fig.suptitle(f"{s['wearer']} at {s['speed_mps']:g} m/s")
        fig.tight_layout()
        p = out / f"session-{s['id']}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
    done = [s for s in store.sessions() if s["best"]]
    if done and session_id is None:
        fig, ax = plt.subplots(1, 1, figsize=(6, 4))
        for s in done:  # the accepted rows solid, other sessions dashed
            ax.plot(PHASE, torque_curves(np.array([s["best"]]), PHASE)[0], ls="-" if s["accepted"] else "--", lw=2 if s["accepted"] else 1,
                    label=profile_label(s))  # fmt: skip
        ax.set(xlabel="gait cycle (%)", ylabel="interaction torque (Nm)", title="optimized profiles per speed (solid: accepted)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        p = out / "per-speed.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
    return paths
