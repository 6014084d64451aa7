/* The feasible reference (REF_MODE = 1, trajectory.h, docs/model.md section
 * 3.7): over whole runs of every shape, sampled every millisecond, the speed,
 * acceleration, yaw rate, yaw acceleration, lean and centripetal limits hold,
 * the reference is continuous and its rates are its derivatives; the rounded
 * corner's geometry; the stop-and-turn dwell on the vertex; the run length
 * covers the laps; the raw mode ignores every REF_* setting. */
#include "twip_test.h"

#define DT_S 1.0e-3f
#define PI_F 3.14159265f

static twip_traj_t traj;
static twip_path_t path;

/* a straight line along x at 0.5 m/s (open) or a circle of 2 m/s^... (closed):
 * Hermite cubics between knots (the C test of the run lengths builds the same) */
static void make_path(uint32_t n, float h, bool closed)
{
  memset(&path, 0, sizeof path);
  path.n_seg = n;
  path.seg_s = h;
  path.closed = closed ? 1u : 0u;
  for (uint32_t k = 0; k < n; k++) {
    float p0[2], p1[2], v0[2], v1[2];
    if (closed) {
      const float two_pi = 2.0f * PI_F, R = 0.5f * h * (float)n / two_pi;
      const float a0 = two_pi * (float)k / (float)n, a1 = two_pi * (float)(k + 1u) / (float)n;
      const float w = two_pi / ((float)n * h);
      p0[0] = R * cosf(a0); p0[1] = R * sinf(a0);
      p1[0] = R * cosf(a1); p1[1] = R * sinf(a1);
      v0[0] = -R * w * sinf(a0); v0[1] = R * w * cosf(a0);
      v1[0] = -R * w * sinf(a1); v1[1] = R * w * cosf(a1);
    } else {
      p0[0] = 0.5f * h * (float)k; p0[1] = 0.0f;
      p1[0] = 0.5f * h * (float)(k + 1u); p1[1] = 0.0f;
      v0[0] = v1[0] = 0.5f; v0[1] = v1[1] = 0.0f;
    }
    float *c[2] = {path.seg[k].x, path.seg[k].y};
    for (int i = 0; i < 2; i++) {
      c[i][0] = p0[i];
      c[i][1] = v0[i];
      c[i][2] = (3.0f * (p1[i] - p0[i]) / h - 2.0f * v0[i] - v1[i]) / h;
      c[i][3] = (2.0f * (p0[i] - p1[i]) / h + v0[i] + v1[i]) / (h * h);
    }
  }
}

static twip_traj_cfg_t feasible(twip_traj_type_t type, twip_corner_t corner)
{
  twip_traj_cfg_t c = twip_traj_cfg_default;
  c.type = type;
  c.ref_mode = (uint8_t)TWIP_REF_FEASIBLE;
  c.hex_corner = (uint8_t)corner;
  return c;
}

static void init(const twip_traj_cfg_t *c)
{
  assert_int_equal(twip_traj_init_path(&traj, c, c->type == TWIP_TRAJ_PATH ? &path : NULL),
                   TWIP_OK);
}

static twip_ref_t at(float t)
{
  twip_ref_t r;
  assert_int_equal(twip_traj_eval(&traj, t, &r), TWIP_OK);
  return r;
}

static float run_s(void)
{
  twip_traj_run_t r;
  assert_int_equal(twip_traj_run_time(&traj, &r), TWIP_OK);
  return r.run_s;
}

static float wrapf(float a)
{
  return atan2f(sinf(a), cosf(a));
}

/* Every limit over [0, run + 5 s] at 1 ms, continuity and the rates being the
 * derivatives (finite differences of the float32 position: tolerances of
 * float32 rounding over 1 ms steps). c1_path: the raw path is only C1 (the
 * Hermite test paths: their acceleration and curvature, so dv_r and omega_r,
 * step a little at a knot, which no time map removes; pytwip's fits are C2),
 * so dv and dw are not checked against the steps of v and w. Returns the peaks seen. */
typedef struct {
  float v, a, w, wd, lat;
} peaks_t;

