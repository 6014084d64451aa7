"""The plant in C (hil_sim/csrc/simcore.c, integrated by the world,
twip_world.c) gives the Python statement of the equations
(hil_sim.plant.Plant, docs/model.md §1.3) bit for bit: a World of one vehicle
in the paper profile (RK4 at 1 kHz, 5 substeps per 200 Hz tick, no motor lag
or delay) driven by hand-made twip_outputs_t against Plant.step with the same
torques."""
import math
import random

import numpy as np
import pytest

from hil_sim.plant import Plant, PlantParams
from hil_sim.rig import board_config
from hil_sim.world import World, plant_params, resolve
from pytwip.firmware import Firmware, ffi

S0 = {"x": 2.3, "y": -0.1, "delta": 2.1, "theta": 0.2, "v": 0.3, "w": -0.4, "theta_rate": 0.5}


def world_and_plant(plant=None, model="paper"):
    """A World of one vehicle and a Plant on the same parameters and start
    state (``plant``: --plant overrides). model "paper": the paper profile;
    "full": the realistic profile's plant (plant.model = 1, its default) with
    the paper profile's actuators and integrator (no lag or delay, RK4 at 1 kHz)."""
    if model == "paper":
        vals = resolve("paper", 1, plant=plant)
        profile = "paper"
    else:
        # motor.model 0: the ideal torque actuator (the realistic default, the gearmotor,
        # turns duty into torque itself; this compares the plant, not the drive)
        vals = resolve("realistic", 1, plant=plant,
                       sensor={"act.lag_s": 0.0, "act.delay_ticks": 0, "motor.model": 0})
        profile = "realistic"
    board = board_config(Firmware().get_param)
    p = Plant(plant_params(vals, 0), S0, model=model)
    world = World(profile, [0], vals, [board], np.array(p.state).reshape(-1, 1),
                  plant_rate_hz=1000.0, plant_lag="step")
    assert world.plant_models == [model]
    assert world.substeps == 5 and world.plant_lag == "step"
    p.substeps = world.substeps            # Plant.step(dt): 5 RK4 steps of dt / 5
    return world, p


def command(out, tl, tr):
    """The firmware's torque outputs as the world reads them (float32)."""
    out[0].tau_left_nm, out[0].tau_right_nm = tl, tr
    return float(out[0].tau_left_nm), float(out[0].tau_right_nm)


@pytest.mark.parametrize("model", ["paper", "full"])
@pytest.mark.parametrize("plant", [None, {"m": 2.3, "l": 0.12, "D": 0.2}])
def test_world_plant_is_plant_step_bit_for_bit(plant, model):
    world, p = world_and_plant(plant, model)
    out = ffi.new("twip_outputs_t[1]")
    lim = float(world.view["tau_max_nm"][0])
    rng = random.Random(3)
    for k in range(600):
        tl, tr = command(out, rng.uniform(-0.9, 0.9) * lim, rng.uniform(-0.9, 0.9) * lim)
        world.act(out, True, k * world.dt_s)
        p.step(tl, tr, world.dt_s)
        assert tuple(world.state[0].tolist()) == p.state, k          # exactly, every tick
        assert tuple(world.view["acc"][0].tolist()) == tuple(p.accelerations()), k
        assert tuple(world.view["applied_nm"][0].tolist()) == (tl, tr)


def test_world_clamps_to_the_torque_limit_and_drives_nothing_on_nan():
    world, p = world_and_plant()
    out = ffi.new("twip_outputs_t[1]")
    lim = float(world.view["tau_max_nm"][0])
    assert lim > 0
    for k, (tl, tr) in enumerate(((3 * lim, -0.5 * lim), (-5 * lim, 7 * lim),
                                  (math.nan, 0.2 * lim), (0.1 * lim, math.inf))):
        tl, tr = command(out, tl, tr)
        world.act(out, True, k * world.dt_s)
        cl = 0.0 if not math.isfinite(tl) else min(max(tl, -lim), lim)
        cr = 0.0 if not math.isfinite(tr) else min(max(tr, -lim), lim)
        p.step(cl, cr, world.dt_s)
        assert tuple(world.state[0].tolist()) == p.state, k
    assert int(world.view["n_saturated"][0]) == 2      # a non-finite command is not a saturation


def test_a_held_vehicle_does_not_move():
    world, p = world_and_plant()
    out = ffi.new("twip_outputs_t[1]")
    command(out, 0.3, -0.2)
    for k in range(20):
        world.act(out, False, math.nan)
    assert tuple(world.state[0].tolist()) == p.state
    assert not world.view["acc"][0].any()


def test_plant_params_of_the_registry_are_the_plant_defaults():
    assert plant_params(resolve("paper", 1), 0) == PlantParams()


def test_the_two_models_differ_in_the_world():
    """The same torques on the same start state (turning, leaning): the full
    model's world leaves the paper model's after the first tick."""
    out = ffi.new("twip_outputs_t[1]")
    (wp, pp), (wf, pf) = world_and_plant(), world_and_plant(model="full")
    command(out, 0.05, -0.05)
    wp.act(out, True, 0.0)
    wf.act(out, True, 0.0)
    d = np.abs(wp.state[0] - wf.state[0])
    assert d[4] > 1e-5 and d[3] > 1e-6, d       # ω and v


def test_profiles_select_their_plant_model():
    """plant.model: the realistic default 1 (full, docs/model.md §1.6), the paper
    profile fixed to 0 (the paper's equations, §1.3); --plant model=0 selects the
    paper's equations in the realistic world; the paper profile refuses model=1."""
    from hil_sim.world import PARAMS, WorldError, plant_consts, plant_model
    assert PARAMS["plant.model"].default == 1.0
    assert plant_model(resolve("realistic", 1), 0) == "full"
    assert plant_model(resolve("paper", 1), 0) == "paper"
    assert plant_model(resolve("realistic", 1, plant={"model": 0}), 0) == "paper"
    with pytest.raises(WorldError, match="needs profile realistic"):
        resolve("paper", 1, plant={"model": 1})
    with pytest.raises(WorldError, match="integer"):
        resolve("realistic", 1, plant={"model": 0.5})
    pp = PlantParams()
    assert plant_consts(pp, "full")[7] == pp.alpha_full
    assert plant_consts(pp)[7] == pp.alpha
    assert plant_consts(pp, "full")[12] == 1.0 and plant_consts(pp)[12] == 0.0
