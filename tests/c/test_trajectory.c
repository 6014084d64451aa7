/* The default run length of a trajectory (twip_traj_run_time, twip_get_run_time;
 * docs/model.md section 3.6): circle 30 s, trifolium one period, hexagon two
 * laps, a path one lap (closed) or itself plus the final hold (open); its
 * parts; NULL, uninitialised and corrupted trajectories refused. */
#include "twip_test.h"

static twip_traj_t traj;
static twip_path_t path;

static twip_traj_run_t run_of(const twip_traj_cfg_t *cfg)
{
  twip_traj_run_t r;
  assert_int_equal(twip_traj_init(&traj, cfg), TWIP_OK);
  assert_int_equal(twip_traj_run_time(&traj, &r), TWIP_OK);
  return r;
}

static float period_of(const twip_traj_t *t)
{
  float p = NAN;
  assert_int_equal(twip_traj_period(t, &p), TWIP_OK);
  return p;
}

static void builtins_at_their_defaults(void **state)
{
  (void)state;
  twip_traj_cfg_t c = twip_traj_cfg_default;
  c.type = TWIP_TRAJ_CIRCLE;
  twip_traj_run_t r = run_of(&c);
  assert_int_equal(r.n_units, 1);
  assert_true(r.unit_s == 30.0f && r.hold_s == 0.0f && r.run_s == 30.0f);

  c.type = TWIP_TRAJ_TRIFOLIUM;
  r = run_of(&c);
  assert_int_equal(r.n_units, 1);
  assert_true(r.unit_s == period_of(&traj)); /* one period pi / c */
  assert_true(r.run_s == r.unit_s && r.hold_s == 0.0f);
  assert_float_equal(r.run_s, 62.831853f, 1e-4);

  c.type = TWIP_TRAJ_HEXAGON;
  r = run_of(&c);
  assert_int_equal(r.n_units, 2); /* two laps of 6 R / v = 24 s */
  assert_true(r.unit_s == 24.0f && r.hold_s == 0.0f && r.run_s == 48.0f);
}

static void follows_the_trajectory_parameters(void **state)
{
  (void)state;
  twip_traj_cfg_t c = twip_traj_cfg_default;
  c.type = TWIP_TRAJ_HEXAGON;
  c.hexagon_speed_mps = 1.0f;
  twip_traj_run_t r = run_of(&c);
  assert_true(r.run_s == 24.0f && r.unit_s == 12.0f);
  c.hexagon_radius_m = 3.0f;
  r = run_of(&c);
  assert_true(r.run_s == 36.0f);

  c.type = TWIP_TRAJ_TRIFOLIUM;
  c.trifolium_c_radps = 0.1f;
  r = run_of(&c);
  assert_true(r.run_s == period_of(&traj));
  assert_float_equal(r.run_s, 31.415927f, 1e-4);

  /* the circle's length is the experiment's, not a number of laps */
  c.type = TWIP_TRAJ_CIRCLE;
  c.circle_radius_m = 2.0f;
  c.circle_speed_mps = 0.25f;
  r = run_of(&c);
  assert_true(r.run_s == 30.0f);
}

/* A path of n quarter-circle (closed) or straight (open) cubic Hermite
 * segments of h seconds: exact C0/C1 joints, speed about 0.5 m/s. */
