"""The world (hil_sim.world): the parameter registry and ``resolve``, the World's
construction, the actuators, pushes and floor bumps, the random streams (same
seed, same world; one stream per model; vehicle k of a batch = the single run
with its seed), and a few short closed-loop runs on the rig.

The sensors' models are tests/sim/test_sensors.py's, the faults' parsing and
timing tests/sim/test_faults.py's. Statistical bounds say in a comment how they
follow from the model; the samples are many enough that a correct model passes
with a wide margin while a wrong formula (a factor, a sign, a missing term)
fails."""
import math

import numpy as np
import pytest

from hil_sim.plant import IV, IW, ITHETA, ITHETA_RATE, Plant, PlantParams
from hil_sim.world import (ALIASES, PAPER_OK, PAPER_VALUES, PARAMS, PLANT_INTEGRATOR,
                           PLANT_NAMES, DLPF_TABLE, World, WorldError, canonical, dlpf_filter,
                           resolve, sensor_names)
from twiptest import default_board, drive, make_world

DT = 0.005          # the default firmware's control tick (SYS_RATE_HZ 200)


# ----------------------------------------------------------------- the registry
def test_every_parameter_has_unit_doc_and_a_default_inside_its_range():
    assert len(PARAMS) > 40
    for name, p in PARAMS.items():
        assert p.name == name and "." in name, name
        assert p.unit.strip() and p.doc.strip(), name
        assert p.lo <= p.hi, name
        if p.zero_means:
            # the default 0 stands for a firmware value; an explicit value must be > 0
            assert p.default == 0.0, name
            with pytest.raises(WorldError, match="leave it out"):
                p.check(np.array([0.0]))
            continue
        assert p.lo <= p.default <= p.hi, name
        if p.lo_open:
            assert p.default > p.lo, name
        p.check(np.array([float(p.default)]))          # the default passes its own check
        if p.integer:
            assert p.default == round(p.default), name


def test_aliases_unique_and_resolve_to_their_parameter():
    seen = set(PARAMS)
    for p in PARAMS.values():
        for a in p.aliases:
            assert a not in seen, f"alias {a} used twice"
            seen.add(a)
            assert ALIASES[a] == p.name
            group = "plant" if p.name.startswith("plant.") else "sensor"
            assert canonical(a, group) == p.name
            assert canonical(a.upper() if group == "sensor" else a, group) == p.name
    # the aliases the CLI documents
    for a, name in (("uwb.sigma", "uwb.sigma_m"), ("uwb.rate", "uwb.rate_hz"),
                    ("act.tau_max", "act.tau_max_nm"), ("act.lag", "act.lag_s"),
                    ("act.delay", "act.delay_ticks"), ("encoders.cpr", "enc.cpr"),
                    ("enc.glitch", "enc.glitch_counts")):
        assert canonical(a) == name
        val = 0.5 if PARAMS[name].hi >= 0.5 else PARAMS[name].hi
        val = 2.0 if PARAMS[name].integer else val
        v = resolve("realistic", 1, sensor={a: val})
        assert v[name][0] == val


def test_sensor_names_are_the_non_plant_parameters():
    names = sensor_names()
    assert names == sorted(n for n in PARAMS if not n.startswith("plant."))
    for must in ("uwb.rate_hz", "uwb.sigma_m", "enc.cpr", "enc.glitch_counts", "act.tau_max_nm",
                 "imu.gyro_noise_dps_rthz", "imu.dlpf_filter", "bump.rate_hz", "fault.nlos_s"):
        assert must in names
    for n in names:
        assert canonical(n) == n
    # the vehicle's parameters and the equations' selector (docs/model.md §1.6)
    assert ({f"plant.{n}" for n in PLANT_NAMES} | {"plant.model"}
            == {n for n in PARAMS if n.startswith("plant.")})


def test_resolve_defaults_per_vehicle_arrays_and_overrides():
    v = resolve("realistic", 3)
    assert set(v) == set(PARAMS)
    for name, p in PARAMS.items():
        assert v[name].shape == (3,) and np.all(v[name] == p.default), name
    v = resolve("realistic", 3, sensor={"uwb.sigma_m": [0.1, 0.2, 0.3], "act.lag": 0.02},
                plant={"m": 2.4, "plant.l": [0.1, 0.12, 0.14]})
    assert list(v["uwb.sigma_m"]) == [0.1, 0.2, 0.3]
    assert list(v["act.lag_s"]) == [0.02] * 3
    assert list(v["plant.m"]) == [2.4] * 3                 # bare plant names ...
    assert list(v["plant.l"]) == [0.1, 0.12, 0.14]          # ... and plant.NAME
    src = [0.1, 0.2, 0.3]
    v = resolve("realistic", 3, sensor={"uwb.sigma_m": np.array(src)})
    v["uwb.sigma_m"][0] = 9.0                               # a copy, not the caller's array
    assert resolve("realistic", 3)["uwb.sigma_m"][0] == 0.1


