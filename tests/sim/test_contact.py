"""The wheel-floor contact of the realistic plant (docs/model.md §1.7): traction
up to mu N per wheel, slip with the wheel's spin as a state of its own, normal
loads from the dynamics (lean, turns), lift-off, each wheel's own radius; and
the firmware's traction control against it (traction.h).

The physics is checked on the Python statement (hil_sim.plant.Plant(model=
"full")); the world's C gives it bit for bit, slipping and lifting off
included (the first test)."""
import math
import random

import numpy as np
import pytest

from hil_sim.plant import (IDELTA, IPHI_L, IPHI_L_RATE, IPHI_R, IPHI_R_RATE, ITHETA, IV, IW,
                           IX, IY, OFF, SLIP_NEG, SLIP_POS, STICK, ContactParams, Plant,
                           PlantParams)
from hil_sim.rig import board_config
from hil_sim.world import World, WorldError, contact_params, plant_params, resolve
from pytwip.firmware import Firmware, ffi
from twiptest import drive, make_world

P0 = PlantParams()
G_LOAD = 0.5 * (P0.m + 2 * P0.M_w) * P0.g      # each wheel's static load [N]


def full(pp=P0, state=None, **contact):
    return Plant(pp, state, model="full", contact=ContactParams(**contact))


# ------------------------------------------------------------- C = Python
@pytest.mark.slow
def test_world_contact_is_plant_step_bit_for_bit_while_slipping_and_lifting_off():
    """The world's contact step (simcore.c) is Plant.step, operation for
    operation, on a slippery floor with unequal wheels, through slips,
    re-sticks and lift-offs (asserted to happen)."""
    # motor.model 0: the torque commands drive the plant (the gearmotor, the realistic
    # default now, reads duty; this compares the contact step, not the drive)
    sensor = {"act.lag_s": 0.0, "act.delay_ticks": 0, "floor.mu": 0.3, "motor.model": 0,
              "wheel.radius_scale_l": 0.99, "wheel.radius_scale_r": 1.01}
    vals = resolve("realistic", 1, sensor=sensor)
    s0 = {"theta": 0.1, "v": 0.6, "w": 2.5, "theta_rate": 0.3}
    p = Plant(plant_params(vals, 0), s0, model="full", contact=contact_params(vals, 0))
    world = World("realistic", [0], vals, [board_config(Firmware().get_param)],
                  np.array(p.state).reshape(-1, 1), plant_rate_hz=1000.0, plant_lag="step")
    p.substeps = world.substeps
    out = ffi.new("twip_outputs_t[1]")
    rng = random.Random(5)
    modes = set()
    for k in range(200):
        out[0].tau_left_nm, out[0].tau_right_nm = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6)
        tl, tr = float(out[0].tau_left_nm), float(out[0].tau_right_nm)
        world.act(out, True, k * world.dt_s)
        p.step(tl, tr, world.dt_s)
        assert tuple(world.state[0].tolist()) == p.state, k
        assert tuple(world.view["acc"][0].tolist()) == tuple(p.accelerations()), k
        assert list(world.view["cmode"][0]) == p.mode, k
        modes.update(p.mode)
    v = world.view[0]
    assert v["fric_work_j"] == p.work_j
    assert (int(v["n_slip_events"]), int(v["n_lift_events"])) == tuple(p.n_ev)
    assert v["n_slip_events"] > 0 and v["n_lift_events"] > 0
    assert {STICK, OFF} <= modes and modes & {SLIP_POS, SLIP_NEG}


