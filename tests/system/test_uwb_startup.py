"""UWB start-up: a first fix that locks onto the mirror position.

In the realistic batch (hil_sim.batch, N = 1000, circle, 2S-B) 6 vehicles used to
diverge, all the same way (docs/performance.md, "Findings"): the anchors report
staggered, so the first fix is solved from A0, A1 and A2 only (A3 has not reported
yet and counts as stale), and A1's first range was a gross outlier 2.0-2.7 m short.
A0 and A2 lie on the diagonal y = x, so that range picks the start pose's mirror
across y = x, with an RMS residual far under UWB_MAX_RESID. The EKF then accepted
A0/A2 (consistent with both points) and gated A1/A3, so the consecutive-gated
re-acquisition never fired. The fix (estimator.h): EST_INIT_FIXES agreeing fixes
before the position is valid (two fixes that agree with each other and not with the
estimate re-snap it), and the fix check (EST_FIX_GATE / EST_FIX_LOST_N) that declares
a running filter lost.

The ranges below are what the firmware received from seed 3 of that batch in the
first 0.6 s of the hold (float32, tick, anchor, range), the vehicle standing at
(1.3, -0.3) with heading 2.0944 rad, tilted 0.2 rad.
"""
import math

import numpy as np
import pytest

from pytwip._twip import ffi, lib
from pytwip.firmware import TwipError

from twiptest import BareFirmware, make_module, module_cfg, tilted

TRUTH = (1.3, -0.3)
MIRROR = (-0.3, 1.3)             # TRUTH reflected across y = x
YAW0 = 2.094395160675049
THETA0 = 0.2
MIRROR_SEEDS = [3, 303, 405, 472, 546, 673]   # the old realistic batch's 6 divergences
#: the one world's mirror start: of seeds 0..999 (realistic, circle, 8 s, 2S-B, the
#: 1 s stand hold of UWB_CAL_N = 0) only seed 949 diverges with OLD_STARTUP and not
#: with the default start-up. (Issue 14's world: seed 8. With the stand's 100-range
#: calibration, its 12 s hold, none of the 1000 diverges even with OLD_STARTUP: the
#: mirror's gated anchors re-acquire the position before the release.)
WORLD_MIRROR_SEED = 949
OLD_STARTUP = {"EST_INIT_FIXES": 1, "EST_FIX_LOST_N": 0}   # snap on the first fix, no fix check

# seed 3, realistic batch: (tick, anchor, range_m) as the firmware received them
SEED3 = [
    (0, 0, 8.102815628051758), (5, 1, 7.575882434844971), (10, 2, 9.626575469970703),
    (15, 3, 7.945289611816406), (20, 0, 8.019396781921387), (25, 1, 10.069632530212402),
    (30, 2, 9.450037956237793), (35, 3, 7.792667865753174), (40, 0, 8.099014282226562),
    (45, 1, 9.991168975830078), (50, 2, 9.606551170349121), (55, 3, 7.7650933265686035),
    (60, 0, 8.164639472961426), (65, 1, 9.895530700683594), (70, 2, 9.411580085754395),
    (75, 3, 7.887189865112305), (80, 0, 8.15549087524414), (85, 1, 9.952473640441895),
    (90, 2, 9.582624435424805), (95, 3, 7.836946964263916), (100, 0, 7.9721527099609375),
    (105, 1, 9.867579460144043), (110, 2, 9.68449878692627), (115, 3, 7.88162088394165),
]


class Firmware(BareFirmware):
    """Hand-made bursts (no MPU-6050 start-up over I2C), starting at the yaw YAW0."""

    def __init__(self, params=None):
        super().__init__({"EST_YAW0": YAW0, **(params or {})})


def dist(p, q):
    return math.hypot(p[0] - q[0], p[1] - q[1])