def test_resolve_refuses_unknown_names_listing_the_valid_ones():
    with pytest.raises(WorldError) as e:
        resolve("realistic", 1, sensor={"uwb.sgma": 1})
    msg = str(e.value)
    assert "uwb.sgma" in msg
    for n in sensor_names():
        assert n in msg
    with pytest.raises(WorldError, match="valid names: " + ", ".join(PLANT_NAMES)):
        resolve("realistic", 1, plant={"mass": 2.0})
    with pytest.raises(WorldError, match="valid names"):
        resolve("realistic", 1, sensor={"plant.m": 2.0})     # a plant name is not a sensor's
    with pytest.raises(WorldError, match="valid names"):
        resolve("realistic", 1, sensor={"sigma": 1})
    with pytest.raises(WorldError, match="unknown profile"):
        resolve("lab", 1)
    assert issubclass(WorldError, ValueError)


@pytest.mark.parametrize("name", sorted(PARAMS))
def test_resolve_refuses_values_out_of_range(name):
    p = PARAMS[name]
    group = "plant" if name.startswith("plant.") else "sensor"
    put = (lambda val: resolve("realistic", 2, plant={name: val})) if group == "plant" \
        else (lambda val: resolve("realistic", 2, sensor={name: val}))
    if math.isfinite(p.hi):
        with pytest.raises(WorldError, match=r"must be .*<= "):
            put(p.hi + max(1.0, abs(p.hi)) * 0.01)
        put(p.hi)                                            # the bound itself is allowed
    if p.zero_means:
        with pytest.raises(WorldError, match="must be > 0"):
            put(0.0)
    elif p.lo_open:
        with pytest.raises(WorldError):
            put(p.lo)
    else:
        put(p.lo)
    with pytest.raises(WorldError):
        put(p.lo - 1.0)
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(WorldError, match="finite|must be"):
            put(bad)
    with pytest.raises(WorldError, match="expected a scalar or 2 values"):
        put([p.default] * 3)
    with pytest.raises(WorldError, match="not a number"):
        put("abc")
    if p.integer:
        with pytest.raises(WorldError, match="integer"):
            put(p.lo + 0.5)
    # one bad vehicle in an array is enough
    if math.isfinite(p.hi):
        with pytest.raises(WorldError):
            put([p.hi, p.hi + max(1.0, abs(p.hi))])


def test_paper_profile_sets_its_values_and_refuses_non_paper_names():
    v = resolve("paper", 2)
    for name, val in PAPER_VALUES.items():
        assert np.all(v[name] == val), name
        assert PARAMS[name].default != val or val == 0.0
    r = resolve("realistic", 2)
    assert any(np.any(r[n] != val) for n, val in PAPER_VALUES.items())
    for name, p in PARAMS.items():
        if name.startswith("plant."):
            continue
        if p.paper:
            assert name in PAPER_OK
            resolve("paper", 1, sensor={name: p.hi if math.isfinite(p.hi) else p.default + 1})
        else:
            with pytest.raises(WorldError, match="needs profile realistic") as e:
                resolve("paper", 1, sensor={name: p.default})
            for ok in PAPER_OK:
                assert ok in str(e.value)
    assert resolve("paper", 1, plant={"m": 2.5})["plant.m"][0] == 2.5   # plant names are fine


def test_dlpf_filter_group_delay_is_the_tables():
    """The DLPF model: a pure delay then y += alpha (x - y) at 1 kHz, whose ramp
    lag is (1 - alpha) / alpha samples; together they make the table's delay."""
    for cfg in range(8):
        aa, ad, ga, gd = dlpf_filter(cfg)
        abw, adl, gbw, gdl, _ = DLPF_TABLE[cfg]
        for alpha, pure, table in ((aa, ad, adl), (ga, gd, gdl)):
            assert 0.0 < alpha <= 1.0 and pure >= 0.0
            assert pure + (1 - alpha) / alpha == pytest.approx(table / 1e-3, abs=1e-9), cfg
        if cfg in (1, 2, 3):                  # the stage is the band's: tau = 1 / (2 pi BW)
            assert (1 - aa) / aa * 1e-3 == pytest.approx(1 / (2 * math.pi * abw), rel=1e-9)