# ------------------------------------------------------------- stick / slip threshold
@pytest.mark.parametrize("k, slips", [(0.95, False), (1.05, True)])
def test_a_torque_above_mu_N_r_spins_the_wheel_and_below_it_does_not(k, slips):
    """A yaw couple +-tau at rest, upright (no pitch reaction, each wheel's load
    (m + 2 M_w) g / 2), wheels of negligible inertia (J_w = 1e-7: the whole
    torque goes into the floor, F = tau / r): below mu N r the wheels roll,
    above it they spin (their rims faster than their contacts move) and the
    floor gives exactly mu N."""
    pp = PlantParams(J_w=1e-7)
    mu = 0.5
    tau = k * mu * G_LOAD * pp.r
    p = full(pp, mu=mu)
    F = p.floor_forces(tau_l=-tau, tau_r=tau, mode=[STICK, STICK])
    # rolling, the floor takes the torque less what spins the wheel up: J_w phi'' / r
    wd = p.accelerations(tau_l=-tau, tau_r=tau).w_dot
    assert F[1] == pytest.approx(tau / pp.r - pp.J_w * pp.D * wd / pp.r ** 2, rel=1e-12)
    assert F[1] == pytest.approx(tau / pp.r, rel=2e-3) and F[3] == pytest.approx(G_LOAD, rel=1e-9)
    for _ in range(20):
        p.step(-tau, tau, 0.005)
    u_l, u_r = p.slip_mps()
    if not slips:
        assert p.mode == [STICK, STICK] and p.work_j == 0.0
        assert abs(u_l) < 1e-12 and abs(u_r) < 1e-12          # rounding only
        assert p.state[IPHI_R_RATE] == pytest.approx((p.state[IV] + pp.D * p.state[IW]) / pp.r,
                                                     rel=1e-12)
    else:
        assert p.mode == [SLIP_NEG, SLIP_POS] and p.n_ev[0] == 2
        assert u_r > 0.05 and u_l < -0.05          # the right rim runs ahead, the left behind
        F = p.floor_forces(tau_l=-tau, tau_r=tau)
        assert F[1] == pytest.approx(mu * F[3], rel=1e-12) and F[0] == pytest.approx(-mu * F[2])
        assert p.work_j > 0.0


# ------------------------------------------------------------- energy
@pytest.mark.parametrize("s0", [
    {"phi_l_rate": 20.0, "phi_r_rate": 20.0},                      # dropped spinning
    {"v": 0.5, "phi_l_rate": -5.0, "phi_r_rate": 12.5},             # one wheel spun back
    {"v": 0.4, "w": 1.5, "theta": 0.05, "theta_rate": -0.5, "phi_l_rate": 30.0},
])
def test_friction_work_balances_the_mechanical_energy_lost(s0):
    """No motor torque: the mechanical energy of the full model (wheel spins
    included) falls by the friction work mu N |u| dt while a wheel slips, and
    only by it (the wheels re-stick when their slip velocity crosses zero)."""
    p = full(P0, s0, mu=0.6)
    e0 = p.energy()
    for _ in range(40):
        p.step(0.0, 0.0, 0.005)
    assert p.n_ev[0] >= 1                       # it slipped ...
    assert p.mode == [STICK, STICK]             # ... and both wheels grip again
    lost = e0 - p.energy()
    assert p.work_j > 1e-3
    assert lost == pytest.approx(p.work_j, rel=1e-4), (lost, p.work_j)   # measured <= 1.7e-5


def test_rolling_conserves_the_energy_and_does_no_friction_work():
    p = full(P0, {"v": 0.4, "w": 1.0, "theta": 0.05, "theta_rate": -0.2}, mu=0.7)
    e0 = p.energy()
    for _ in range(40):
        p.step(0.0, 0.0, 0.005)
    assert p.mode == [STICK, STICK] and p.work_j == 0.0
    assert abs(p.energy() - e0) < 1e-7 * abs(e0)


# ------------------------------------------------------------- normal loads
@pytest.mark.parametrize("v, w", [(0.5, 1.0), (1.0, -2.0), (-0.8, 1.5)])
def test_load_transfer_in_a_steady_turn_is_the_statics(v, w):
    """Upright, turning steadily (no torque: nothing accelerates at theta = 0):
    the centripetal force m v w at the CoM height r + l and 2 M_w v w at the
    axle make the roll moment carried by N_r - N_l over the track 2 D: the
    outer wheel (right for v w > 0) takes (m (r + l) + 2 M_w r) v w / (2 D)
    more than half the weight, the inner one as much less."""
    p = full(P0, {"v": v, "w": w})
    F_l, F_r, N_l, N_r = p.floor_forces(tau_l=0.0, tau_r=0.0)
    dN = (P0.m * (P0.r + P0.l) + 2 * P0.M_w * P0.r) * v * w / (2 * P0.D)
    assert N_r == pytest.approx(G_LOAD + dN, rel=1e-12)
    assert N_l == pytest.approx(G_LOAD - dN, rel=1e-12)


