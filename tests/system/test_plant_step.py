"""Plant step size: the SIL's results at a 400 Hz plant (RK4, motor lag and
IMU input samples every 2.5 ms; the IMU still samples at 1 kHz, interpolating)
against the 1 kHz reference the runner uses. Measured (seed 0, link none):
paper hexagon: path differs by at most 8.9 mm, tilt by 0.016 rad, summary
metrics by < 1 %; realistic circle: path 4.7 mm, tilt 0.029 rad, metrics
< 1 %. (tools/bench/plant_step.py prints the whole study, 200 Hz included.)
Tolerances: path 2 cm, tilt 0.05 rad, metrics 3 %."""
import numpy as np
import pytest

from hil_sim.runner import run_sil

METRICS = ("max_pos_err_m", "est_rms_pos_err_m", "est_rms_theta_err_rad")
#: absolute floors of the 3 % (same unit as the metric). The tilt estimate's RMS
#: error on the realistic circle was 41.8 mrad before the level trim and the online
#: rate bias (docs/firmware.md, "The tilt estimate in the realistic world"; 3 % of
#: it 1.25 mrad) and is 3.3 mrad with them, where 3 % (0.1 mrad) is what the plant
#: step itself moves it (1000 Hz 3.26, 400 Hz 3.16 mrad): 0.5 mrad, still tighter
#: than the bound was.
FLOOR = {"est_rms_theta_err_rad": 0.0005}


@pytest.mark.slow
@pytest.mark.parametrize("traj,profile", [("hexagon", "paper"), ("circle", "realistic")])
def test_400hz_plant_matches_the_1khz_reference(traj, profile):
    # the ideal actuator's motor lag (motor.model 0), the world this study measured;
    # the gearmotor (the realistic default now) differs: 0.2 m path, 0.22 rad tilt
    # between 400 Hz and 1 kHz even on the nominal vehicle (not yet studied)
    sen = {"motor.model": 0} if profile == "realistic" else None   # (paper: always 0)
    ref = run_sil(traj, profile=profile, link="none", plant_rate_hz=1000.0,
                  sensor_overrides=sen)
    r = run_sil(traj, profile=profile, link="none", plant_rate_hz=400.0,
                sensor_overrides=sen)
    assert ref.summary["plant_rate_hz"] == 1000.0 and r.summary["plant_rate_hz"] == 400.0
    assert not r.summary["diverged"]
    n = min(len(ref.log["t_s"]), len(r.log["t_s"]))
    path = np.hypot(r.log["x_m"][:n] - ref.log["x_m"][:n], r.log["y_m"][:n] - ref.log["y_m"][:n])
    assert np.nanmax(path) < 0.02
    assert np.nanmax(np.abs(r.log["theta_rad"][:n] - ref.log["theta_rad"][:n])) < 0.05
    for m in METRICS:
        a, b = ref.summary[m], r.summary[m]
        assert abs(a - b) <= max(0.03 * abs(a), FLOOR.get(m, 0.0)), (m, a, b)