static peaks_t check_whole_run(const twip_traj_cfg_t *c, bool c1_path)
{
  init(c);
  const float amax = fminf(c->ref_amax_mps2, TWIP_REF_G_MPS2 * tanf(c->ref_lean_max_rad));
  const float rel = 1.0f + 1.0e-4f;
  const float end = run_s() + 5.0f;
  peaks_t pk = {0};
  twip_ref_t prev = at(0.0f);
  assert_true(prev.v_mps == 0.0f && prev.w_radps == 0.0f); /* from rest */
  const uint32_t n = (uint32_t)(end / DT_S);
  float t_prev = 0.0f;
  for (uint32_t i = 1; i <= n; i++) {
    const float t = (float)i * 1.0e-3f;
    const float dt = t - t_prev; /* exact in float32; 1 ms to float32's resolution of t */
    t_prev = t;
    const twip_ref_t r = at(t);
    if (fabsf(r.v_mps) > c->ref_vmax_mps * rel || fabsf(r.dv_mps2) > amax * rel ||
        fabsf(r.w_radps) > c->ref_wmax_radps * rel || fabsf(r.dw_radps2) > c->ref_wdmax_radps2 * rel ||
        fabsf(r.v_mps * r.w_radps) > c->ref_alat_max_mps2 * rel ||
        atanf(fabsf(r.dv_mps2) / TWIP_REF_G_MPS2) > c->ref_lean_max_rad * rel) {
      fail_msg("limit exceeded at t = %.3f: v %.4f dv %.4f w %.4f dw %.4f vw %.4f", (double)t,
               (double)r.v_mps, (double)r.dv_mps2, (double)r.w_radps, (double)r.dw_radps2,
               (double)(r.v_mps * r.w_radps));
    }
    /* continuity: no step larger than the limits allow over one millisecond */
    /* (the float32 positions and headings carry a few ulps of t x the rate) */
    const float ulp_t = 1.2e-7f * t;
    const float dp = hypotf(r.x_m - prev.x_m, r.y_m - prev.y_m);
    const float dd = fabsf(wrapf(r.delta_rad - prev.delta_rad));
    if (dp > c->ref_vmax_mps * dt * rel + 2.0e-6f + 4.0f * ulp_t * c->ref_vmax_mps ||
        dd > c->ref_wmax_radps * dt * rel + 2.0e-6f + 4.0f * ulp_t * c->ref_wmax_radps ||
        fabsf(r.v_mps - prev.v_mps) > amax * dt * rel + 1.0e-6f + 4.0f * ulp_t * amax ||
        fabsf(r.w_radps - prev.w_radps) >
            c->ref_wdmax_radps2 * dt * rel + 1.0e-6f + 4.0f * ulp_t * c->ref_wdmax_radps2) {
      fail_msg("type %d corner %d: step at t = %.3f: position %.6f m, heading %.6f rad, v %.6f, w %.6f",
               (int)c->type, (int)c->hex_corner, (double)t,
               (double)dp, (double)dd, (double)(r.v_mps - prev.v_mps),
               (double)(r.w_radps - prev.w_radps));
    }
    /* the rates are the derivatives: trapezoidal rule over the step */
    const float vm = 0.5f * (r.v_mps + prev.v_mps);
    const float wm = 0.5f * (r.w_radps + prev.w_radps);
    if (fabsf(dp - fabsf(vm) * dt) > 2.0e-6f + 1.0e-3f * fabsf(vm) * dt + 4.0f * ulp_t * c->ref_vmax_mps ||
        fabsf(wrapf(r.delta_rad - prev.delta_rad) - wm * dt) >
            2.0e-6f + 1.0e-3f * fabsf(wm) * dt + 4.0f * ulp_t * c->ref_wmax_radps ||
        (!c1_path && fabsf(r.v_mps - prev.v_mps - 0.5f * (r.dv_mps2 + prev.dv_mps2) * dt) > 2.0e-6f) ||
        (!c1_path &&
         fabsf(r.w_radps - prev.w_radps - 0.5f * (r.dw_radps2 + prev.dw_radps2) * dt) > 4.0e-6f)) {
      fail_msg("type %d corner %d: rates are not the derivatives at t = %.3f: %g %g %g %g",
               (int)c->type, (int)c->hex_corner, (double)t,
               (double)(dp - fabsf(vm) * dt),
               (double)(wrapf(r.delta_rad - prev.delta_rad) - wm * dt),
               (double)(r.v_mps - prev.v_mps - 0.5f * (r.dv_mps2 + prev.dv_mps2) * dt),
               (double)(r.w_radps - prev.w_radps - 0.5f * (r.dw_radps2 + prev.dw_radps2) * dt));
    }
    pk.v = fmaxf(pk.v, fabsf(r.v_mps));
    pk.a = fmaxf(pk.a, fabsf(r.dv_mps2));
    pk.w = fmaxf(pk.w, fabsf(r.w_radps));
    pk.wd = fmaxf(pk.wd, fabsf(r.dw_radps2));
    pk.lat = fmaxf(pk.lat, fabsf(r.v_mps * r.w_radps));
    prev = r;
  }
  return pk;
}