# ----------------------------------------------------------------- the World
def test_world_refuses_bad_construction():
    b = default_board()
    vals = resolve("realistic", 2)
    s0 = np.zeros((9, 2))
    with pytest.raises(WorldError, match="one seed and one board"):
        World("realistic", [1, 2], vals, [b], s0)
    with pytest.raises(WorldError, match="SYS_RATE_HZ"):
        World("realistic", [1, 2], vals, [b, default_board(rate_hz=100.0)], s0)
    with pytest.raises(WorldError, match="plant_lag"):
        World("realistic", [1, 2], vals, [b, b], s0, plant_lag="euler")
    with pytest.raises(WorldError, match="plant_rate_hz"):
        World("realistic", [1, 2], vals, [b, b], s0, plant_rate_hz=0.0)
    with pytest.raises(WorldError, match="does not divide the tick rate"):
        make_world(sensor={"uwb.rate_hz": 7.0})
    with pytest.raises(WorldError, match="at most 16"):
        make_world(faults=[f"push@{k}:1" for k in range(17)])


def test_world_integrator_follows_the_profile():
    for profile, (rate, lag) in PLANT_INTEGRATOR.items():
        w = make_world(profile)
        assert w.plant_rate_hz == rate and w.plant_lag == lag
        assert w.substeps == round(rate / 200.0) and w.h_s == pytest.approx(DT / w.substeps)
    w = make_world("paper", plant_rate_hz=2000.0, plant_lag="exact")
    assert w.substeps == 10 and w.plant_lag == "exact"


def test_world_takes_the_board_and_the_registry():
    b = default_board()
    w = make_world("realistic", sensor={"enc.cpr": 2048, "act.tau_max": 0.5})
    v = w.view[0]
    assert v["cpr"] == 2048 and v["tau_max_nm"] == 0.5
    w = make_world("realistic")
    v = w.view[0]
    # left out: the firmware's ODO_CPR and CTRL_TAU_MAX
    assert v["cpr"] == b.cpr == 1560 and v["tau_max_nm"] == b.tau_max_nm
    assert b.tau_max_nm == pytest.approx(0.8)
    assert v["h_imu_m"] == b.h_imu_m and v["h_tag_m"] == b.h_tag_m
    assert [tuple(a) for a in v["anchor_m"]] == [tuple(a) for a in b.anchors_m]
    s = w.summary(0)
    assert s["profile"] == "realistic" and s["seed"] == w.seeds[0]
    assert s["imu_model"] == "mpu6050-signal-model"
    assert s["plant"]["m"] == 2.0 and s["config"]["uwb.sigma_m"] == 0.1
    assert s["integrator"] == {"plant_rate_hz": 200.0, "plant_lag": "exact"}
    assert make_world("paper").summary(0)["imu_model"] == "exact"


# ----------------------------------------------------------------- actuators
def f32(x):
    """What the world gets of a torque: twip_outputs_t holds float32."""
    return np.asarray(x, dtype=np.float32).astype(float)


def _cmds(ticks, n=1, lo=-3.0, hi=3.0, seed=0):
    c = f32(np.random.default_rng(seed).uniform(lo, hi, size=(ticks, n, 2)))
    return c, (lambda k: c[k])


def same_fields(a, b, path=""):
    """Every field of two numpy struct records equal (NaN = NaN; padding ignored)."""
    if a.dtype.names is None:
        assert np.array_equal(a, b, equal_nan=True), path
        return
    for f in a.dtype.names:
        same_fields(a[f], b[f], f"{path}.{f}")


@pytest.mark.parametrize("tau_max", [None, 0.5])
def test_actuators_clamp_at_tau_max_count_saturation_and_max_applied(tau_max):
    # motor.model 0: the ideal torque actuator this tests (the realistic default is the gearmotor)
    sensor = {"act.lag_s": 0.0, "act.delay_ticks": 0, "motor.model": 0}
    if tau_max is not None:
        sensor["act.tau_max_nm"] = tau_max
    lim = tau_max if tau_max is not None else default_board().tau_max_nm   # CTRL_TAU_MAX
    w = make_world("realistic", sensor=sensor)
    c, tau = _cmds(300)
    d = drive(w, 300, release_tick=0, tau=tau)
    assert np.array_equal(d["applied"], np.clip(c, -lim, lim))
    sat = np.any(np.abs(c[:, 0]) > lim, axis=-1)
    assert 0 < sat.sum() < 300
    s = w.summary(0)["actuators"]
    assert s["saturated_ticks"] == sat.sum() and s["tau_max_nm"] == lim
    assert s["max_abs_applied_nm"] == lim
    # a board's own CTRL_TAU_MAX is the limit when act.tau_max_nm is left out
    w = make_world("paper", board=default_board(tau_max_nm=0.3))
    d = drive(w, 50, release_tick=0, tau=tau)
    assert np.array_equal(d["applied"], np.clip(c[:50], -0.3, 0.3))


