"""Tests of firmware/src/trajectory.c (docs/model.md §3)."""
import math

import numpy as np
import pytest

from pytwip._twip import ffi, lib

from twiptest import make_module

TYPES = {"circle": lib.TWIP_TRAJ_CIRCLE, "trifolium": lib.TWIP_TRAJ_TRIFOLIUM,
         "hexagon": lib.TWIP_TRAJ_HEXAGON}


def make(kind, **over):
    return make_module("traj", type=TYPES[kind], **over)


def ev(tr, t):
    r = ffi.new("twip_ref_t *")
    assert lib.twip_traj_eval(tr, t, r) == lib.TWIP_OK
    return r


def vec(r):
    return np.array([r.x_m, r.y_m, r.delta_rad, r.v_mps, r.w_radps, r.dv_mps2, r.dw_radps2])


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


# ---------------------------------------------------------------- closed forms

def test_circle_closed_form():
    tr = make("circle")
    for t in [0.0, 1.0, 3.3, 10.0, 12.5]:
        r = ev(tr, t)
        w = 0.5
        assert r.x_m == pytest.approx(math.cos(w * t), abs=2e-6)
        assert r.y_m == pytest.approx(math.sin(w * t), abs=2e-6)
        assert wrap(r.delta_rad - (w * t + math.pi / 2)) == pytest.approx(0.0, abs=3e-6)
        assert -math.pi < r.delta_rad <= math.pi
        assert r.v_mps == pytest.approx(0.5)
        assert r.w_radps == pytest.approx(0.5)
        assert r.dv_mps2 == 0.0 and r.dw_radps2 == 0.0


def test_trifolium_closed_form_and_start():
    tr = make("trifolium")
    rho, c = 5.0, 0.05
    for t in [0.0, 2.0, 7.7, 20.0, 40.0]:
        r = ev(tr, t)
        x = rho * math.cos(3 * c * t) * math.cos(c * t)
        y = rho * math.cos(3 * c * t) * math.sin(c * t)
        assert r.x_m == pytest.approx(x, abs=1e-5)
        assert r.y_m == pytest.approx(y, abs=1e-5)
    r0 = ev(tr, 0.0)
    # at t = 0: p = (5, 0), p' = (0, rho c) so v = 0.25 heading pi/2
    assert r0.v_mps == pytest.approx(0.25, rel=1e-6)
    assert r0.delta_rad == pytest.approx(math.pi / 2, abs=1e-6)
    # curvature of the rose r = rho cos 3a at a = 0: (r^2 + 2r'^2 - r r'')/(r^2+r'^2)^1.5
    # = (25 + 0 + 225)/125 / ... = 10/rho ; omega = v * kappa = 0.25 * 2 = 0.5
    assert r0.w_radps == pytest.approx(0.5, rel=1e-5)


def test_hexagon_vertices_and_sides():
    tr = make("hexagon")
    R, v = 2.0, 0.5
    side = R / v
    verts = [(R * math.cos(k * math.pi / 3), R * math.sin(k * math.pi / 3)) for k in range(7)]
    for k in range(6):
        r = ev(tr, k * side)
        assert r.x_m == pytest.approx(verts[k][0], abs=1e-5)
        assert r.y_m == pytest.approx(verts[k][1], abs=1e-5)
        hd = 2 * math.pi / 3 + k * math.pi / 3
        assert wrap(r.delta_rad - hd) == pytest.approx(0.0, abs=1e-6)
        assert r.v_mps == pytest.approx(v) and r.w_radps == 0.0
        # midpoint of the side is the average of its two vertices
        m = ev(tr, (k + 0.5) * side)
        assert m.x_m == pytest.approx(0.5 * (verts[k][0] + verts[k + 1][0]), abs=1e-5)
        assert m.y_m == pytest.approx(0.5 * (verts[k][1] + verts[k + 1][1]), abs=1e-5)
        assert m.delta_rad == pytest.approx(r.delta_rad)
        # just before the next vertex: heading still that of side k, position ~ vertex k+1
        e = ev(tr, (k + 1) * side - 1e-3)
        assert e.delta_rad == pytest.approx(r.delta_rad)
        assert e.x_m == pytest.approx(verts[k + 1][0], abs=1e-3)
        # 60 degree jump at the next vertex
        if k < 5:
            n = ev(tr, (k + 1) * side)
            assert wrap(n.delta_rad - e.delta_rad) == pytest.approx(math.pi / 3, abs=1e-5)
    # distance of every sample to the centre between apothem and circumradius
    for t in np.linspace(0, 24, 97):
        r = ev(tr, float(t))
        d = math.hypot(r.x_m, r.y_m)
        assert R * math.sqrt(3) / 2 - 1e-5 <= d <= R + 1e-5


# ---------------------------------------------------------- derivatives by FD

def fd_check(kind, ts, h=1e-2):
    """Analytic derivatives against central differences of the C function."""
    tr = make(kind)
    for t in ts:
        a, b, m = vec(ev(tr, t - h)), vec(ev(tr, t + h)), vec(ev(tr, t))
        xd = (b[0] - a[0]) / (2 * h)
        yd = (b[1] - a[1]) / (2 * h)
        dd = wrap(b[2] - a[2]) / (2 * h)
        # speed and yaw rate against differences of position and heading
        assert m[3] == pytest.approx(math.hypot(xd, yd), rel=2e-3, abs=1e-4)
        assert m[4] == pytest.approx(dd, rel=2e-3, abs=2e-4)
        # velocity direction = heading
        assert wrap(math.atan2(yd, xd) - m[2]) == pytest.approx(0.0, abs=2e-3)
        # dv, dw against differences of v and w
        assert m[5] == pytest.approx((b[3] - a[3]) / (2 * h), rel=5e-3, abs=2e-4)
        assert m[6] == pytest.approx((b[4] - a[4]) / (2 * h), rel=5e-3, abs=5e-4)


