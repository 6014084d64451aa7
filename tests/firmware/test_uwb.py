"""UWB multilateration (firmware/src/uwb.c)."""
import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from pytwip._twip import ffi, lib

from twiptest import make_module, module_cfg, snapshot

KNOWN, AUTO, FREE = lib.TWIP_UWB_HEIGHT_KNOWN, lib.TWIP_UWB_HEIGHT_AUTO, lib.TWIP_UWB_HEIGHT_FREE
DEFAULT_ANCHORS = np.array([[6, 6, 2.0], [-6, 6, 2.5], [-6, -6, 2.0], [6, -6, 2.5]])
FLAT_ANCHORS = np.array([[6, 6, 2.0], [-6, 6, 2.0], [-6, -6, 2.0], [6, -6, 2.0]])
ALL = 0b1111


def make_uwb(mode=KNOWN, anchors=None, **kw):
    if anchors is not None:
        kw = {"anchor_m": [[float(c) for c in a] for a in anchors], **kw}
    return make_module("uwb", height_mode=mode, **kw)


def ranges_to(p, anchors=DEFAULT_ANCHORS):
    return np.linalg.norm(np.asarray(anchors, float) - np.asarray(p, float), axis=1)


def solve(ctx, ranges, mask=ALL):
    fix = ffi.new("twip_uwb_fix_t *")
    st = lib.twip_uwb_solve(ctx, ffi.new("float[4]", [float(r) for r in ranges]), mask, fix)
    assert fix.status == st
    return st, fix


def pos(fix):
    return np.array([fix.pos_m[0], fix.pos_m[1], fix.pos_m[2]])


def test_defaults():
    d = lib.twip_uwb_cfg_default
    got = np.array([[d.anchor_m[i][k] for k in range(3)] for i in range(4)])
    assert np.allclose(got, DEFAULT_ANCHORS)
    assert d.height_mode == KNOWN and d.gn_iters == 3
    assert lib.TWIP_UWB_NUM_ANCHORS == 4