def replay_seed3(fw, ticks=120):
    """Feed seed 3's ranges through twip_step; returns the estimate (x, y) on the
    tick POS_VALID was first set (None if never) and the estimate at the end."""
    by_tick = {k: (a, r) for k, a, r in SEED3}
    inp = fw.inputs
    first_valid = None
    for k in range(ticks):
        inp.tick = k
        inp.imu_ok = 1
        fw.set_imu_burst(tilted(THETA0))
        if k in by_tick:
            a, r = by_tick[k]
            inp.uwb_range_m[a] = r
            inp.uwb_new_mask = 1 << a
        else:
            inp.uwb_new_mask = 0
        fw.step()
        if first_valid is None and fw.outputs.flags & lib.TWIP_FLAG_POS_VALID:
            first_valid = (fw.raw.est.s.x_m, fw.raw.est.s.y_m)
    return first_valid, (fw.raw.est.s.x_m, fw.raw.est.s.y_m)


def test_seed3_first_three_ranges_solve_to_the_mirror_with_a_small_residual():
    """The root cause, at the solver: A0, A1 (outlier), A2 give a valid fix at the
    mirror; the residual test cannot see it. With A3's range as well (two
    redundant ranges) the same outlier is flagged."""
    u = ffi.new("twip_uwb_t *")
    assert lib.twip_uwb_init(u, ffi.addressof(lib.twip_uwb_cfg_default)) == lib.TWIP_OK
    tag_z = 0.04 + 0.15 * math.cos(THETA0)
    assert lib.twip_uwb_set_tag_height(u, tag_z) == lib.TWIP_OK
    first = [r for _, _, r in SEED3[:4]]
    fix = ffi.new("twip_uwb_fix_t *")
    assert lib.twip_uwb_solve(u, first, 0b0111, fix) == lib.TWIP_OK and fix.valid
    p = (fix.pos_m[0], fix.pos_m[1])
    assert dist(p, MIRROR) < 0.3 and dist(p, TRUTH) > 2.0
    assert fix.residual_m < 0.1 < lib.twip_uwb_cfg_default.max_residual_m
    # A1's true range at TRUTH and at MIRROR: the outlier sits near the mirror's
    anchors = np.array([[6, 6, 2.0], [-6, 6, 2.5], [-6, -6, 2.0], [6, -6, 2.5]])
    d_true = np.linalg.norm(anchors[1] - [*TRUTH, tag_z])
    d_mirror = np.linalg.norm(anchors[1] - [*MIRROR, tag_z])
    assert abs(first[1] - d_mirror) < 0.2 < 2.0 < d_true - first[1]
    assert lib.twip_uwb_solve(u, first, 0b1111, fix) == lib.TWIP_ERR_INVALID
    assert not fix.valid and fix.residual_m > lib.twip_uwb_cfg_default.max_residual_m


def test_seed3_start_up_is_confirmed_at_the_true_position():
    """Through twip_step with seed 3's ranges: the first (mirror) fix snaps only
    provisionally, the next two fixes disagree with it and agree with each other,
    so the estimate re-snaps, and POS_VALID comes with the third agreeing fix, at
    the true position."""
    fw = Firmware()
    first_valid, end = replay_seed3(fw)
    d = fw.estimator_diag()
    assert first_valid is not None
    assert dist(first_valid, TRUTH) < 0.3, first_valid
    assert dist(end, TRUTH) < 0.3, end
    assert d["n_init_restarts"] == 1 and d["n_fix_snaps"] == 2 and d["pos_valid"]
    assert d["n_confirm"] >= 3 and d["n_lost_by_fix"] == 0


def test_seed3_old_start_up_locks_onto_the_mirror():
    """The same replay with the old start-up (snap on the first fix, no fix check)
    keeps the mirror: what the test above guards against."""
    fw = Firmware(OLD_STARTUP)
    first_valid, end = replay_seed3(fw)
    assert dist(first_valid, MIRROR) < 0.3
    assert dist(end, MIRROR) < 0.5 and dist(end, TRUTH) > 1.5
    d = fw.estimator_diag()
    gated = [a["n_gated"] for a in d["anchors"]]
    accepted = [a["n_accepted"] for a in d["anchors"]]
    # A0 and A2 agree with both points; A1 and A3 are gated, yet no re-acquisition
    assert accepted[0] > 0 and accepted[2] > 0 and accepted[1] == 0 and accepted[3] == 0
    assert gated[1] > 0 and gated[3] > 0 and not d["reacquire_pending"]