static void limits_hold_on_every_shape(void **state)
{
  (void)state;
  twip_traj_cfg_t c = feasible(TWIP_TRAJ_CIRCLE, TWIP_CORNER_ROUND);
  peaks_t pk = check_whole_run(&c, false);
  assert_true(pk.v > 0.499f); /* the circle's 0.5 m/s is within the limits: kept */

  c = feasible(TWIP_TRAJ_TRIFOLIUM, TWIP_CORNER_ROUND);
  pk = check_whole_run(&c, false);
  assert_true(pk.v > 0.9f * c.ref_vmax_mps); /* raw 0.75 m/s peaks: slowed to the limit */

  c = feasible(TWIP_TRAJ_HEXAGON, TWIP_CORNER_ROUND);
  pk = check_whole_run(&c, false);
  assert_true(pk.a > 0.99f * c.ref_amax_mps2 && pk.wd > 0.99f * c.ref_wdmax_radps2);

  c = feasible(TWIP_TRAJ_HEXAGON, TWIP_CORNER_STOP_TURN);
  pk = check_whole_run(&c, false);
  assert_true(pk.lat == 0.0f); /* it never turns while moving */

  c = feasible(TWIP_TRAJ_PATH, TWIP_CORNER_ROUND);
  make_path(8, 2.0f, true);
  (void)check_whole_run(&c, true);
  make_path(4, 2.5f, false);
  (void)check_whole_run(&c, true);
}

/* Tight limits, each of which binds somewhere. */
static void tight_limits_hold_too(void **state)
{
  (void)state;
  const twip_traj_type_t types[3] = {TWIP_TRAJ_CIRCLE, TWIP_TRAJ_TRIFOLIUM, TWIP_TRAJ_HEXAGON};
  for (int corner = 0; corner < 2; corner++) {
    for (int i = 0; i < 3; i++) {
      twip_traj_cfg_t c = feasible(types[i], (twip_corner_t)corner);
      c.ref_vmax_mps = 0.3f;
      c.ref_amax_mps2 = 0.4f;
      c.ref_lean_max_rad = 0.01f; /* g tan 0.01 = 0.098 m/s^2 < REF_AMAX: the lean binds */
      c.ref_wmax_radps = 0.4f;
      c.ref_wdmax_radps2 = 0.5f;
      c.ref_alat_max_mps2 = 0.1f;
      c.ref_start_s = 0.0f;
      const peaks_t pk = check_whole_run(&c, false);
      /* the lean limit is the acceleration reached (the trifolium's time scale is
       * set by its speed and lateral peaks, its acceleration stays below) */
      if (types[i] != TWIP_TRAJ_TRIFOLIUM && !(pk.a > 0.9f * 9.8f * tanf(0.01f))) {
        fail_msg("type %d corner %d: peak acceleration %g", i, corner, (double)pk.a);
      }
    }
  }
}

/* Round corners: the blend at vertex 1 starts and ends on the sides, tan_m
 * from the vertex, tangent to them, and is symmetric about the bisector. */
