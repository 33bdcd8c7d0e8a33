"""How one panel process runs: what it connects to, its two web servers, its refresh rates and layout."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class PanelSettings:
    """One panel process (``exo panel``'s options); the views read its layout from it."""

    device_id: str = "exo1"
    connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    host: str = "127.0.0.1"
    port: int = 8080
    observer_port: int | None = 8081
    update_hz: float = 40.0  # pushes only when data changed: telemetry arrives at 30 batches/s
    # The 3D pose's updates per second (None: at every push). Each one has every browser draw
    # the scene again for a moment: a browser without a GPU spends a core on it at every push.
    scene_hz: float | None = None
    window_s: float = 4.0  # live plots show the last few gait cycles
    plot_points: int = 400  # at most this many samples per live-plot series (every k-th, the newest always)
    zenoh_config: str | None = None
    # Telemetry stream: auto (full near the exo, remote across the internet), full or remote
    # (exo_panel.stream).
    stream: str = "auto"
    # px: fit 1280 px wide screens with room for the 3D scene between (1920 x 1080 at 150 % is 1280 x 720)
    panel_width_px: int = 600  # the main (right) panel: state and actions
    plots_width_px: int = 440  # the live plots (left); the 3D scene takes what is between
