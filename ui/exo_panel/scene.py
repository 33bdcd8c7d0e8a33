"""The 3D scene: the wearer's legs and the exo, animated from telemetry.

World frame: z up, x the walking direction, y to the wearer's left (viser's default up is
+z). Each hip is a frame at the hip joint whose rotation about its y axis is the measured
hip angle (``q_l`` / ``q_r``, flexion positive: the knee goes forward); the thigh, the
exo's thigh link and cuff hang in that frame. The interaction torque (the NDOB estimate,
``tau_hat``, what the wearer feels) is an arrow at each cuff, perpendicular to the thigh,
pointing the way it pushes the thigh (forward: flexion), ``ARROW_M_PER_NM`` long per Nm and
coloured by its sign. The knee is not measured: the shank is drawn in line with the thigh,
faintly.

Per refresh only the two hip rotations, the two arrows and the two torque labels change, and
each is sent only when it differs from what the browsers already have: a few hundred bytes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import viser

HIP_Z = 0.92  # m, hip joints above the floor
HIP_Y = 0.09  # m, each hip joint from the midline
THIGH_M = 0.42
SHANK_M = 0.43
CUFF_Z = -0.30  # m along the thigh, from the hip joint
CUFF_R = 0.078  # m, the cuff's radius (the arrow starts at its surface)
ACTUATOR_Y = 0.085  # m, the motor outside the hip joint
ARROW_M_PER_NM = 0.02  # 10 Nm draws a 20 cm arrow
MIN_ARROW_NM = 0.3  # below this no arrow is drawn (zero length has no direction)
SKY_LIGHT = 1.6  # the sky/ground light's intensity: every face of the body lit, none black

SKIN = (233, 196, 166)
CLOTH = {"left": (76, 110, 245), "right": (92, 124, 250)}
SHANK = (160, 176, 214)
EXO = (52, 58, 64)
MOTOR = (134, 142, 150)
STALE = (200, 204, 208)
FLEXION = (47, 158, 68)  # green: pushes the thigh forward
EXTENSION = (232, 89, 12)  # orange: pushes it back
FAULT = (201, 42, 42)


def hip_wxyz(q: float) -> tuple[float, float, float, float]:
    """The rotation of a hip frame for hip angle ``q`` (rad, flexion positive): about -y, so
    the thigh (local -z) swings towards +x, the walking direction."""
    return (math.cos(q / 2.0), 0.0, -math.sin(q / 2.0), 0.0)


def arrow_points(tau: float) -> np.ndarray:
    """The torque arrow in the hip frame: (1, 2, 3) start and end, from the cuff's surface on
    the side it pushes towards, ``ARROW_M_PER_NM`` per Nm along x (positive: forward)."""
    side = 1.0 if tau >= 0 else -1.0
    x0 = side * CUFF_R
    return np.array([[[x0, 0.0, CUFF_Z], [x0 + ARROW_M_PER_NM * tau, 0.0, CUFF_Z]]], dtype=np.float32)


@dataclass
class _Leg:
    hip: viser.FrameHandle
    thigh: viser.CylinderHandle
    cuff: viser.CylinderHandle
    motor: viser.CylinderHandle
    arrow: viser.ArrowsHandle
    label: viser.LabelHandle
    side: str
    q: float | None = None
    arrow_key: tuple | None = None
    label_text: str = ""


class ExoScene:
    """The legs and the exo in one server's scene; :meth:`update` moves them."""

    def __init__(self, server: viser.ViserServer) -> None:
        sc = server.scene
        server.scene.set_up_direction("+z")
        # From the wearer's right and ahead: both legs apart, the walking direction left to right.
        server.initial_camera.position = (1.1, -1.65, 1.2)
        server.initial_camera.look_at = (0.0, 0.0, 0.78)
        # Lit by viser's two directional lights and a sky/ground light, with neither an
        # environment map nor shadows: a browser without a GPU (software WebGL) spends seconds
        # filtering an environment map whenever the page opens and renders the scene three more
        # times per frame for cascaded shadows; none of it tells anyone more about the gait.
        sc.configure_environment_map(None)
        sc.configure_default_lights(enabled=True, cast_shadow=False)
        sc.add_light_hemisphere("/light/sky", sky_color=(255, 255, 255), ground_color=(170, 160, 150), intensity=SKY_LIGHT)
        sc.add_grid("/floor", width=3.0, height=3.0, cell_size=0.25, position=(0.0, 0.0, 0.0), shadow_opacity=0.0)
        # The body: pelvis, torso and head, still; the exo's belt and backpack on it.
        sc.add_box("/body/pelvis", color=CLOTH["left"], dimensions=(0.2, 0.30, 0.16), position=(0.0, 0.0, HIP_Z + 0.03))
        sc.add_box("/body/torso", color=SKIN, dimensions=(0.2, 0.34, 0.48), position=(0.0, 0.0, HIP_Z + 0.36), opacity=0.85)
        sc.add_icosphere("/body/head", radius=0.1, color=SKIN, position=(0.0, 0.0, HIP_Z + 0.74), opacity=0.85)
        sc.add_box("/exo/belt", color=EXO, dimensions=(0.24, 0.40, 0.07), position=(0.0, 0.0, HIP_Z + 0.09))
        sc.add_box("/exo/pack", color=EXO, dimensions=(0.10, 0.26, 0.24), position=(-0.17, 0.0, HIP_Z + 0.20))
        self.status_label = sc.add_label(
            "/exo/status", "", position=(0.0, 0.0, HIP_Z + 0.95), anchor="bottom-center", font_screen_scale=1.6
        )
        self.legs = {side: self._leg(sc, side, 1.0 if side == "left" else -1.0) for side in ("left", "right")}
        self.stale: bool | None = None
        self.fault: bool | None = None
        self.status_text = ""

    @staticmethod
    def _leg(sc: viser.SceneApi, side: str, y: float) -> _Leg:
        base = f"/exo/{side}"
        hip = sc.add_frame(f"{base}/hip", show_axes=False, position=(0.0, y * HIP_Y, HIP_Z))
        thigh = sc.add_cylinder(f"{base}/hip/thigh", radius=0.065, height=THIGH_M, color=CLOTH[side], position=(0.0, 0.0, -THIGH_M / 2))
        sc.add_icosphere(f"{base}/hip/knee", radius=0.055, color=SHANK, position=(0.0, 0.0, -THIGH_M), opacity=0.6)
        sc.add_cylinder(
            f"{base}/hip/shank",
            radius=0.048,
            height=SHANK_M,
            color=SHANK,
            position=(0.0, 0.0, -THIGH_M - SHANK_M / 2),
            opacity=0.45,
        )
        # The exo: motor on the hip's axis (a cylinder along y), a link down the thigh's
        # outside, a cuff round the thigh.
        side_wxyz = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)
        motor = sc.add_cylinder(
            f"{base}/motor", radius=0.058, height=0.06, color=MOTOR, wxyz=side_wxyz, position=(0.0, y * (HIP_Y + ACTUATOR_Y), HIP_Z)
        )
        sc.add_box(f"{base}/hip/link", color=EXO, dimensions=(0.04, 0.02, 0.30), position=(0.0, y * ACTUATOR_Y, -0.16))
        cuff = sc.add_cylinder(f"{base}/hip/cuff", radius=CUFF_R, height=0.07, color=EXO, position=(0.0, 0.0, CUFF_Z), opacity=0.9)
        arrow = sc.add_arrows(
            f"{base}/hip/torque",
            points=arrow_points(MIN_ARROW_NM),
            colors=FLEXION,
            shaft_radius=0.014,
            head_radius=0.034,
            head_length=0.05,
            visible=False,
        )
        # The numbers stay put below the feet, one above the other on the wearer's axis (the
        # middle of the view), so the legs never cover them and a narrow view never cuts them.
        label = sc.add_label(
            f"/exo/{side}_torque_label",
            "",
            position=(0.0, 0.0, -0.04 if side == "left" else -0.17),
            anchor="top-center",
            font_screen_scale=1.4,
        )
        return _Leg(hip, thigh, cuff, motor, arrow, label, side)

    def update(self, q: dict[str, float], tau: dict[str, float], stale: bool, fault: bool, status_text: str) -> None:
        """Pose the legs at hip angles ``q`` (rad) with interaction torques ``tau`` (Nm), per
        side ('left', 'right'); NaN leaves a leg where it was. ``stale``: grey, no arrows;
        ``fault``: the motors red. ``status_text`` floats above the wearer ('' for none)."""
        if stale != self.stale:
            self.stale = stale
            for leg in self.legs.values():
                leg.thigh.color = STALE if stale else CLOTH[leg.side]
                leg.cuff.color = STALE if stale else EXO
                if stale:
                    leg.arrow.visible = False
                    leg.arrow_key = None
                    leg.label.text = leg.label_text = ""
        if fault != self.fault:
            self.fault = fault
            for leg in self.legs.values():
                leg.motor.color = FAULT if fault else MOTOR
        if status_text != self.status_text:
            self.status_text = status_text
            self.status_label.text = status_text
        if stale:
            return
        for side, leg in self.legs.items():
            qa = q.get(side, math.nan)
            if qa == qa and (leg.q is None or abs(qa - leg.q) > 1e-4):
                leg.q = qa
                leg.hip.wxyz = hip_wxyz(qa)
            t = tau.get(side, math.nan)
            if t != t:
                continue
            shown = abs(t) >= MIN_ARROW_NM
            key = (round(t, 2),) if shown else None
            if key != leg.arrow_key:
                if shown:
                    leg.arrow.points = arrow_points(t)
                    leg.arrow.colors = np.array(FLEXION if t > 0 else EXTENSION, dtype=np.uint8)
                if (leg.arrow_key is None) != (key is None):
                    leg.arrow.visible = shown
                leg.arrow_key = key
            text = f"{side} hip {t:+.1f} Nm"
            if text != leg.label_text:
                leg.label.text = leg.label_text = text