static void rounded_corner_geometry(void **state)
{
  (void)state;
  const twip_traj_cfg_t c = feasible(TWIP_TRAJ_HEXAGON, TWIP_CORNER_ROUND);
  init(&c);
  const twip_ref_plan_t *pl = &traj.plan;
  const float R = c.hexagon_radius_m;
  const float h0 = 2.0f * PI_F / 3.0f, h1 = h0 + PI_F / 3.0f; /* side 0, side 1 headings */
  const float vx = R * cosf(PI_F / 3.0f), vy = R * sinf(PI_F / 3.0f); /* vertex 1 */
  assert_true(pl->tan_m > 0.0f && pl->tan_m < 0.5f * R);
  const float t_in = c.ref_start_s + pl->first.dur; /* the first blend begins */
  const float t_out = t_in + pl->yaw.dur;
  const twip_ref_t a = at(t_in), b = at(t_out), m = at(0.5f * (t_in + t_out));
  assert_float_equal(a.x_m, vx - pl->tan_m * cosf(h0), 2e-5);
  assert_float_equal(a.y_m, vy - pl->tan_m * sinf(h0), 2e-5);
  assert_float_equal(wrapf(a.delta_rad - h0), 0.0f, 1e-5);
  assert_float_equal(b.x_m, vx + pl->tan_m * cosf(h1), 2e-5);
  assert_float_equal(b.y_m, vy + pl->tan_m * sinf(h1), 2e-5);
  assert_float_equal(wrapf(b.delta_rad - h1), 0.0f, 1e-5);
  assert_true(a.w_radps == 0.0f && b.w_radps == 0.0f); /* tangent: no yaw rate at either end */
  /* the middle: on the bisector (the line from the centre through the vertex),
   * inside the corner, heading half way */
  const float ux = cosf(PI_F / 3.0f), uy = sinf(PI_F / 3.0f);
  assert_float_equal(m.x_m * uy - m.y_m * ux, 0.0f, 2e-5);
  const float dist = R - (m.x_m * ux + m.y_m * uy);
  assert_true(dist > 0.0f && dist < pl->tan_m);
  assert_float_equal(wrapf(m.delta_rad - (h0 + PI_F / 6.0f)), 0.0f, 1e-5);
  /* at the corner speed all along, the yaw rate peaking mid-blend */
  for (float t = t_in; t <= t_out; t += 0.01f) {
    assert_float_equal(at(t).v_mps, pl->vc_mps, 1e-6);
  }
  assert_float_equal(m.w_radps, pl->yaw.rp, 1e-4);
  /* every vertex alike: the blend at vertex 4 is vertex 1's turned by pi */
  const float t4 = t_in + 3.0f * pl->cyc_s + 0.3f * pl->yaw.dur;
  const twip_ref_t p1 = at(t_in + 0.3f * pl->yaw.dur), p4 = at(t4);
  assert_float_equal(p4.x_m, -p1.x_m, 1e-4);
  assert_float_equal(p4.y_m, -p1.y_m, 1e-4);
}

/* Stop and turn: the vehicle stops on vertex 1, turns 60 degrees in place,
 * then drives on from rest. */
static void stop_and_turn_dwell(void **state)
{
  (void)state;
  const twip_traj_cfg_t c = feasible(TWIP_TRAJ_HEXAGON, TWIP_CORNER_STOP_TURN);
  init(&c);
  const twip_ref_plan_t *pl = &traj.plan;
  const float R = c.hexagon_radius_m;
  const float h0 = 2.0f * PI_F / 3.0f;
  const float vx = R * cosf(PI_F / 3.0f), vy = R * sinf(PI_F / 3.0f);
  const float t_stop = c.ref_start_s + pl->side.dur;
  const twip_ref_t s = at(t_stop);
  assert_float_equal(s.x_m, vx, 2e-5);
  assert_float_equal(s.y_m, vy, 2e-5);
  assert_true(s.v_mps == 0.0f);
  float last = 0.0f;
  for (float tau = 0.0f; tau <= pl->yaw.dur; tau += 0.005f) {
    const twip_ref_t r = at(t_stop + tau);
    assert_true(r.x_m == s.x_m && r.y_m == s.y_m && r.v_mps == 0.0f && r.dv_mps2 == 0.0f);
    const float turned = wrapf(r.delta_rad - h0);
    assert_true(turned >= last - 1e-6f && r.w_radps >= 0.0f); /* one way, never back */
    last = turned;
  }
  const twip_ref_t e = at(t_stop + pl->yaw.dur);
  assert_float_equal(wrapf(e.delta_rad - h0), PI_F / 3.0f, 1e-5);
  assert_float_equal(e.w_radps, 0.0f, 1e-4);
  assert_float_equal(e.v_mps, 0.0f, 1e-4);
  assert_true(at(t_stop + pl->yaw.dur + 0.5f).v_mps > 0.0f); /* and on along side 1 */
  /* the wait at the start: the t = 0 point, at rest */
  for (float t = 0.0f; t <= c.ref_start_s; t += 0.05f) {
    const twip_ref_t r = at(t);
    assert_true(r.x_m == R && r.y_m == 0.0f && r.v_mps == 0.0f && r.w_radps == 0.0f);
  }
}

