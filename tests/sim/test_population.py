"""Vehicle populations (hil_sim.world.POPULATIONS, docs/model.md §5.11): the table,
the draws per seed, their ranges, the stress corners, overrides, and batch == single."""
import math

import numpy as np
import pytest

import hil_sim.world as world
from hil_sim.batch import run_batch
from hil_sim.runner import run_sil
from hil_sim.world import (CORNER_PERIOD, PARAMS, POPULATION_PENDING, POPULATIONS,
                           PROFILE_POPULATION, Draw, WorldError, drawn_names, resolve)

SEEDS = np.arange(1000)


def test_every_table_entry_is_a_registry_parameter_or_pending():
    """Nothing is skipped silently: an entry the registry lacks must be listed as
    pending (the parameters other pieces of issue 15 add), and a pending name must
    be one a table uses."""
    used = {d.name for pop in POPULATIONS.values() for d in pop}
    for name in used:
        assert name in PARAMS or name in POPULATION_PENDING, name
    assert POPULATION_PENDING <= used
    for pop in POPULATIONS.values():
        names = [d.name for d in pop]
        assert len(names) == len(set(names))
        for d in pop:
            assert d.lo < d.hi and d.why


def test_the_profiles_populations():
    assert PROFILE_POPULATION == {"realistic": "default", "paper": "nominal"}
    assert POPULATIONS["nominal"] == ()
    nominal = resolve("realistic", 3)
    for k, v in resolve("realistic", 3, seeds=[5, 6, 7], population="nominal").items():
        assert np.array_equal(v, nominal[k]), k
    # the paper profile's vehicle stays the paper's (its golden trace and results)
    for k, v in resolve("paper", 3, seeds=[5, 6, 7]).items():
        assert np.array_equal(v, resolve("paper", 3)[k]), k
    with pytest.raises(WorldError, match="unknown population"):
        resolve("realistic", 1, seeds=[0], population="heavy")
    with pytest.raises(WorldError, match="one seed per vehicle"):
        resolve("realistic", 2, seeds=[0], population="default")


def test_default_population_ranges_over_1000_seeds():
    """Every draw within its range, and the draws fill it (a narrowed range fails:
    over 1000 uniform draws the extremes lie within 1 % of the range's ends)."""
    v = resolve("realistic", SEEDS.size, seeds=SEEDS)
    nominal = resolve("realistic", 1)
    m = v["plant.m"]
    assert m.min() >= 1.9 - 1e-12 and m.max() <= 2.5 + 1e-12     # -5 % .. +0.5 kg payload
    for d in POPULATIONS["default"]:
        if d.name not in PARAMS:
            continue
        lo, hi = ((nominal[d.name][0] * (1 + d.lo), nominal[d.name][0] * (1 + d.hi)) if d.rel
                  else (d.lo, d.hi))
        a = v[d.name]
        span = hi - lo
        assert a.min() >= lo - 1e-12 and a.max() <= hi + 1e-12, d.name
        assert a.min() < lo + 0.01 * span and a.max() > hi - 0.01 * span, d.name
        # uniform: about half the draws below the middle
        assert 0.45 < np.mean(a < 0.5 * (lo + hi)) < 0.55, d.name
    # the entries are drawn independently of one another
    assert abs(np.corrcoef(v["plant.m"], v["plant.l"])[0, 1]) < 0.1
    # the undrawn parameters keep their nominal values
    for name in set(PARAMS) - set(drawn_names("default")):
        assert np.all(v[name] == nominal[name][0]), name


def test_stress_population_has_its_corners():
    v = resolve("realistic", SEEDS.size, seeds=SEEDS, population="stress")
    m, l = v["plant.m"] / 2.0, v["plant.l"] / 0.1
    assert m.min() >= 0.7 - 1e-12 and m.max() <= 1.3 + 1e-12
    assert l.min() >= 0.7 - 1e-12 and l.max() <= 1.3 + 1e-12
    corner = SEEDS % CORNER_PERIOD < 4
    got = {(round(a, 9), round(b, 9)) for a, b in zip(m[corner], l[corner])}
    assert got == {(0.7, 0.7), (1.3, 0.7), (0.7, 1.3), (1.3, 1.3)}
    assert corner.sum() == 200
    # the others are uniform draws, not corners
    inner = ~corner
    assert np.mean((np.abs(m[inner] - 1) < 0.299) & (np.abs(l[inner] - 1) < 0.299)) > 0.99
    # the rest of the stress population is the default's (J_theta drawn the same)
    d = resolve("realistic", SEEDS.size, seeds=SEEDS)
    assert np.array_equal(v["plant.J_theta"], d["plant.J_theta"])


def test_draws_depend_on_the_seed_only():
    """Vehicle k of a batch draws what the single run with seed k draws."""
    seeds = [3, 17, 40, 41, 99]
    many = resolve("realistic", 5, seeds=seeds)
    for i, s in enumerate(seeds):
        one = resolve("realistic", 1, seeds=[s])
        for name in drawn_names("default"):
            assert one[name][0] == many[name][i]
    again = resolve("realistic", 5, seeds=seeds)
    assert all(np.array_equal(again[k], many[k]) for k in many)
    assert len(set(many["plant.m"])) == 5