def _est(**over):
    est = make_module("estimator", **over)
    lib.twip_estimator_set_heading(est, 0.0)
    return est


def test_offer_fix_confirms_after_init_fixes_agreeing_fixes_and_re_snaps_to_two_agreeing_ones():
    est = _est()
    assert est.cfg.init_fixes == 3
    assert lib.twip_estimator_uwb_range(est, 0, 5.0) == lib.TWIP_ERR_STATE   # nothing yet
    assert lib.twip_estimator_uwb_offer_fix(est, -0.3, 1.3) == 1              # provisional snap
    assert est.pos_init and not est.pos_valid and est.n_confirm == 1
    assert lib.twip_estimator_uwb_range(est, 0, 8.0) in (0, 1)                # ranges are used
    x0, y0 = est.s.x_m, est.s.y_m
    assert lib.twip_estimator_uwb_offer_fix(est, 1.3, -0.3) == 0              # disagrees: candidate
    assert est.cand_n == 1 and est.n_init_restarts == 0 and est.n_confirm == 1
    assert (est.s.x_m, est.s.y_m) == (x0, y0) and est.last_fix_dist_m > 2.0
    assert lib.twip_estimator_uwb_offer_fix(est, 1.4, -0.2) == 1              # agrees with it
    assert est.n_init_restarts == 1 and est.n_confirm == 2 and est.cand_n == 0
    assert not est.pos_valid and est.n_fix_snaps == 2
    assert (est.s.x_m, est.s.y_m) == pytest.approx((1.35, -0.25), abs=1e-6)  # the two fixes' mean
    assert lib.twip_estimator_uwb_offer_fix(est, 1.2, -0.35) == 0
    assert est.pos_valid and est.n_confirm == 3 and est.n_fix_snaps == 2
    # agreeing fixes do not move the estimate (the ranges do)
    assert (est.s.x_m, est.s.y_m) == pytest.approx((1.35, -0.25), abs=1e-6)


def test_a_lone_bad_fix_never_moves_an_unconfirmed_estimate():
    est = _est()
    lib.twip_estimator_uwb_offer_fix(est, *TRUTH)
    for bad in (MIRROR, (3.0, -2.0)):                  # two bad fixes that disagree with each other
        assert lib.twip_estimator_uwb_offer_fix(est, *bad) == 0
        assert (est.s.x_m, est.s.y_m) == pytest.approx(TRUTH, abs=1e-6)
        assert est.cand_n == 1 and (est.cand_x_m, est.cand_y_m) == pytest.approx(bad, abs=1e-6)
    assert lib.twip_estimator_uwb_offer_fix(est, 1.35, -0.3) == 0     # back to agreeing
    assert est.cand_n == 0 and est.n_confirm == 2 and est.n_init_restarts == 0
    assert lib.twip_estimator_uwb_offer_fix(est, 1.25, -0.3) == 0
    assert est.pos_valid and est.n_fix_snaps == 1


def test_the_candidate_is_dead_reckoned_with_the_estimate():
    est = _est()
    lib.twip_estimator_uwb_offer_fix(est, -0.3, 1.3)
    lib.twip_estimator_uwb_offer_fix(est, 1.3, -0.3)                  # candidate at TRUTH
    for _ in range(40):                                               # 0.2 s at 1 m/s along +x
        assert lib.twip_estimator_predict(est, 0.0, 0.0, 1.0, 0.0) == lib.TWIP_OK
    assert (est.cand_x_m, est.cand_y_m) == pytest.approx((1.5, -0.3), abs=1e-4)
    assert (est.s.x_m, est.s.y_m) == pytest.approx((-0.1, 1.3), abs=1e-4)
    # a fix where the vehicle now is agrees with the moved candidate (0.2 m off the old spot)
    assert lib.twip_estimator_uwb_offer_fix(est, 1.5, -0.3) == 1
    assert (est.s.x_m, est.s.y_m) == pytest.approx((1.5, -0.3), abs=1e-4)