/* The run length (twip_traj_run_time) covers the laps of the shaped reference. */
static void run_length_covers_the_laps(void **state)
{
  (void)state;
  for (int corner = 0; corner < 2; corner++) {
    const twip_traj_cfg_t c = feasible(TWIP_TRAJ_HEXAGON, (twip_corner_t)corner);
    init(&c);
    twip_traj_run_t r;
    assert_int_equal(twip_traj_run_time(&traj, &r), TWIP_OK);
    float lap = 0.0f;
    assert_int_equal(twip_traj_period(&traj, &lap), TWIP_OK);
    assert_true(r.n_units == 2u && r.unit_s == lap);
    assert_true(lap == 6.0f * traj.plan.cyc_s && r.hold_s == traj.plan.lead_s);
    if (corner == (int)TWIP_CORNER_STOP_TURN) { /* stopping at every vertex: slower than raw */
      assert_true(lap > 6.0f * c.hexagon_radius_m / c.hexagon_speed_mps);
    } else { /* the blends cut the corners at the side's speed: shorter */
      assert_true(lap < 6.0f * c.hexagon_radius_m / c.hexagon_speed_mps);
    }
    /* two laps after the lead-in the reference is where the lead-in left it */
    const twip_ref_t a = at(r.hold_s), b = at(r.run_s);
    assert_float_equal(a.x_m, b.x_m, 1e-4);
    assert_float_equal(a.y_m, b.y_m, 1e-4);
    assert_float_equal(a.v_mps, b.v_mps, 1e-4);
  }
  twip_traj_cfg_t c = feasible(TWIP_TRAJ_TRIFOLIUM, TWIP_CORNER_ROUND);
  init(&c);
  twip_traj_run_t r;
  assert_int_equal(twip_traj_run_time(&traj, &r), TWIP_OK);
  assert_true(traj.plan.k < 1.0f && r.unit_s == traj.period_s);
  assert_float_equal(r.unit_s, traj.plan.raw_period_s / traj.plan.k, 1e-3);
  /* one raw period of the curve in the run: back to the start point */
  const twip_ref_t e = at(r.run_s);
  assert_float_equal(e.x_m, c.trifolium_rho_m, 1e-3);
  assert_float_equal(e.y_m, 0.0f, 1e-3);
  /* an open path: stopped on its last point (0.5 m/s x 10 s) by the final hold */
  c = feasible(TWIP_TRAJ_PATH, TWIP_CORNER_ROUND);
  make_path(4, 2.5f, false);
  init(&c);
  assert_int_equal(twip_traj_run_time(&traj, &r), TWIP_OK);
  const twip_ref_t f = at(r.run_s - TWIP_TRAJ_OPEN_HOLD_S);
  assert_float_equal(f.x_m, 5.0f, 1e-4);
  assert_true(f.v_mps == 0.0f);
  assert_true(at(r.run_s - TWIP_TRAJ_OPEN_HOLD_S - 0.1f).v_mps > 0.0f);
}

/* REF_MODE = 0 is the raw reference whatever the REF_* settings are. */
static void raw_mode_ignores_the_shaper(void **state)
{
  (void)state;
  for (int type = 0; type < 3; type++) {
    twip_traj_cfg_t c = twip_traj_cfg_default;
    c.type = (twip_traj_type_t)type;
    twip_traj_t plain;
    assert_int_equal(twip_traj_init(&plain, &c), TWIP_OK);
    c.hex_corner = (uint8_t)TWIP_CORNER_STOP_TURN;
    c.ref_vmax_mps = 0.1f;
    c.ref_amax_mps2 = 0.1f;
    c.ref_wmax_radps = 0.1f;
    c.ref_wdmax_radps2 = 0.1f;
    c.ref_lean_max_rad = 0.01f;
    c.ref_alat_max_mps2 = 0.1f;
    c.ref_start_s = 5.0f;
    init(&c);
    float p0 = 0.0f, p1 = 0.0f;
    assert_int_equal(twip_traj_period(&plain, &p0), TWIP_OK);
    assert_int_equal(twip_traj_period(&traj, &p1), TWIP_OK);
    assert_true(p0 == p1);
    for (float t = 0.0f; t < 60.0f; t += 0.37f) {
      twip_ref_t a, b;
      assert_int_equal(twip_traj_eval(&plain, t, &a), TWIP_OK);
      b = at(t);
      assert_memory_equal(&a, &b, sizeof a);
    }
  }
  /* the raw hexagon at its default: 0.5 m/s from t = 0 */
  twip_traj_cfg_t c = twip_traj_cfg_default;
  c.type = TWIP_TRAJ_HEXAGON;
  init(&c);
  assert_true(at(0.0f).v_mps == 0.5f);
}

