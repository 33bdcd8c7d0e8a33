"""How a session service reaches its daemon and paces its trials, breaks and pauses."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class ServiceSettings:
    """Settings of one :class:`exo_pbbo.session.service.SessionService`.

    The protocol's numbers (strides per trial, speed margin, breaks) come from ``pbbo.yaml``'s
    ``protocol`` section; ``exo session run`` copies them in.
    """

    device_id: str = "exo1"
    connect: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    # Listening too (an ephemeral port) lets other peers, e.g. a panel in another process
    # that connects to the daemon, reach this service directly through zenoh's gossip.
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    mode: str = "peer"
    lease_ms: int = 3000
    zenoh_config: str | None = None
    strides_per_trial: int = 10
    settle_strides: int = 1  # strides after a switch that the wearer does not judge
    command_timeout_s: float = 5.0
    daemon_wait_s: float = 5.0  # s: no daemon by then is an error at once
    stride_timeout_s: float = 120.0  # a trial longer than this (wall) is an error: is the wearer walking?
    trial_retries: int = 3  # a trial lost this many times in a row ends the session with an error
    holder: str = ""  # who holds the exo's lease (default: this host and process)
    take_over: bool = False  # take the lease from a session whose laptop is known to be gone
    speed_margin_mps: float = 0.15  # m/s: the daemon's speed this far from the session's pauses it ...
    speed_strides: int = 3  # ... after this many strides in a row
    walking_budget_s: float = 900.0  # s of walking before a break (0: no breaks)
    break_s: float = 300.0  # s of rest
    walking_budget_per: str = "wearer_day"  # wearer_day: go on from the wearer's walking today since a rest; session: from 0
    break_assist: str = "table"  # what assists during a break or a pause: table or off
    break_resume: str = "manual"  # after a break: wait for "resume" (manual) or go on (auto)
    accept_min_va: float = 0.5  # a session validated below this is stored, not written into the table