def test_fix_check_declares_a_running_filter_lost_and_reacquires():
    est = _est()
    for _ in range(3):
        lib.twip_estimator_uwb_offer_fix(est, -0.3, 1.3)
    assert est.pos_valid                               # three fixes agreed on the mirror
    n = est.cfg.fix_lost_n
    assert n == 5 and est.cfg.fix_gate_m == pytest.approx(1.0)
    assert lib.twip_estimator_uwb_offer_fix(est, -0.2, 1.0) == 0   # 0.32 m: agrees
    for i in range(n - 1):
        assert lib.twip_estimator_uwb_offer_fix(est, 1.3, -0.3) == 0
        assert est.n_fix_disagree == i + 1 and not est.reacquire_pending
    assert lib.twip_estimator_uwb_offer_fix(est, 0.0, 1.0) == 0    # one agreeing fix resets
    assert est.n_fix_disagree == 0
    for _ in range(n):
        lib.twip_estimator_uwb_offer_fix(est, 1.3, -0.3)
    assert est.reacquire_pending and est.n_lost_by_fix == 1
    assert est.pos_valid                               # tracking goes on while re-acquiring
    yv = est.P[2][2]
    assert lib.twip_estimator_uwb_offer_fix(est, 1.3, -0.3) == 1   # re-acquired
    assert not est.reacquire_pending and est.n_reacquired == 1 and est.n_confirm == 1
    assert (est.s.x_m, est.s.y_m) == pytest.approx(TRUTH, abs=1e-6)
    assert est.P[2][2] >= max(yv, est.cfg.yaw0_sigma_rad ** 2) * 0.999


def test_fix_check_off_and_single_fix_start_up():
    est = _est(fix_lost_n=0, init_fixes=1)
    assert lib.twip_estimator_uwb_offer_fix(est, -0.3, 1.3) == 1
    assert est.pos_valid                               # init_fixes = 1: valid at once
    for _ in range(50):
        assert lib.twip_estimator_uwb_offer_fix(est, 1.3, -0.3) == 0
    assert not est.reacquire_pending and est.n_lost_by_fix == 0 and est.n_fix_disagree == 50


def test_offer_fix_input_validation_changes_nothing():
    est = _est()
    lib.twip_estimator_uwb_offer_fix(est, 1.0, 1.0)
    before = bytes(ffi.buffer(est))
    assert lib.twip_estimator_uwb_offer_fix(ffi.NULL, 0.0, 0.0) == lib.TWIP_ERR_NULL
    for x, y, st in ((float("nan"), 0.0, lib.TWIP_ERR_NAN), (0.0, float("inf"), lib.TWIP_ERR_NAN),
                     (1000.5, 0.0, lib.TWIP_ERR_RANGE), (0.0, -2000.0, lib.TWIP_ERR_RANGE)):
        assert lib.twip_estimator_uwb_offer_fix(est, x, y) == st
    assert bytes(ffi.buffer(est)) == before


@pytest.mark.parametrize("field,bad", [("init_fixes", 0), ("init_fixes", 101), ("init_tol_m", 0.0),
                                       ("init_tol_m", float("nan")), ("fix_gate_m", 0.05),
                                       ("fix_gate_m", float("inf")), ("fix_lost_n", 1001)])
def test_estimator_refuses_bad_start_up_config(field, bad):
    cfg = module_cfg("estimator", **{field: bad})
    est = ffi.new("twip_estimator_t *")
    assert lib.twip_estimator_init(est, cfg) in (lib.TWIP_ERR_RANGE, lib.TWIP_ERR_NAN)


def test_start_up_parameters_are_in_the_table_and_range_checked():
    fw = Firmware()
    assert fw.get_param("EST_INIT_FIXES") == 3
    assert fw.get_param("EST_INIT_TOL") == pytest.approx(0.5)
    assert fw.get_param("EST_FIX_GATE") == pytest.approx(1.0)
    assert fw.get_param("EST_FIX_LOST_N") == 5
    before = fw.params()
    for name, bad in (("EST_INIT_FIXES", 0), ("EST_INIT_FIXES", 101), ("EST_INIT_TOL", 0.001),
                      ("EST_INIT_TOL", float("nan")), ("EST_FIX_GATE", 200.0),
                      ("EST_FIX_LOST_N", 1001), ("EST_FIX_LOST_N", -1)):
        with pytest.raises(TwipError):
            fw.set_param(name, bad)
    assert fw.params() == before
    fw.set_param("EST_INIT_FIXES", 5)
    fw.set_param("EST_FIX_GATE", 2.0)
    assert fw.raw.est.cfg.init_fixes == 5 and fw.raw.est.cfg.fix_gate_m == pytest.approx(2.0)