def test_actuators_non_finite_command_drives_nothing_and_hold_moves_nothing():
    # motor.model 0: the ideal torque actuator this tests (the realistic default is the gearmotor)
    w = make_world("realistic", sensor={"act.lag_s": 0.0, "act.delay_ticks": 0, "motor.model": 0},
                   state0=[0.1, 0.2, 0.3, 0, 0, 0.2, 0, 0, 0])
    s0 = w.view["state"].copy()
    d = drive(w, 40, tau=lambda k: [5.0, -5.0])            # held: never released
    assert np.all(d["state"] == s0) and np.all(d["applied"] == 0.0)
    assert w.summary(0)["actuators"]["saturated_ticks"] == 0
    d = drive(w, 3, release_tick=0, tau=lambda k: [math.nan, math.inf])
    assert np.all(d["applied"] == 0.0)


@pytest.mark.parametrize("delay", [1, 3])
def test_actuators_delay_in_ticks(delay):
    """The command of tick k acts from tick k + delay (zeros before)."""
    # motor.model 0: the ideal torque actuator this tests (the realistic default is the gearmotor)
    w = make_world("realistic", sensor={"act.lag_s": 0.0, "act.delay_ticks": delay,
                                        "motor.model": 0})
    c, tau = _cmds(100, lo=-0.7, hi=0.7)
    d = drive(w, 100, release_tick=0, tau=tau)
    assert np.all(d["applied"][:delay] == 0.0)
    assert np.array_equal(d["applied"][delay:], c[:-delay])


@pytest.mark.parametrize("lag_method, plant_rate", [("exact", 200.0), ("exact", 1000.0),
                                                    ("step", 1000.0), ("step", 200.0)])
def test_actuator_lag_time_constant(lag_method, plant_rate):
    """Step response of the first-order motor lag: y(t) = u (1 - exp(-t / lag))
    at every tick's end (exact at the substep ends for both integrators), so it
    reaches 63.2 % at t = lag_s."""
    lag, u = 0.02, float(f32(0.6))
    # motor.model 0: the ideal torque actuator this tests (the realistic default is the gearmotor)
    w = make_world("realistic", sensor={"act.lag_s": lag, "act.delay_ticks": 0, "motor.model": 0},
                   plant_lag=lag_method, plant_rate_hz=plant_rate)
    d = drive(w, 40, release_tick=0, tau=lambda k: [u, -u / 2])
    t = DT * np.arange(1, 41)
    y = d["applied"][:, 0]
    assert np.allclose(y[:, 0], u * (1 - np.exp(-t / lag)), rtol=0, atol=1e-12)
    assert np.allclose(y[:, 1], -u / 2 * (1 - np.exp(-t / lag)), rtol=0, atol=1e-12)
    # interpolating the tick-end samples (a convex curve: the chord is below it),
    # the 63.2 % point lies within one tick after lag_s
    t63 = np.interp(u * (1 - math.exp(-1)), y[:, 0], t)
    assert lag - 1e-12 <= t63 <= lag + DT
    assert w.summary(0)["actuators"]["max_abs_applied_nm"] == pytest.approx(y[-1, 0], rel=1e-12)


def test_actuator_lag_integrators_exact_converged_step_first_order():
    """Both integrators give the same torques at the substep ends; within a
    substep the exact one feeds RK4 the lag's solution at the stage times, the
    stepped one holds the substep's end value (an error of order h). So the
    exact lag at one step per tick is already close to the converged motion
    (RK4 at 20 kHz), while the stepped one is off and shrinks ~10x per 10x rate."""
    # open loop from rest on the contact model (docs/model.md §1.7): a forward
    # torque flips the light body backward until the wheels leave the floor
    # within the 0.1 s, so the torques are a pure yaw couple (no pitch reaction),
    # on a mu 1.5 floor (0.3 N m per wheel needs 7.5 N of traction, above the
    # default floor's 0.7 x 10 N): the wheels roll and the lag integrators are
    # compared on the yaw rate
    # motor.model 0: the ideal torque actuator this tests (the realistic default is the gearmotor)
    kw = dict(sensor={"act.lag_s": 0.02, "act.delay_ticks": 0, "floor.mu": 1.5,
                      "motor.model": 0})
    got = {}
    for lag, rate in (("exact", 200.0), ("exact", 20000.0), ("step", 200.0), ("step", 2000.0)):
        w = make_world("realistic", plant_lag=lag, plant_rate_hz=rate, **kw)
        d = drive(w, 20, release_tick=0, tau=lambda k: [0.3, -0.3])
        assert w.contact_summary(0)["slip_events"] == 0
        got[lag, rate] = d
    assert np.allclose(got["exact", 200.0]["applied"], got["step", 200.0]["applied"],
                       rtol=1e-14, atol=0)
    ref = got["exact", 20000.0]["state"][:, 0, IW]
    err = {k: np.abs(d["state"][:, 0, IW] - ref).max() for k, d in got.items()}
    scale = np.abs(ref).max()
    assert err["exact", 200.0] < 1e-3 * scale
    assert err["step", 200.0] > 0.02 * scale
    assert 5 < err["step", 200.0] / err["step", 2000.0] < 20


