"""Actuator models: commanded wheel torques -> torques applied to the plant.

Seam (same shape as the sensor models)::

    act.reset(seed)
    tau_l, tau_r = act.apply(tick, tau_l_cmd, tau_r_cmd)   # [N m], held for the tick

Profile ``paper``: ``IdealActuators`` (torques as commanded, optionally
clamped per wheel). A ``realistic`` model (motor lag, torque-speed limit,
deadband) can replace it with the same two methods.
"""
from __future__ import annotations

import math


class IdealActuators:
    """Torques as commanded; if ``tau_max_nm`` is given each wheel is clamped
    to [-tau_max_nm, +tau_max_nm]. A non-finite command raises ValueError
    (a real driver has no meaning for NaN; the sim reports it loudly)."""

    def __init__(self, tau_max_nm: float | None = None) -> None:
        if tau_max_nm is not None:
            if isinstance(tau_max_nm, bool) or not isinstance(tau_max_nm, (int, float)):
                raise ValueError(f"tau_max_nm must be a number or None, got {tau_max_nm!r}")
            tau_max_nm = float(tau_max_nm)
            if not (math.isfinite(tau_max_nm) and tau_max_nm > 0.0):
                raise ValueError(f"tau_max_nm must be positive and finite, got {tau_max_nm!r}")
        self.tau_max_nm = tau_max_nm
        self.saturated = False  #: True if the last apply() clamped either wheel

    def reset(self, seed: int | None = None) -> None:
        self.saturated = False

    def apply(self, tick: int, tau_l_cmd: float, tau_r_cmd: float) -> tuple:
        tl = float(tau_l_cmd)
        tr = float(tau_r_cmd)
        if not (math.isfinite(tl) and math.isfinite(tr)):
            raise ValueError(f"non-finite torque command ({tau_l_cmd!r}, {tau_r_cmd!r})")
        lim = self.tau_max_nm
        if lim is None:
            self.saturated = False
            return tl, tr
        cl = min(max(tl, -lim), lim)
        cr = min(max(tr, -lim), lim)
        self.saturated = (cl != tl) or (cr != tr)
        return cl, cr


def make_actuators(profile: str = "paper", *, tau_max_nm: float | None = None):
    if profile == "paper":
        return IdealActuators(tau_max_nm)
    if profile == "realistic":
        raise NotImplementedError("the realistic actuators live in hil_sim.world (RealisticActuators, make_world)")
    raise ValueError(f"unknown actuator profile {profile!r}")