#: the estimator's start-up cases were measured on the paper's raw circle: a
#: vehicle that believes a mirror position diverges as the reference moves off;
#: the realistic profile's feasible reference (docs/model.md §3.7) waits 1.5 s at
#: the start point first, so the same divergence comes later than these runs last
RAW_REF = {"REF_MODE": 0.0, "UWB_CAL_N": 0}


def _batch(seeds, params=None, duration_s=8.0):
    from hil_sim.batch import run_batch
    return run_batch("circle", "2S-B", seeds=seeds, duration_s=duration_s, profile="realistic",
                     params={**RAW_REF, **(params or {})})


@pytest.mark.slow
def test_realistic_mirror_seeds_track_in_closed_loop():
    """The realistic world's mirror start (WORLD_MIRROR_SEED; in the world before
    issue 14 these were the 6 vehicles of MIRROR_SEEDS, position error > 2 m at
    2.8-3.8 s) tracks; with the old start-up it diverges (now: it falls at 1.03 s,
    driving towards a reference it believes is elsewhere; issue 14's seed 8 strayed
    2.1 m first)."""
    new = _batch([WORLD_MIRROR_SEED]).metrics
    old = _batch([WORLD_MIRROR_SEED], OLD_STARTUP).metrics
    assert not new["diverged"].any(), new["max_pos_err_m"]
    assert np.all(new["max_pos_err_m"] < 0.6)
    assert old["diverged"].all()
    assert not np.any(old["max_pos_err_m"] < 2.0)   # fell (NaN) or strayed > 2 m


def test_realistic_fix_check_alone_recovers_a_mirror_start():
    """Second line of defence: with EST_INIT_FIXES = 1 (mirror accepted at start-up)
    the fix check declares the filter lost and re-acquires the true position."""
    m = _batch([WORLD_MIRROR_SEED], {"EST_INIT_FIXES": 1}).metrics
    assert not m["diverged"][0] and m["max_pos_err_m"][0] < 0.6


def test_run_sil_realistic_mirror_start_is_recovered():
    """run_sil has the same mirror start (the same world as the batch): with the
    old start-up, circle seed WORLD_MIRROR_SEED falls with A1/A3 gated throughout
    (issue 14's seed 8 strayed to 2.1 m at 6.56 s; before issue 14: seed 61 of
    run_sil's world, at 3.3 s)."""
    from hil_sim.runner import run_sil
    kw = dict(duration_s=8.0, seed=WORLD_MIRROR_SEED, profile="realistic", link="none")
    new = run_sil("circle", "2S-B", params=RAW_REF, **kw)
    old = run_sil("circle", "2S-B", params={**RAW_REF, **OLD_STARTUP}, **kw)
    u = new.summary["uwb_rejections"]
    lost = run_sil("circle", "2S-B", params={**RAW_REF, "EST_INIT_FIXES": 1}, **kw).summary
    assert not lost["diverged"] and lost["uwb_rejections"]["est_lost_by_fix"] == 1
    assert not new.summary["diverged"] and new.summary["max_pos_err_m"] < 0.6
    assert u["est_init_restarts"] == 1 and u["est_lost_by_fix"] == 0 and u["est_fix_snaps"] == 2
    assert min(u["est_range_accepted"]) > 50                 # every anchor in use
    assert old.summary["diverged"] and old.summary["diverged_reason"] in ("fell", "position_error")
    assert old.summary["uwb_rejections"]["est_range_accepted"][1] == 0
    assert old.summary["uwb_rejections"]["est_range_accepted"][3] == 0