# ----------------------------------------------------------------- pushes and bumps
def mass_matrix(pp, theta):
    """docs/model.md: M = [[Q, m l cos(theta)], [m l cos(theta), P]] of (v, theta_rate),
    Q = m + 2 M_w + 2 J_w / r^2, P = m l^2 + J_theta."""
    Q = pp.m + 2 * pp.M_w + 2 * pp.J_w / pp.r ** 2
    P = pp.m * pp.l ** 2 + pp.J_theta
    m12 = pp.m * pp.l * math.cos(theta)
    return np.array([[Q, m12], [m12, P]])


def mass_matrix_from_energy(pp, theta):
    """The Hessian of hil_sim.plant.Plant.energy in (v, theta_rate), by finite
    differences (independent of the world's C code)."""
    plant = Plant(pp)
    base = [0.0] * 9
    base[ITHETA] = theta

    def T(v, thd):
        s = list(base)
        s[IV], s[ITHETA_RATE] = v, thd
        return plant.energy(s)

    e = 1e-3
    H = np.zeros((2, 2))
    H[0, 0] = (T(e, 0) - 2 * T(0, 0) + T(-e, 0)) / e ** 2
    H[1, 1] = (T(0, e) - 2 * T(0, 0) + T(0, -e)) / e ** 2
    H[0, 1] = H[1, 0] = (T(e, e) - T(e, -e) - T(-e, e) + T(-e, -e)) / (4 * e * e)
    return H


@pytest.mark.parametrize("theta", [0.0, 0.2, -0.4])
@pytest.mark.parametrize("J", [1.5, -0.7])
@pytest.mark.parametrize("plant", [{}, {"m": 2.6, "l": 0.13}])
def test_push_jump_is_mass_matrix_inverse_of_the_generalized_impulse(theta, J, plant):
    """A horizontal impulse J at the CoM: the CoM's forward coordinate is
    s + l sin(theta), so the generalized impulse on (s, theta) is
    (J, J l cos theta) and the velocity jump M^-1 (J, J l cos theta)."""
    pp = PlantParams(**plant)
    w = make_world("paper", plant=plant, faults=["push@0:%r" % J],
                   state0=[0, 0, 0, 0.2, 0.1, theta, -0.5, 0, 0])
    drive(w, 1, release_tick=0)
    (p,) = w.summary(0)["pushes"]
    b = np.array([J, J * pp.l * math.cos(theta)])
    for M in (mass_matrix(pp, theta), mass_matrix_from_energy(pp, theta)):
        jump = np.linalg.solve(M, b)
        assert [p["dv_mps"], p["dtheta_rate_radps"]] == pytest.approx(jump, rel=1e-5)
    # the momentum of the s coordinate changes by exactly J
    assert p["dp_s_ns"] == pytest.approx(J, rel=1e-12)
    M = mass_matrix(pp, theta)
    assert M @ [p["dv_mps"], p["dtheta_rate_radps"]] == pytest.approx(b, rel=1e-12)
    if theta == 0.0 and J > 0:
        assert p["dtheta_rate_radps"] > 0 and p["dv_mps"] > 0   # a shove above the axle tips forward


def p_s(pp, states):
    """The generalized momentum of the wheels' path coordinate, Q v + m l cos(theta) thd."""
    Q = pp.m + 2 * pp.M_w + 2 * pp.J_w / pp.r ** 2
    return Q * states[..., IV] + pp.m * pp.l * np.cos(states[..., ITHETA]) * states[..., ITHETA_RATE]


