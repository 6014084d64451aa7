"""Push recovery (firmware/include/twip/recovery.h, docs/firmware.md "Push
recovery") on a pushed population, through the batch runner (``pytwip mc``).

40 vehicles of the default population on the circle (9 s runs, so the push
comes at 3-6 s), each shoved once by 2 N s at a random time and direction
(``pytwip.mc.push_plan``), with the realistic profile's push recovery
(RCV_ENABLE 1) and, for the record, without it (RCV_ENABLE 0, the firmware
before it). Measured on this tree: without, 17 fall and 11 are back within
0.15 m within 2 s of the push; with, 15 fall and 21 are back.

The bound: at least half the vehicles (20 of 40) back within 0.15 m of the
path within 2 s of the push (the issue's "back within" figure), which the
firmware without recovery misses (11), and no vehicle more falls than
without recovery. Not every push can be caught at all: 2 N s along the
heading at the circle's 0.5 m/s leaves the vehicle faster than its motors'
no-torque speed when the push is forward (tools/analysis/push_capture.py),
so "no falls" is not the bound.
"""
import numpy as np
import pytest

from pytwip import mc

N, PUSH_NS, DURATION_S = 40, 2.0, 9.0


def _run(params=None):
    r = mc.run_mc("default", "circle", n=N, seed0=0, duration_s=DURATION_S, jobs=1,
                  push_ns=PUSH_NS, params=params)
    f = r.figures
    return int(np.sum(f["fell"])), int(np.sum(f["push_back_s"] <= mc.PUSH_BACK_S))


@pytest.mark.slow
def test_push_recovery_brings_half_the_pushed_vehicles_back_within_2_s():
    falls_on, back_on = _run()                       # the realistic default: on
    falls_off, back_off = _run({"RCV_ENABLE": 0})
    assert back_off < N // 2, (back_off, "the firmware without recovery was expected to miss it")
    assert back_on >= N // 2, (falls_on, back_on)
    assert falls_on <= falls_off, (falls_on, falls_off)


def test_a_recovery_at_the_release_does_not_rewind_the_path_past_its_start():
    """The raw circle (REF_MODE 0) moves from the release, where the release's tilt
    rate starts a recovery; its rejoin projection, seen from inside the circle, used
    to walk the trajectory clock back by 13 s in one second (seed 36 with the 1 kHz
    plant; seed 33 here), and the vehicle then stood while the reference, held at
    the path's start, pulled it 1.07 m behind. One recovery's shift is now bounded by
    twice its elapsed time, and the trajectory time by the path's start
    (firmware/include/twip/recovery.h)."""
    from hil_sim.runner import run_sil
    from pytwip.firmware import Firmware
    fws = []

    def factory(*a, **k):
        fws.append(Firmware(*a, **k))
        return fws[-1]

    r = run_sil("circle", seed=33, duration_s=10.0, profile="realistic", link="none",
                population="nominal", params={"STV_K2": 10.0, "REF_MODE": 0},
                firmware_factory=factory,
                sensor_overrides={"motor.model": 0, "uwb.gm_sigma_m": 0.0,
                                  "imu.misalign_sigma_deg": 0.0,
                                  "imu.vib_accel_mg_per_radps": 0.0,
                                  "imu.vib_gyro_dps_per_radps": 0.0})
    L = r.log
    t = L["t_s"]
    err = np.hypot(L["x_m"] - L["ref_x_m"], L["y_m"] - L["ref_y_m"])
    rcv = fws[-1].raw.rcv
    assert rcv.n_events >= 1                       # the recovery did start
    assert err[t > 8.0].max() < 0.1                # and the vehicle is back on the path
    assert rcv.shift_s >= -float(t[-1])            # the path never rewound past its start
    assert np.all(np.diff(L["ref_x_m"][t > 5.0]) != 0.0)   # the reference moves on