static void make_path(uint32_t n, float h, bool closed)
{
  memset(&path, 0, sizeof path);
  path.n_seg = n;
  path.seg_s = h;
  path.closed = closed ? 1u : 0u;
  for (uint32_t k = 0; k < n; k++) {
    float p0[2], p1[2], v0[2], v1[2];
    if (closed) { /* a circle of radius R through n knots */
      const float two_pi = 6.28318531f, R = 0.5f * h * (float)n / two_pi;
      const float a0 = two_pi * (float)k / (float)n, a1 = two_pi * (float)(k + 1u) / (float)n;
      const float w = two_pi / ((float)n * h);
      p0[0] = R * cosf(a0); p0[1] = R * sinf(a0);
      p1[0] = R * cosf(a1); p1[1] = R * sinf(a1);
      v0[0] = -R * w * sinf(a0); v0[1] = R * w * cosf(a0);
      v1[0] = -R * w * sinf(a1); v1[1] = R * w * cosf(a1);
    } else {      /* a straight line along x at 0.5 m/s */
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

static void paths_one_lap_or_path_plus_hold(void **state)
{
  (void)state;
  twip_traj_cfg_t c = twip_traj_cfg_default;
  c.type = TWIP_TRAJ_PATH;
  twip_traj_run_t r;

  make_path(4, 2.5f, false);
  assert_int_equal(twip_traj_init_path(&traj, &c, &path), TWIP_OK);
  assert_int_equal(twip_traj_run_time(&traj, &r), TWIP_OK);
  assert_int_equal(r.n_units, 4);
  assert_true(r.unit_s == 2.5f);
  assert_true(r.hold_s == TWIP_TRAJ_OPEN_HOLD_S && r.hold_s == 5.0f);
  assert_true(r.run_s == 15.0f);

  make_path(8, 1.5f, true);
  assert_int_equal(twip_traj_init_path(&traj, &c, &path), TWIP_OK);
  assert_int_equal(twip_traj_run_time(&traj, &r), TWIP_OK);
  assert_int_equal(r.n_units, 8);
  assert_true(r.unit_s == 1.5f && r.hold_s == 0.0f && r.run_s == 12.0f);
  assert_true(r.run_s == period_of(&traj));

  /* parts that a host multiplies exactly: 6 segments of float32(40/6) s */
  const float h = 40.0f / 6.0f;
  make_path(6, h, true);
  assert_int_equal(twip_traj_init_path(&traj, &c, &path), TWIP_OK);
  assert_int_equal(twip_traj_run_time(&traj, &r), TWIP_OK);
  assert_int_equal(r.n_units, 6);
  assert_true(r.unit_s == h);
  assert_true(r.run_s == 6.0f * h);
}

static void the_firmware_reports_its_configured_trajectory(void **state)
{
  (void)state;
  tt_new_fw();
  twip_traj_run_t r;
  assert_int_equal(twip_get_run_time(&tt_fw, &r), TWIP_OK); /* the default: the circle */
  assert_true(r.run_s == 30.0f);
  assert_int_equal(tt_set("TRAJ_TYPE", 2.0f), TWIP_OK);
  assert_int_equal(twip_get_run_time(&tt_fw, &r), TWIP_OK);
  assert_true(r.run_s == 48.0f);
  assert_int_equal(tt_set("TRAJ_HEX_V", 0.25f), TWIP_OK);
  assert_int_equal(twip_get_run_time(&tt_fw, &r), TWIP_OK);
  assert_true(r.run_s == 96.0f);
  make_path(4, 2.5f, false);
  assert_int_equal(twip_path_load(&tt_fw, &path), TWIP_OK);
  assert_int_equal(tt_set("TRAJ_TYPE", 3.0f), TWIP_OK);
  assert_int_equal(twip_get_run_time(&tt_fw, &r), TWIP_OK);
  assert_true(r.run_s == 15.0f && r.n_units == 4u);
  assert_int_equal(twip_get_run_time(NULL, &r), TWIP_ERR_NULL);
  assert_int_equal(twip_get_run_time(&tt_fw, NULL), TWIP_ERR_NULL);
}

static void refusals_leave_the_output_alone(void **state)
{
  (void)state;
  const twip_traj_run_t sentinel = {.run_s = -1.0f, .n_units = 77u, .unit_s = -2.0f, .hold_s = -3.0f};
  twip_traj_run_t r = sentinel;
  assert_int_equal(twip_traj_run_time(NULL, &r), TWIP_ERR_NULL);
  assert_memory_equal(&r, &sentinel, sizeof r);

  twip_traj_t blank;
  memset(&blank, 0, sizeof blank); /* never initialised */
  assert_int_equal(twip_traj_run_time(&blank, &r), TWIP_ERR_STATE);
  assert_memory_equal(&r, &sentinel, sizeof r);

  assert_int_equal(twip_traj_init(&traj, &twip_traj_cfg_default), TWIP_OK);
  assert_int_equal(twip_traj_run_time(&traj, NULL), TWIP_ERR_NULL);

  twip_traj_t bad = traj; /* a corrupted type */
  bad.cfg.type = (twip_traj_type_t)9;
  assert_int_equal(twip_traj_run_time(&bad, &r), TWIP_ERR_INVALID);
  assert_memory_equal(&r, &sentinel, sizeof r);

  twip_traj_cfg_t c = twip_traj_cfg_default; /* a path trajectory that lost its path */
  c.type = TWIP_TRAJ_PATH;
  make_path(4, 2.5f, false);
  assert_int_equal(twip_traj_init_path(&traj, &c, &path), TWIP_OK);
  bad = traj;
  bad.path = NULL;
  assert_int_equal(twip_traj_run_time(&bad, &r), TWIP_ERR_STATE);
  assert_memory_equal(&r, &sentinel, sizeof r);
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(builtins_at_their_defaults),
    cmocka_unit_test(follows_the_trajectory_parameters),
    cmocka_unit_test(paths_one_lap_or_path_plus_hold),
    cmocka_unit_test(the_firmware_reports_its_configured_trajectory),
    cmocka_unit_test(refusals_leave_the_output_alone),
  };
  return cmocka_run_group_tests_name("trajectory", tests, NULL, NULL);
}