def test_bumps_poisson_rate_and_impulse_size_and_only_after_release():
    """Floor bumps: Poisson(bump.rate_hz) impulses N(0, bump.impulse_ns) at the CoM.
    With no torque the path coordinate s is cyclic, so its momentum p_s only
    changes by the bumps' impulses: each tick's change of p_s IS the bump.
    (Gravity almost off keeps the vehicles near upright for the RK4's sake.)
    Bounds: N vehicles x K ticks, P(bump per tick) = 1 - exp(-rate dt); the
    count is binomial, std sqrt(N K p); +-5 std. The impulses' sample std of
    ~3700 normals is within 1.2 % (1 / sqrt(2 n)); +-6 %."""
    n, hold, ticks, rate, sig = 300, 50, 500, 5.0, 0.01
    pp = PlantParams(g=1e-6)
    # the rolling plant (plant.model 0): with gravity almost off the wheels carry
    # almost no load, so on the contact model (§1.7) they would slip at once
    # and p_s would not be conserved between the bumps
    w = make_world("realistic", n=n, plant={"g": 1e-6, "model": 0},
                   # motor.model 0: no torque at all (the gearmotor's friction and back-EMF
                   # would change p_s between the bumps)
                   sensor={"bump.rate_hz": rate, "bump.impulse_ns": sig, "motor.model": 0})
    d = drive(w, hold + ticks, release_tick=hold)
    ps = p_s(pp, d["state"][:, :, :])
    assert np.all(ps[:hold] == 0.0) and np.all(d["state"][:hold] == 0.0)   # held: none
    dp = np.diff(ps[hold - 1:], axis=0)                    # per tick after release
    bump = np.abs(dp) > 1e-7
    quiet = np.abs(dp[~bump]).max()
    assert quiet < 1e-9                                    # no bump: p_s conserved
    counts = [w.summary(i)["bumps"] for i in range(n)]
    assert bump.sum() == sum(counts) == w.view["n_bumps"].sum()
    p = 1 - math.exp(-rate * DT)
    mean = n * ticks * p
    assert abs(bump.sum() - mean) < 5 * math.sqrt(mean * (1 - p))
    j = dp[bump]
    assert j.std() == pytest.approx(sig, rel=0.06)
    assert abs(j.mean()) < 5 * sig / math.sqrt(j.size)
    assert np.mean(j > 0) == pytest.approx(0.5, abs=5 * 0.5 / math.sqrt(j.size))


# ----------------------------------------------------------------- random streams
def _busy(profile="realistic", n=1, seeds=None, **kw):
    """A world with every random model on, released at tick 10 with torques."""
    kw.setdefault("sensor", {})
    return make_world(profile, n=n, seeds=seeds, state0=[0.3, -0.4, 0.7, 0, 0, 0.05, 0, 0, 0],
                      **kw)


def _tau(n, seed=5):
    c = np.random.default_rng(seed).uniform(-0.05, 0.05, size=(200, n, 2))
    return lambda k: c[k]


def test_same_seed_bit_identical_different_seeds_differ():
    runs = []
    for seed in (7, 7, 8):
        w = _busy(seeds=[seed], faults=["push@0.2:0.3", "uwb-nlos@0.1+0.3:0.4:2"],
                  sensor={"bump.rate_hz": 10.0, "bump.impulse_ns": 0.02})
        d = drive(w, 120, release_tick=10, tau=_tau(1))
        runs.append((w, d))
    (a, da), (b, db), (c, dc) = runs
    same_fields(a.view, b.view)
    for key in ("bursts", "enc", "ranges", "new", "corrupt", "state", "applied"):
        assert np.array_equal(da[key], db[key], equal_nan=True), key
    assert a.summary(0) == b.summary(0)
    assert not np.array_equal(da["bursts"], dc["bursts"])
    assert not np.array_equal(da["ranges"], dc["ranges"], equal_nan=True)
    assert not np.array_equal(a.view["offset"], c.view["offset"])
    assert not np.array_equal(a.view["bias_m"], c.view["bias_m"])


def test_streams_are_independent_switching_bumps_on_shifts_no_other_draw():
    """One stream per model: bumps on moves the vehicles (so the signals differ)
    but leaves the unit's errors, the IMU noise and every UWB draw as they were."""
    kw = dict(n=3, seeds=[1, 2, 3])
    # motor.model 0: the ideal actuator under the commanded torques; with the gearmotor
    # (no duty here) the bumped vehicles tip far enough for the body to shadow anchors,
    # a geometric (motion-dependent) effect, not a draw of another stream
    off = _busy(sensor={"motor.model": 0}, **kw)
    on = _busy(sensor={"bump.rate_hz": 20.0, "bump.impulse_ns": 0.05, "motor.model": 0}, **kw)
    da = drive(off, 150, release_tick=10, tau=_tau(3))
    db = drive(on, 150, release_tick=10, tau=_tau(3))
    assert on.view["n_bumps"].min() > 0
    assert not np.array_equal(da["state"], db["state"])
    for f in ("rng_unit", "rng_imu", "rng_uwb", "noise", "offset", "matrix", "bias_m", "nlos_on",
              "st_dropped", "st_nlos", "st_outliers", "st_ranges"):
        same_fields(off.view[f], on.view[f], f)
    assert not np.array_equal(off.view["rng_bump"]["s"], on.view["rng_bump"]["s"])
    assert np.array_equal(da["new"], db["new"])            # the same dropouts
    # the UWB errors (range - true range) are the same draws whatever the motion
    assert np.array_equal(da["corrupt"], db["corrupt"])