def random_positions(rng, n, z):
    """Half inside the anchor square, half outside it (up to 20 m away)."""
    inside = rng.uniform(-5.5, 5.5, (n // 2, 2))
    ang = rng.uniform(0, 2 * math.pi, n - n // 2)
    rad = rng.uniform(9.0, 20.0, n - n // 2)
    outside = np.c_[rad * np.cos(ang), rad * np.sin(ang)]
    xy = np.r_[inside, outside]
    zz = z(rng, n)
    return np.c_[xy, zz]


@pytest.mark.parametrize("mode,anchors,expect_2d", [
    (KNOWN, DEFAULT_ANCHORS, True),
    (KNOWN, FLAT_ANCHORS, True),
    (AUTO, FLAT_ANCHORS, True),       # coplanar -> 2-D
    (AUTO, DEFAULT_ANCHORS, False),   # 2.0/2.5 alternating is 1 m out of plane -> 3-D
    (FREE, DEFAULT_ANCHORS, False),
])
def test_exact_ranges_many_positions(mode, anchors, expect_2d):
    rng = np.random.default_rng(42)
    h = 0.25
    ctx = make_uwb(mode, anchors, tag_height_m=h)
    if expect_2d:
        pts = random_positions(rng, 400, lambda r, n: np.full(n, h))
    else:
        pts = random_positions(rng, 400, lambda r, n: r.uniform(0.0, 1.2, n))
    worst = 0.0
    for p in pts:
        st, fix = solve(ctx, ranges_to(p, anchors))
        assert st == lib.TWIP_OK and fix.valid
        assert fix.mode_2d == expect_2d and fix.n_used == 4 and fix.used_mask == ALL
        assert fix.residual_m < 1e-3
        worst = max(worst, float(np.linalg.norm(pos(fix) - p)))
    assert worst <= 1e-3


@pytest.mark.parametrize("mode", [KNOWN, AUTO])
@pytest.mark.parametrize("mask", [0b0111, 0b1011, 0b1101, 0b1110])
def test_three_anchors_2d(mode, mask):
    rng = np.random.default_rng(mask)
    ctx = make_uwb(mode)
    for p in random_positions(rng, 60, lambda r, n: np.full(n, 0.25)):
        rr = ranges_to(p)
        rr[[i for i in range(4) if not mask & (1 << i)][0]] = math.nan  # unused slot ignored
        st, fix = solve(ctx, rr, mask)
        assert st == lib.TWIP_OK and fix.mode_2d and fix.n_used == 3
        assert np.linalg.norm(pos(fix) - p) <= 1e-3


def test_three_anchors_free_is_degenerate():
    ctx = make_uwb(FREE)
    st, fix = solve(ctx, ranges_to([1, 2, 0.25]), 0b0111)
    assert st == lib.TWIP_ERR_DEGENERATE and not fix.valid


def test_tag_height_is_used():
    ctx = make_uwb(KNOWN)
    p = np.array([4.5, 4.0, 1.0])
    st, fix = solve(ctx, ranges_to(p))  # configured 0.25, true 1.0
    err_wrong = np.linalg.norm(pos(fix)[:2] - p[:2])
    assert err_wrong > 0.03  # 4 cm for a 0.75 m height error near an anchor
    assert lib.twip_uwb_set_tag_height(ctx, 1.0) == lib.TWIP_OK
    st, fix = solve(ctx, ranges_to(p))
    assert st == lib.TWIP_OK and np.linalg.norm(pos(fix) - p) < 1e-4
    before = snapshot(ctx)
    assert lib.twip_uwb_set_tag_height(ctx, math.nan) == lib.TWIP_ERR_NAN
    assert lib.twip_uwb_set_tag_height(ctx, 500.0) == lib.TWIP_ERR_RANGE
    assert lib.twip_uwb_set_tag_height(ffi.NULL, 0.3) == lib.TWIP_ERR_NULL
    assert snapshot(ctx) == before


@pytest.mark.parametrize("mode", [KNOWN, AUTO])
def test_collinear_anchors_degenerate(mode):
    line = np.array([[-6, 0, 2.0], [-2, 0, 2.0], [2, 0, 2.0], [6, 0, 2.0]])
    ctx = make_uwb(mode, line)
    st, fix = solve(ctx, ranges_to([1, 3, 0.25], line))
    assert st == lib.TWIP_ERR_DEGENERATE and not fix.valid
    assert ffi.string(lib.twip_status_str(st)) == b"degenerate geometry or numerics"
    # a diagonal line, and a line with 1 mm wiggles (ill-conditioned)
    for anchors in ([[-6, -6, 2], [-2, -2, 2.5], [2, 2, 2], [6, 6, 2.5]],
                    [[-6, 0, 2], [-2, 0.001, 2], [2, -0.001, 2], [6, 0.0005, 2]]):
        ctx = make_uwb(mode, anchors)
        st, fix = solve(ctx, ranges_to([1, 3, 0.25], anchors))
        assert st == lib.TWIP_ERR_DEGENERATE and not fix.valid


def test_coincident_anchors_degenerate():
    same = np.array([[1, 1, 2.0]] * 4)
    for mode in (KNOWN, AUTO, FREE):
        ctx = make_uwb(mode, same)
        st, fix = solve(ctx, ranges_to([3, 3, 0.25], same))
        assert st == lib.TWIP_ERR_DEGENERATE and not fix.valid
    # two distinct positions only (pairs coincide): still a line of anchors
    pairs = np.array([[6, 6, 2.0], [6, 6, 2.0], [-6, -6, 2.0], [-6, -6, 2.0]])
    ctx = make_uwb(KNOWN, pairs)
    st, fix = solve(ctx, ranges_to([0, 3, 0.25], pairs))
    assert st == lib.TWIP_ERR_DEGENERATE
    # three used anchors of which two coincide
    ctx = make_uwb(KNOWN, [[6, 6, 2], [6, 6, 2], [-6, 6, 2], [0, -6, 2]])
    st, fix = solve(ctx, ranges_to([0, 0, 0.25], [[6, 6, 2], [6, 6, 2], [-6, 6, 2], [0, -6, 2]]), 0b0111)
    assert st == lib.TWIP_ERR_DEGENERATE and not fix.valid


def test_free_with_coplanar_anchors_degenerate():
    ctx = make_uwb(FREE, FLAT_ANCHORS)
    st, fix = solve(ctx, ranges_to([1, 2, 0.25], FLAT_ANCHORS))
    assert st == lib.TWIP_ERR_DEGENERATE and not fix.valid
    # within the tolerance still counts as coplanar (tetrahedron height 2 cm < 5 cm)
    tilted = FLAT_ANCHORS.copy()
    tilted[1, 2] += 0.04
    ctx = make_uwb(FREE, tilted)
    st, fix = solve(ctx, ranges_to([1, 2, 0.25], tilted))
    assert st == lib.TWIP_ERR_DEGENERATE
    ctx = make_uwb(AUTO, tilted)
    st, fix = solve(ctx, ranges_to([1, 2, 0.25], tilted))
    assert st == lib.TWIP_OK and fix.mode_2d


def test_too_few_anchors():
    ctx = make_uwb(KNOWN)
    for mask in (0, 0b0001, 0b0101):
        st, fix = solve(ctx, ranges_to([1, 1, 0.25]), mask)
        assert st == lib.TWIP_ERR_DEGENERATE and not fix.valid


def test_bad_ranges_refused():
    ctx = make_uwb(KNOWN)
    good = ranges_to([1, 1, 0.25])
    for i, bad, expect in [(0, math.nan, "TWIP_ERR_NAN"), (2, math.inf, "TWIP_ERR_NAN"),
                           (1, -1.0, "TWIP_ERR_RANGE"), (3, 0.0, "TWIP_ERR_RANGE"),
                           (3, 80.0, "TWIP_ERR_RANGE")]:
        rr = good.copy()
        rr[i] = bad
        st, fix = solve(ctx, rr)
        assert st == getattr(lib, expect) and not fix.valid
    st, fix = solve(ctx, good, 0b10000)
    assert st == lib.TWIP_ERR_INVALID
    fix = ffi.new("twip_uwb_fix_t *")
    assert lib.twip_uwb_solve(ctx, ffi.NULL, ALL, fix) == lib.TWIP_ERR_NULL
    assert lib.twip_uwb_solve(ctx, ffi.new("float[4]", list(good)), ALL, ffi.NULL) == lib.TWIP_ERR_NULL
    fresh = ffi.new("twip_uwb_t *")
    assert lib.twip_uwb_solve(fresh, ffi.new("float[4]", list(good)), ALL, fix) == lib.TWIP_ERR_STATE


def test_residual_flags_corrupted_range():
    """Inside the anchor square a 2 m error on one range lifts the RMS residual
    to ~0.6-0.9 m (two redundant ranges in 2-D). Far outside the square the
    geometry absorbs more of it (measured: 0.48 m at (17.8, -7.5))."""
    ctx = make_uwb(KNOWN)
    rng = np.random.default_rng(5)
    for p in np.c_[rng.uniform(-6, 6, (60, 2)), np.full(60, 0.25)]:
        rr = ranges_to(p)
        noisy = rr + rng.normal(0, 0.05, 4)  # DW1000-like noise: accepted
        st, fix = solve(ctx, noisy)
        assert st == lib.TWIP_OK and fix.valid and fix.residual_m < 0.2
        bad = rr.copy()
        bad[rng.integers(4)] += 2.0  # NLOS / gross outlier
        st, fix = solve(ctx, bad)
        assert st == lib.TWIP_ERR_INVALID and not fix.valid
        assert fix.residual_m > 0.5 and fix.n_used == 4


@pytest.mark.slow
@pytest.mark.parametrize("mode,anchors", [(KNOWN, DEFAULT_ANCHORS), (AUTO, FLAT_ANCHORS)])
def test_noisy_ranges_match_nonlinear_least_squares(mode, anchors):
    """2-D: Gauss-Newton reaches the least-squares optimum scipy finds."""
    rng = np.random.default_rng(9)
    ctx = make_uwb(mode, anchors, max_residual_m=5.0)
    ctx0 = make_uwb(mode, anchors, max_residual_m=5.0, gn_iters=0)
    h = 0.25
    for _ in range(60):
        p = np.array([rng.uniform(-8, 8), rng.uniform(-8, 8), h])
        rr32 = np.float32(ranges_to(p, anchors) + rng.normal(0, 0.1, 4)).astype(float)
        st, fix = solve(ctx, rr32)
        assert st == lib.TWIP_OK and fix.mode_2d
        res = least_squares(lambda q: np.linalg.norm(anchors - [q[0], q[1], h], axis=1) - rr32,
                            p[:2], xtol=1e-12, ftol=1e-12)
        assert np.linalg.norm(pos(fix) - np.r_[res.x, h]) < 1e-3
        assert fix.residual_m == pytest.approx(math.sqrt(2 * res.cost / 4), abs=1e-4)
        st0, fix0 = solve(ctx0, rr32)
        assert fix.residual_m <= fix0.residual_m + 1e-6


def test_known_height_beats_3d_with_default_anchors():
    """Why KNOWN is the default: with anchors 0.5 m apart in height the 3-D
    solution's z is nearly unobservable (measured with sigma = 0.1 m: z RMS
    error ~1.4 m, 28 % of fixes more than 0.5 m off), while xy is about the
    same in both modes (~0.11 m RMS)."""
    rng = np.random.default_rng(1)
    err = {}
    for mode in (KNOWN, FREE):
        ctx = make_uwb(mode, max_residual_m=5.0)
        ctx0 = make_uwb(mode, max_residual_m=5.0, gn_iters=0)
        exy, ez = [], []
        for _ in range(500):
            p = np.array([rng.uniform(-6, 6), rng.uniform(-6, 6), 0.25])
            rr = ranges_to(p) + rng.normal(0, 0.1, 4)
            st, fix = solve(ctx, rr)
            assert st == lib.TWIP_OK
            assert fix.residual_m <= solve(ctx0, rr)[1].residual_m + 1e-6  # GN never worsens
            exy.append(np.linalg.norm(pos(fix)[:2] - p[:2]))
            ez.append(pos(fix)[2] - p[2])
        err[mode] = (math.sqrt(np.mean(np.square(exy))), math.sqrt(np.mean(np.square(ez))))
    assert err[KNOWN][0] < 0.13 and err[KNOWN][1] == 0.0
    assert err[FREE][1] > 0.5
    assert err[FREE][0] > 0.9 * err[KNOWN][0]


def feed(ctx, tick, **ranges):
    rr = [0.0] * 4
    mask = 0
    for k, v in ranges.items():
        i = int(k[1:])
        rr[i] = v
        mask |= 1 << i
    fix = ffi.new("twip_uwb_fix_t *")
    ret = lib.twip_uwb_update(ctx, ffi.new("float[4]", rr), mask, tick, fix)
    return ret, fix


def test_freshness_all_four():
    ctx = make_uwb(KNOWN)
    r = ranges_to([1.0, -2.0, 0.25])
    # at start-up an anchor never heard counts as stale: three are enough
    assert feed(ctx, 0, a0=r[0], a1=r[1])[0] == 0
    ret, fix = feed(ctx, 0, a2=r[2])
    assert ret == 1 and fix.used_mask == 0b0111
    ret, fix = feed(ctx, 0, a3=r[3], a0=r[0], a1=r[1], a2=r[2])
    assert ret == 1 and fix.used_mask == ALL
    # once all have reported, a fix waits for all four
    assert feed(ctx, 0, a0=r[0])[0] == 0
    assert feed(ctx, 1, a1=r[1], a2=r[2])[0] == 0
    ret, fix = feed(ctx, 2, a3=r[3])
    assert ret == 1 and fix.valid and fix.n_used == 4 and fix.tick == 2
    assert np.linalg.norm(pos(fix) - [1.0, -2.0, 0.25]) < 1e-4
    # fresh marks are cleared: one new range is not enough
    assert feed(ctx, 3, a0=r[0])[0] == 0
    assert feed(ctx, 4, a1=r[1], a2=r[2], a3=r[3])[0] == 1
    assert ctx.n_fixes == 4 and ctx.n_valid_fixes == 4
    last = ffi.new("twip_uwb_fix_t *")
    assert lib.twip_uwb_get_last_fix(ctx, last) == lib.TWIP_OK and last.tick == 4


def test_freshness_silent_anchor_goes_stale():
    ctx = make_uwb(KNOWN, max_age_ticks=40)
    r = ranges_to([-3.0, 4.0, 0.25])
    assert feed(ctx, 3, a0=r[0], a1=r[1], a2=r[2], a3=r[3])[0] == 1
    # anchor 3 falls silent; 0..2 keep reporting
    assert feed(ctx, 10, a0=r[0], a1=r[1], a2=r[2])[0] == 0  # anchor 3 is 7 ticks old: wait
    assert feed(ctx, 43)[0] == 0                             # age 40 = max_age: still waiting
    ret, fix = feed(ctx, 44)                                 # age 41: stale -> solve with 3
    assert ret == 1 and fix.n_used == 3 and fix.used_mask == 0b0111 and fix.mode_2d
    assert np.linalg.norm(pos(fix) - [-3.0, 4.0, 0.25]) < 1e-4
    # from now on three fresh ranges are enough
    assert feed(ctx, 50, a0=r[0], a1=r[1])[0] == 0
    assert feed(ctx, 51, a2=r[2])[0] == 1


def test_freshness_never_heard_and_expired():
    ctx = make_uwb(KNOWN, max_age_ticks=40)
    r = ranges_to([0.5, 0.5, 0.25])
    # anchor 2 never reports: 0, 1, 3 suffice once fresh
    assert feed(ctx, 0, a0=r[0], a1=r[1])[0] == 0
    ret, fix = feed(ctx, 1, a3=r[3])
    assert ret == 1 and fix.used_mask == 0b1011
    # a fresh range that waits too long expires instead of joining a late fix
    ctx = make_uwb(KNOWN, max_age_ticks=40)
    assert feed(ctx, 0, a0=r[0])[0] == 0
    ret, fix = feed(ctx, 100, a1=r[1], a2=r[2], a3=r[3])
    assert ret == 1 and fix.used_mask == 0b1110


def test_rejected_ranges_counted_others_used():
    ctx = make_uwb(KNOWN)
    r = ranges_to([2.0, 2.0, 0.25])
    ret, _ = feed(ctx, 0, a0=r[0], a1=r[1], a2=math.nan, a3=r[3])
    assert ret == 1  # anchor 2 never stored -> 3 fresh + 1 never heard
    assert ctx.n_rejected[2] == 1 and ctx.n_accepted[2] == 0
    assert ctx.n_accepted[0] == 1 and ctx.n_rejected[0] == 0
    ret, fix = feed(ctx, 1, a0=-0.5, a1=r[1], a2=r[2], a3=200.0)
    assert ret == 0 and ctx.n_rejected[0] == 1 and ctx.n_rejected[3] == 1
    assert ctx.fresh_mask == 0b0110
    ret, fix = feed(ctx, 2, a0=r[0], a3=r[3])
    assert ret == 1 and fix.valid and np.linalg.norm(pos(fix)[:2] - [2.0, 2.0]) < 1e-4


def test_update_tick_wrap():
    ctx = make_uwb(KNOWN, max_age_ticks=10)
    r = ranges_to([1.0, 1.0, 0.25])
    t0 = 2 ** 32 - 3
    assert feed(ctx, t0, a0=r[0], a1=r[1], a2=r[2], a3=r[3])[0] == 1
    assert feed(ctx, 2 ** 32 - 1, a0=r[0], a1=r[1], a2=r[2])[0] == 0  # anchor 3 age 2
    ret, fix = feed(ctx, 8, a0=r[0])  # after the wrap: anchor 3 age 11 -> stale
    assert ret == 1 and fix.used_mask == 0b0111


def test_update_refusals_leave_ctx_unchanged():
    ctx = make_uwb(KNOWN)
    r = ranges_to([1.0, 1.0, 0.25])
    feed(ctx, 0, a0=r[0])
    before = snapshot(ctx)
    rr = ffi.new("float[4]", list(r))
    fix = ffi.new("twip_uwb_fix_t *")
    assert lib.twip_uwb_update(ctx, rr, 0b10001, 1, fix) == lib.TWIP_ERR_INVALID
    assert lib.twip_uwb_update(ctx, rr, ALL, 1, ffi.NULL) == lib.TWIP_ERR_NULL
    assert lib.twip_uwb_update(ctx, ffi.NULL, ALL, 1, fix) == lib.TWIP_ERR_NULL
    assert lib.twip_uwb_update(ffi.NULL, rr, ALL, 1, fix) == lib.TWIP_ERR_NULL
    assert snapshot(ctx) == before
    assert lib.twip_uwb_update(ctx, ffi.NULL, 0, 1, fix) == 0  # poll without data
    fresh = ffi.new("twip_uwb_t *")
    assert lib.twip_uwb_update(fresh, rr, ALL, 1, fix) == lib.TWIP_ERR_STATE
    assert lib.twip_uwb_get_last_fix(fresh, fix) == lib.TWIP_ERR_STATE
    assert lib.twip_uwb_get_last_fix(make_uwb(), fix) == lib.TWIP_ERR_STATE


@pytest.mark.parametrize("field,value,expect", [
    ("height_mode", 7, "TWIP_ERR_INVALID"), ("tag_height_m", math.nan, "TWIP_ERR_NAN"),
    ("min_range_m", 60.0, "TWIP_ERR_INVALID"), ("min_range_m", -1.0, "TWIP_ERR_RANGE"),
    ("max_range_m", 5000.0, "TWIP_ERR_RANGE"), ("gn_iters", 50, "TWIP_ERR_RANGE"),
    ("max_residual_m", 0.0, "TWIP_ERR_RANGE"), ("coplanar_tol_m", -0.1, "TWIP_ERR_RANGE"),
    ("min_rel_det", 0.0, "TWIP_ERR_RANGE"),
])
def test_bad_config_refused(field, value, expect):
    ctx = make_uwb(AUTO)
    before = snapshot(ctx)
    cfg = module_cfg("uwb", **{field: value})
    assert lib.twip_uwb_init(ctx, cfg) == getattr(lib, expect)
    assert snapshot(ctx) == before


def test_bad_anchor_refused():
    ctx = make_uwb(AUTO)
    before = snapshot(ctx)
    cfg = module_cfg("uwb")
    cfg.anchor_m[2][1] = math.nan
    assert lib.twip_uwb_init(ctx, cfg) == lib.TWIP_ERR_NAN
    cfg.anchor_m[2][1] = 2000.0
    assert lib.twip_uwb_init(ctx, cfg) == lib.TWIP_ERR_RANGE
    assert lib.twip_uwb_init(ctx, ffi.NULL) == lib.TWIP_ERR_NULL
    assert snapshot(ctx) == before