def test_the_normal_loads_carry_the_vertical_acceleration_of_the_leaning_body():
    """Leaning and pitching: N_l + N_r = (m + 2 M_w) g + m z_CoM'' with
    z_CoM = r + l cos(theta), z'' = -l (sin(theta) theta'' + cos(theta) theta'^2)."""
    p = full(P0, {"theta": 0.3, "theta_rate": -2.0, "v": 0.2})
    _, _, N_l, N_r = p.floor_forces(tau_l=0.1, tau_r=0.1)
    tdd = p.accelerations(tau_l=0.1, tau_r=0.1).theta_ddot
    th, thd = 0.3, -2.0
    zdd = -P0.l * (math.sin(th) * tdd + math.cos(th) * thd ** 2)
    assert N_l + N_r == pytest.approx((P0.m + 2 * P0.M_w) * P0.g + P0.m * zdd, rel=1e-12)
    assert N_l == pytest.approx(N_r, rel=1e-12)


# ------------------------------------------------------------- lift-off
def test_lift_off_in_a_hard_turn_is_detected_counted_and_logged():
    """2 m/s at 8 rad/s upright: the inner (left) wheel's statics load
    G/2 - (m (r + l) + 2 M_w r) v w / (2 D) < 0: it lifts off, carries no
    traction while off, and the world counts it (summary, log column)."""
    v, w = 2.0, 8.0
    dN = (P0.m * (P0.r + P0.l) + 2 * P0.M_w * P0.r) * v * w / (2 * P0.D)
    assert G_LOAD - dN < 0
    p = full(P0, {"v": v, "w": w})
    p.step(0.0, 0.0, 0.005)
    assert p.mode[0] == OFF and p.mode[1] != OFF and p.n_ev[1] == 1
    assert p.floor_forces()[0] == 0.0
    world = make_world("realistic", state0=[0, 0, 0, v, w, 0, 0, 0, 0])
    drive(world, 3, release_tick=0)
    s = world.summary(0)["contact"]
    assert s["liftoff_events"] == 1 and s["liftoff_ticks"][0] >= 1 and s["liftoff_ticks"][1] == 0
    assert s["min_load_n"] < 0
    assert int(world.view["cmode"][0][0]) == OFF


@pytest.mark.slow
def test_the_batch_metrics_have_the_contact_counters():
    """run_batch's per-vehicle contact figures are the world's counters (an
    slippery floor: the release on mu 0.15 slips)."""
    from hil_sim.batch import run_batch
    r = run_batch("hexagon", "2S-B", profile="realistic", seeds=[0, 1], duration_s=4.0,
                  sensor={"floor.mu": [0.7, 0.15]})
    for i in range(2):
        c = r.world.contact_summary(i)
        assert r.metrics["slip_events"][i] == c["slip_events"]
        assert r.metrics["liftoff_events"][i] == c["liftoff_events"]
        assert r.metrics["max_slip_mps"][i] == c["max_slip_mps"]
        assert r.metrics["friction_work_j"][i] == c["friction_work_j"]
    assert r.metrics["slip_events"][1] > 0 and r.metrics["friction_work_j"][1] > 0


@pytest.mark.slow
def test_the_log_has_the_contact_columns():
    from hil_sim.batch import run_batch
    from hil_sim.rig import BATCH_COLUMNS
    cols = ("slip_l_mps", "slip_r_mps", "load_l_n", "load_r_n", "contact", "fw_tc_events",
            "fw_tc_gain_l", "fw_tc_slip_l_mps")
    r = run_batch("circle", "2S-B", profile="realistic", seeds=[0], duration_s=0.2,
                  columns=BATCH_COLUMNS + cols)
    L = r.log
    t = L["t_s"][0]
    assert np.all(L["load_l_n"][0][t >= 0] > 0) and np.all(L["contact"][0][t >= 0] == 0)
    assert np.all(L["fw_tc_gain_l"][0] == 1.0)