def test_vehicle_k_of_a_batch_is_the_single_world_with_its_seed():
    """Whatever the other vehicles' parameters, faults and commands."""
    seeds = [11, 22, 33]
    sensor = {"uwb.sigma_m": [0.1, 0.3, 0.05], "act.lag_s": [0.01, 0.02, 0.0],
              "imu.temp_c": [25.0, 40.0, -5.0], "bump.rate_hz": [0.0, 5.0, 20.0],
              "bump.impulse_ns": 0.01, "uwb.rate_hz": [10.0, 20.0, 10.0]}
    plant = {"m": [2.0, 2.4, 1.8], "l": [0.1, 0.12, 0.09]}
    faults = [[], ["push@0.1:0.5", "imu-stuck@0.05+0.1"], ["uwb-dropout@0.05+0.1", "encoder-glitch@0.2:both"]]
    tau = _tau(3)
    batch = _busy(n=3, seeds=seeds, sensor=sensor, plant=plant, faults=faults)
    db = drive(batch, 120, release_tick=20, tau=tau)
    for i in range(3):
        one = _busy(seeds=[seeds[i]], faults=[faults[i]],
                    sensor={k: (v[i] if isinstance(v, list) else v) for k, v in sensor.items()},
                    plant={k: v[i] for k, v in plant.items()})
        d1 = drive(one, 120, release_tick=20, tau=lambda k: tau(k)[i:i + 1])
        for key in ("bursts", "enc", "ranges", "new", "corrupt", "state", "applied"):
            assert np.array_equal(db[key][:, i:i + 1], d1[key], equal_nan=True), (i, key)
        same_fields(batch.view[i], one.view[0], f"vehicle {i}")
        s_b, s_1 = batch.summary(i), one.summary(0)
        assert s_b == s_1, i


# ----------------------------------------------------------------- on the rig (closed loop)
@pytest.mark.slow
def test_plant_overrides_change_the_world_not_the_firmware():
    from hil_sim.runner import run_sil

    r = run_sil("circle", profile="paper", duration_s=1.0, link="none",
                plant_overrides={"m": 2.4, "l": 0.12})
    assert r.summary["world"]["plant"]["m"] == 2.4 and r.summary["world"]["plant"]["l"] == 0.12
    base = run_sil("circle", profile="paper", duration_s=1.0, link="none")
    assert r.params == base.params           # the firmware kept its nominal parameters
    assert not np.allclose(base.log["theta_rad"], r.log["theta_rad"])


@pytest.mark.slow
def test_realistic_run_torque_within_limit_and_delayed():
    from hil_sim.runner import run_sil

    # the act.* clamp and lag are the ideal torque actuator's (motor.model 0); the
    # gearmotor world's limit is its driver's current (hbridge.i_max_a), where an
    # act.tau_max_nm of 0.3 held only for seed 2 (0.28 N m; seeds 0, 1, 3-7 applied
    # 0.35-0.71 N m before the tilt-estimate work, and seed 2 0.32 after it). The
    # release transient commands up to 0.23 N m here, so 0.15 binds.
    r = run_sil("circle", profile="realistic", seed=2, duration_s=3.0, link="none",
                sensor_overrides={"act.tau_max_nm": 0.15, "motor.model": 0})
    log = r.log
    run = log["t_s"] >= 0
    for side in ("l", "r"):
        assert np.nanmax(np.abs(log[f"tau_{side}_applied_nm"][run])) <= 0.15
    assert np.nanmax(np.abs(log["tau_l_applied_nm"][run])) > 0.14     # the clamp binds
    assert r.summary["world"]["actuators"]["max_abs_applied_nm"] <= 0.15
    assert r.summary["world"]["actuators"]["tau_max_nm"] == 0.15
    # the release tick's command acts from the next tick (one tick of delay)
    assert log["tau_l_applied_nm"][run][0] == 0.0