def test_adding_or_reordering_entries_keeps_the_other_draws(monkeypatch):
    base = resolve("realistic", 50, seeds=range(50))
    extra = Draw("plant.J_delta", -0.2, 0.2, True, "test entry")
    pending = Draw("wheel.not_yet_a_parameter", -0.1, 0.1, True, "test: not in the registry")
    monkeypatch.setitem(POPULATIONS, "default",
                        (pending, extra) + tuple(reversed(POPULATIONS["default"])))
    v = resolve("realistic", 50, seeds=range(50))
    for name in ("plant.m", "plant.l", "plant.J_theta"):
        assert np.array_equal(v[name], base[name]), name
    assert not np.array_equal(v["plant.J_delta"], base["plant.J_delta"])
    assert "wheel.not_yet_a_parameter" not in v           # skipped, no error


def test_overrides_win_over_the_draws():
    base = resolve("realistic", 20, seeds=range(20))
    v = resolve("realistic", 20, seeds=range(20), plant={"m": 2.6})
    assert np.all(v["plant.m"] == 2.6)
    assert np.array_equal(v["plant.l"], base["plant.l"])
    every = drawn_names("default", ())
    assert "plant.m" in every
    assert drawn_names("default", world.overridden(plant={"m": 2.6})) == [
        n for n in every if n != "plant.m"]
    v = resolve("realistic", 20, seeds=range(20), plant={"plant.l": [0.1] * 20})
    assert np.all(v["plant.l"] == 0.1) and np.array_equal(v["plant.m"], base["plant.m"])


@pytest.mark.slow
def test_the_run_summary_names_the_vehicle_and_batch_equals_single():
    seeds = [6, 7]
    b = run_batch("circle", "2S-B", seeds=seeds, duration_s=0.5, profile="realistic",
                  population="stress")
    assert b.population == "stress"
    for i, s in enumerate(seeds):
        r = run_sil("circle", seed=s, profile="realistic", link="none", duration_s=0.5,
                    population="stress")
        veh = r.summary["vehicle"]
        assert veh["population"] == "stress"
        assert veh["pending"] == [d.name for d in POPULATIONS["stress"] if d.name not in PARAMS]
        assert list(veh["drawn"]) == drawn_names("stress")
        for name, value in veh["drawn"].items():
            assert value == b.world.vals[name][i]
        assert r.summary["world"]["plant"]["m"] == veh["drawn"]["plant.m"]
        rel, brel = r.log["t_s"] >= 0, b.log["t_s"][i] >= 0
        for col in ("x_m", "theta_rad", "tau_l_nm"):
            assert np.array_equal(r.log[col][rel], b.log[col][i][brel]), col
    # the realistic default and the paper's nominal vehicle
    r = run_sil("circle", seed=6, profile="realistic", link="none", duration_s=0.2)
    assert r.summary["vehicle"]["population"] == "default"
    assert r.summary["vehicle"]["drawn"]["plant.m"] != 2.0
    r = run_sil("circle", seed=6, profile="paper", link="none", duration_s=0.2)
    assert r.summary["vehicle"] == {"population": "nominal", "drawn": {}, "pending": []}
    assert math.isclose(r.summary["world"]["plant"]["m"], 2.0)


#: issue 15's widths of the default population (relative, or absolute where noted):
#: the table may be wider, never narrower
ISSUE_DEFAULT = {"plant.m": (-0.05, 0.25), "plant.l": (-0.10, 0.10),
                 "plant.J_theta": (-0.20, 0.20), "wheel.radius_scale_l": (-0.01, 0.01),
                 "wheel.radius_scale_r": (-0.01, 0.01), "motor.kt_scale_l": (-0.10, 0.10),
                 "motor.kt_scale_r": (-0.10, 0.10), "motor.r_scale_l": (-0.10, 0.10),
                 "motor.r_scale_r": (-0.10, 0.10), "batt.soc": (0.2, 1.0),
                 "floor.mu": (0.5, 0.9)}
ABSOLUTE = {"batt.soc", "floor.mu"}


def test_the_populations_are_at_least_as_wide_as_the_issue_asks():
    for pop in ("default", "stress"):
        table = {d.name: d for d in POPULATIONS[pop]}
        assert set(ISSUE_DEFAULT) <= set(table), pop
        for name, (lo, hi) in ISSUE_DEFAULT.items():
            d = table[name]
            assert d.rel == (name not in ABSOLUTE), name
            assert d.lo <= lo and d.hi >= hi, (pop, name)
    stress = {d.name: d for d in POPULATIONS["stress"]}
    for name in ("plant.m", "plant.l"):
        assert stress[name].lo <= -0.30 and stress[name].hi >= 0.30 and stress[name].corner