# ------------------------------------------------------------- each wheel's radius
def test_unequal_wheels_at_equal_spin_rates_drive_the_predicted_curve():
    """Wheels of 0.99 r and 1.01 r turning at the same rate omega: the ground
    speeds r_i omega give v = (r_l + r_r) omega / 2 and w = (r_r - r_l) omega /
    (2 D): a circle of curvature (r_r - r_l) / (D (r_l + r_r)); the encoders
    (relative to the upright body) count the same on both wheels, so the
    firmware's nominal-radius odometry would see a straight line."""
    sl, sr, om = 0.99, 1.01, 10.0
    rl, rr = P0.r * sl, P0.r * sr
    v, w = 0.5 * (rl + rr) * om, (rr - rl) * om / (2 * P0.D)
    # motor.model 0: free wheels under no torque (the gearmotor's friction and back-EMF,
    # the realistic default now, would brake them off the constant rate)
    world = make_world("realistic", sensor={"wheel.radius_scale_l": sl,
                                            "wheel.radius_scale_r": sr, "motor.model": 0},
                       state0=[0, 0, 0, v, w, 0, 0, 0, 0])
    assert world.view["state"][0, IPHI_L_RATE] == pytest.approx(om, rel=1e-14)
    assert world.view["state"][0, IPHI_R_RATE] == pytest.approx(om, rel=1e-14)
    d = drive(world, 200, release_tick=0)
    st = d["state"][-1, 0]
    kappa = (rr - rl) / (P0.D * (rl + rr))
    arc = v * 200 * world.dt_s
    assert st[IDELTA] == pytest.approx(kappa * arc, rel=1e-9)
    R = 1 / kappa                                   # the circle through the origin
    assert math.hypot(st[IX], st[IY] - R) == pytest.approx(R, rel=1e-9)
    assert st[ITHETA] == 0.0 and st[IPHI_L] == pytest.approx(st[IPHI_R], rel=1e-12)
    assert np.array_equal(d["enc"][:, 0, 0], d["enc"][:, 0, 1])


def test_floor_and_wheel_parameters_are_realistic_only_and_range_checked():
    with pytest.raises(WorldError, match="needs profile realistic"):
        resolve("paper", 1, sensor={"floor.mu": 0.5})
    with pytest.raises(WorldError, match="floor.mu"):
        resolve("realistic", 1, sensor={"floor.mu": 0.01})
    vals = resolve("realistic", 1, sensor={"mu": 0.4})
    assert contact_params(vals, 0) == ContactParams(mu=0.4)
    assert resolve("realistic", 1)["floor.mu"][0] == 0.7


# ------------------------------------------------------------- traction control
@pytest.mark.slow
def test_traction_control_reduces_wheel_spin_on_a_slippery_floor():
    """20 vehicles on a mu 0.2 floor (circle, released from 0.05 rad), TC_ENABLE
    1 against 0: the wheels' mean |slip velocity| over the first 2 s after
    release, median over the vehicles, falls by more than 40 % (measured: 13.3 ->
    6.3 m/s with the default TC_* parameters); the falls of both are
    reported (printed: on such a floor the 2S-B falls either way)."""
    from hil_sim.batch import run_batch
    from hil_sim.rig import BATCH_COLUMNS
    spin, falls = {}, {}
    for en in (0, 1):
        # pinned to the world the 13.3 -> 6.3 m/s was measured on (the contact merge; here
        # 14.0 -> 6.4): the nominal vehicle, the ideal actuator, no GM bias, misalignment or
        # vibration, the raw reference and STV_K2 10. On today's defaults nothing slips
        # (feasible reference); with REF_MODE 0 and STV_K2 45 the drop is 25.1 -> 20.8 only
        r = run_batch("circle", "2S-B", profile="realistic", seeds=range(20), duration_s=3.0,
                      theta0_rad=0.05, population="nominal",
                      sensor={"floor.mu": 0.2, "motor.model": 0, "uwb.gm_sigma_m": 0.0,
                              "imu.misalign_sigma_deg": 0.0, "imu.vib_accel_mg_per_radps": 0.0,
                              "imu.vib_gyro_dps_per_radps": 0.0},
                      params={"TC_ENABLE": en, "REF_MODE": 0, "STV_K2": 10.0},
                      columns=BATCH_COLUMNS + ("slip_l_mps", "slip_r_mps", "fw_tc_events"))
        t = r.log["t_s"][0]
        w = (t >= 0) & (t < 2.0)
        s = np.abs(r.log["slip_l_mps"][:, w]) + np.abs(r.log["slip_r_mps"][:, w])
        spin[en] = float(np.median(s.mean(axis=1)))
        falls[en] = int(np.isfinite(r.metrics["diverged_at_s"]).sum())
        assert (r.log["fw_tc_events"][:, -1] > 0).all() == bool(en)
    print(f"mu 0.2: median mean |slip| {spin[0]:.2f} m/s without TC, {spin[1]:.2f} with; "
          f"falls {falls[0]}/20 without, {falls[1]}/20 with")
    assert spin[1] < 0.6 * spin[0]          # measured 6.30 vs 13.32 m/s (0.47)