@pytest.mark.parametrize("seed", [1, 2])
def test_imu_delivers_real_samples_from_the_first_tick(seed):
    """The IMU's filters start in steady state on the first input: with the
    unit's errors and the noise zeroed the firmware's tilt at release is the
    rig's 0.2 rad (a first all-zero burst would initialise the attitude at 0
    and leave it short). With the noise on the firmware's estimate wanders by
    about 0.01 rad, so the noise is off here."""
    from hil_sim.runner import run_sil

    zero = {"imu.gyro_bias_sigma_dps": 0, "imu.accel_offset_sigma_mg": 0, "imu.scale_sigma": 0,
            "imu.cross_axis_sigma": 0, "imu.gyro_noise_dps_rthz": 0, "imu.accel_noise_ug_rthz": 0,
            # the mount misalignment tilts the reading too (§5.12), the bias walk adds
            "imu.misalign_sigma_deg": 0, "imu.gyro_rw_dps_rts": 0}
    r = run_sil("circle", profile="realistic", seed=seed, link="none", duration_s=0.05,
                sensor_overrides=zero)
    k = int(np.flatnonzero(r.log["t_s"] >= 0)[0])
    assert r.log["est_theta_rad"][k] == pytest.approx(0.2, abs=0.002)


@pytest.mark.parametrize("argv, msg", [
    (["--sensor", "uwb.sgma=1"], r"unknown sensor parameter 'uwb.sgma'; valid names: act\.delay_ticks"),
    (["--sensor", "uwb.sigma_m"], "expects NAME=VALUE"),
    (["--sensor", "uwb.sigma_m=abc"], "is not a number"),
    (["--profile", "paper", "--sensor", "uwb.sigma_m=0.2"], "needs profile realistic"),
    (["--plant", "mass=2"], "valid names: m, M_w"),
    (["--plant", "m=0"], "m must be (> 0|positive)"),
    (["--sensor", "enc.cpr=0"], "leave it out for the firmware's ODO_CPR"),
    (["--sensor", "uwb.rate=7"], "does not divide the tick rate 200"),
    (["--fault", "uwb-nlos@1+2:0.5:9"], "ANCHOR must be 0..3"),
])
def test_cli_refuses_bad_world_options(argv, msg, capsys, tmp_path):
    """The registry's refusals reach the user before anything runs (exit 2)."""
    import re

    from pytwip.cli import main

    rc = main(["sil", "--profile", "realistic", "--out", str(tmp_path / "o")] + argv)
    assert rc == 2
    assert re.search(msg, capsys.readouterr().err)
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_realistic_circle_cli_end_to_end(tmp_path, capsys):
    """pytwip sil in the realistic world with faults: the world's block of the
    printed summary and summary.json, its log columns, its counters."""
    import json

    from hil_sim.rig import WORLD_COLUMNS
    from pytwip.cli import main
    from pytwip.metrics import read_log_csv

    rc = main(["sil", "--traj", "circle", "--profile", "realistic", "--seed", "1",
               "--out", str(tmp_path), "--fault", "uwb-dropout@10+2", "--fault", "push@20:0.5"])
    # (a 0.5 N s push: this test is the CLI's report of a faulted run. Its 1 N s
    # push at 20 s fells this vehicle in the world with the rotors, docs/model.md
    # §1.8; pushes against the population are pytwip mc's, docs/performance.md)
    assert rc == 0
    text = capsys.readouterr().out
    assert "world: realistic" in text and "fault uwb-dropout@10+2" in text
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["profile"] == "realistic" and s["released"] and not s["diverged"]
    assert s["t_end_s"] == pytest.approx(30.0, abs=0.01)
    assert [f["spec"] for f in s["faults"]] == ["uwb-dropout@10+2", "push@20:0.5"]
    assert s["fault_spans"][0][:2] == [10.0, 12.0]
    u = s["world"]["uwb"]
    assert u["fault_dropped"] == 4 * 10 * 2          # every range of the 2 s outage
    assert u["outliers"] > 0 and u["nlos"] > 0 and u["dropped"] > 0
    (p,) = s["world"]["pushes"]
    assert p["t_s"] == 20.0 and p["dp_s_ns"] == pytest.approx(0.5, rel=1e-12)
    log = read_log_csv(tmp_path / "log.csv")
    for c in WORLD_COLUMNS:
        assert c in log
    run = log["t_s"] >= 0
    # the gearmotor's shaft torque (not capped at the firmware's CTRL_TAU_MAX: a
    # back-driven motor brakes harder) within what the driver's current gives:
    # eta Kt i less the friction, Kt drawn within +-10 % (docs/model.md §5.13)
    mo = s["world"]["motor"]
    c = mo["constants"]
    bound = (c["eta"] * c["kt_nm_per_a"] * 1.1 * mo["peak_current_a"] + c["tc_nm"]
             + c["b_nms_per_rad"] * mo["peak_wheel_speed_radps"])
    assert mo["peak_current_a"] <= 6.5                    # the driver's limit
    assert np.nanmax(np.abs(log["tau_l_applied_nm"][run])) <= bound
    assert np.nansum(log["uwb_corrupt_mask"] > 0) > 0