static void refused_settings(void **state)
{
  (void)state;
  twip_traj_t keep;
  const twip_traj_cfg_t ok = feasible(TWIP_TRAJ_HEXAGON, TWIP_CORNER_ROUND);
  assert_int_equal(twip_traj_init(&keep, &ok), TWIP_OK);
  float *fields[7];
  twip_traj_cfg_t c = ok;
  fields[0] = &c.ref_vmax_mps;
  fields[1] = &c.ref_amax_mps2;
  fields[2] = &c.ref_wmax_radps;
  fields[3] = &c.ref_wdmax_radps2;
  fields[4] = &c.ref_lean_max_rad;
  fields[5] = &c.ref_alat_max_mps2;
  fields[6] = &c.ref_start_s;
  for (int i = 0; i < 7; i++) {
    c = ok;
    fields[0] = &c.ref_vmax_mps;
    fields[1] = &c.ref_amax_mps2;
    fields[2] = &c.ref_wmax_radps;
    fields[3] = &c.ref_wdmax_radps2;
    fields[4] = &c.ref_lean_max_rad;
    fields[5] = &c.ref_alat_max_mps2;
    fields[6] = &c.ref_start_s;
    *fields[i] = NAN;
    assert_int_equal(twip_traj_init(&keep, &c), TWIP_ERR_NAN);
    *fields[i] = -1.0f;
    assert_int_equal(twip_traj_init(&keep, &c), TWIP_ERR_RANGE);
    *fields[i] = 1000.0f;
    assert_int_equal(twip_traj_init(&keep, &c), TWIP_ERR_RANGE);
  }
  c = ok;
  c.ref_mode = 2u;
  assert_int_equal(twip_traj_init(&keep, &c), TWIP_ERR_RANGE);
  c = ok;
  c.hex_corner = 2u;
  assert_int_equal(twip_traj_init(&keep, &c), TWIP_ERR_RANGE);
  /* still the good one */
  assert_true(keep.initialised == 1 && keep.cfg.ref_mode == (uint8_t)TWIP_REF_FEASIBLE);
}

/* The firmware's default is the paper's raw reference; REF_MODE = 1 the feasible one. */
static void the_firmware_switches_with_ref_mode(void **state)
{
  (void)state;
  tt_new_fw();
  assert_int_equal(tt_set("TRAJ_TYPE", 2.0f), TWIP_OK);
  twip_traj_run_t r;
  assert_int_equal(twip_get_run_time(&tt_fw, &r), TWIP_OK);
  assert_true(tt_fw.cfg.traj.ref_mode == (uint8_t)TWIP_REF_RAW);
  assert_true(r.run_s == 48.0f);
  assert_int_equal(tt_set("REF_MODE", 1.0f), TWIP_OK);
  assert_int_equal(twip_get_run_time(&tt_fw, &r), TWIP_OK);
  assert_true(tt_fw.traj.cfg.ref_mode == (uint8_t)TWIP_REF_FEASIBLE);
  assert_true(r.run_s == 2.0f * tt_fw.traj.period_s + tt_fw.traj.plan.lead_s && r.run_s != 48.0f);
  assert_int_equal(tt_set("REF_MODE", 2.0f), TWIP_ERR_RANGE);
  assert_true(tt_fw.cfg.traj.ref_mode == (uint8_t)TWIP_REF_FEASIBLE); /* refused: unchanged */
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(limits_hold_on_every_shape),
    cmocka_unit_test(tight_limits_hold_too),
    cmocka_unit_test(rounded_corner_geometry),
    cmocka_unit_test(stop_and_turn_dwell),
    cmocka_unit_test(run_length_covers_the_laps),
    cmocka_unit_test(raw_mode_ignores_the_shaper),
    cmocka_unit_test(refused_settings),
    cmocka_unit_test(the_firmware_switches_with_ref_mode),
  };
  return cmocka_run_group_tests_name("reference", tests, NULL, NULL);
}