def test_circle_derivatives_fd():
    fd_check("circle", [0.5, 2.0, 5.0, 9.0, 11.0])


def test_trifolium_derivatives_fd():
    # includes points near the centre crossing (cos 3ct = 0 at t = 10.47 s)
    fd_check("trifolium", [0.5, 3.0, 7.0, 10.0, 10.47, 15.0, 21.0, 33.0, 50.0, 62.0])


def test_trifolium_yaw_rate_has_a_nonzero_derivative():
    tr = make("trifolium")
    assert max(abs(ev(tr, float(t)).dw_radps2) for t in np.linspace(0, 60, 61)) > 1e-3
    assert max(abs(ev(tr, float(t)).dv_mps2) for t in np.linspace(0, 60, 61)) > 1e-3


def test_hexagon_derivatives_on_sides():
    fd_check("hexagon", [1.0, 5.5, 9.0, 14.0, 17.5, 22.0], h=1e-2)


# ---------------------------------------------------------------- periodicity

@pytest.mark.parametrize("kind,period", [("circle", 4 * math.pi), ("trifolium", math.pi / 0.05),
                                         ("hexagon", 24.0)])
def test_period_and_periodicity(kind, period):
    tr = make(kind)
    p = ffi.new("float *")
    assert lib.twip_traj_period(tr, p) == lib.TWIP_OK
    assert p[0] == pytest.approx(period, rel=1e-6)
    for t in [0.3, 1.7, 3.9]:
        a = vec(ev(tr, t))
        b = vec(ev(tr, t + 3 * p[0]))
        d = a - b
        d[2] = wrap(d[2])
        assert np.max(np.abs(d)) < 5e-4


def test_large_time_stays_accurate():
    """Phase reduction: at t ~ 1e5 s the circle still lies on the circle and the
    heading matches its position (float32 t has a resolution of ~8 ms there)."""
    tr = make("circle")
    t = 100000.0
    r = ev(tr, t)
    assert math.hypot(r.x_m, r.y_m) == pytest.approx(1.0, abs=1e-5)
    assert wrap(r.delta_rad - math.atan2(r.y_m, r.x_m) - math.pi / 2) == pytest.approx(0.0, abs=1e-4)
    tt = float(np.float32(t))
    assert r.x_m == pytest.approx(math.cos(0.5 * tt), abs=5e-3)


# ---------------------------------------------------------------- start poses

@pytest.mark.parametrize("kind,pose", [("circle", (1.3, -0.3, 2 * math.pi / 3)),
                                       ("trifolium", (5.3, -1.3, 0.6 * math.pi)),
                                       ("hexagon", (2.3, 0.0, 2 * math.pi / 3))])
def test_start_pose(kind, pose):
    tr = make(kind)
    x, y, d = ffi.new("float *"), ffi.new("float *"), ffi.new("float *")
    assert lib.twip_traj_start_pose(tr, x, y, d) == lib.TWIP_OK
    assert (x[0], y[0], d[0]) == pytest.approx(pose, abs=1e-6)
    assert lib.twip_traj_start_pose(tr, ffi.NULL, y, d) == lib.TWIP_ERR_NULL


# ---------------------------------------------------------------- refusals

def test_eval_refusals_leave_output_unchanged():
    tr = make("trifolium")
    r = ffi.new("twip_ref_t *")
    r.x_m = 123.0
    assert lib.twip_traj_eval(tr, -0.1, r) == lib.TWIP_ERR_RANGE
    assert lib.twip_traj_eval(tr, float("nan"), r) == lib.TWIP_ERR_NAN
    assert lib.twip_traj_eval(tr, float("inf"), r) == lib.TWIP_ERR_NAN
    assert r.x_m == 123.0
    assert lib.twip_traj_eval(ffi.NULL, 0.0, r) == lib.TWIP_ERR_NULL
    assert lib.twip_traj_eval(tr, 0.0, ffi.NULL) == lib.TWIP_ERR_NULL
    fresh = ffi.new("twip_traj_t *")
    assert lib.twip_traj_eval(fresh, 0.0, r) == lib.TWIP_ERR_STATE


@pytest.mark.parametrize("field", ["circle_radius_m", "circle_speed_mps", "trifolium_rho_m",
                                   "trifolium_c_radps", "hexagon_radius_m", "hexagon_speed_mps"])
@pytest.mark.parametrize("bad,code", [(0.0, "RANGE"), (-1.0, "RANGE"), (1e6, "RANGE"),
                                      (float("nan"), "NAN"), (float("inf"), "NAN")])
def test_init_refusals(field, bad, code):
    cfg = ffi.new("twip_traj_cfg_t *")
    cfg[0] = lib.twip_traj_cfg_default
    setattr(cfg, field, bad)
    tr = ffi.new("twip_traj_t *")
    tr.period_s = -7.0
    assert lib.twip_traj_init(tr, cfg) == getattr(lib, "TWIP_ERR_" + code)
    assert tr.period_s == -7.0 and tr.initialised == 0


def test_init_refuses_bad_type_and_null():
    cfg = ffi.new("twip_traj_cfg_t *")
    cfg[0] = lib.twip_traj_cfg_default
    cfg.type = 7
    tr = ffi.new("twip_traj_t *")
    assert lib.twip_traj_init(tr, cfg) == lib.TWIP_ERR_INVALID
    assert lib.twip_traj_init(ffi.NULL, cfg) == lib.TWIP_ERR_NULL
    assert lib.twip_traj_init(tr, ffi.NULL) == lib.TWIP_ERR_NULL
