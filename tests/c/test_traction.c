/* Traction control (firmware/include/twip/traction.h): a wheel spinning up
 * faster than the IMU says the body accelerates is detected, its torque is
 * ramped down to TC_GAIN_MIN and back up once it grips; a wheel that rolls
 * with the body (however hard it accelerates) is left alone, bit for bit;
 * TC_ENABLE = 0 passes every torque through; bad configurations refused. */
#include "twip_test.h"

/* the odometry's tracking loop at its defaults (its alpha, beta) */
static void loop_gains(float *alpha, float *beta)
{
  static twip_odometry_t odo;
  assert_int_equal(twip_odometry_init(&odo, &twip_odometry_cfg_default), TWIP_OK);
  *alpha = odo.loop_alpha;
  *beta = odo.loop_beta;
}

/* a body upright, accelerating at a [m/s^2]: the accelerometer's specific
 * force f = (a, 0, g) (traction.h) */
static void accel_of(float a, float f[3])
{
  f[0] = a;
  f[1] = 0.0f;
  f[2] = TT_G0;
}

static void rolling_wheels_are_left_alone(void **state)
{
  (void)state;
  float al, be;
  loop_gains(&al, &be);
  twip_traction_t tc;
  twip_traction_cfg_t on = twip_traction_cfg_default;
  on.enable = 1u;
  assert_int_equal(twip_traction_init(&tc, &on), TWIP_OK);
  const float dt = tc.cfg.dt_s, r = tc.cfg.wheel_radius_m;
  float v = 0.0f;
  for (int k = 0; k < 400; k++) {
    /* hard accelerations both ways (+-5 m/s^2, 0.5 s each): the wheels roll */
    const float a = (k / 100) % 2 == 0 ? 5.0f : -5.0f;
    v += a * dt;
    float f[3];
    accel_of(a, f);
    const float wr[2] = {v / r, v / r};
    float tau[2] = {0.3125f, -0.1875f};
    const int rc = twip_traction_update(&tc, f, 0.0f, 0.0f, 0.0f, 0.0f, wr, al, be, tau);
    assert_int_equal(rc, 0);
    assert_true(tau[0] == 0.3125f && tau[1] == -0.1875f); /* untouched, bit for bit */
  }
  assert_int_equal(tc.n_events, 0);
}

static void a_spinning_wheel_is_backed_off_then_recovers(void **state)
{
  (void)state;
  float al, be;
  loop_gains(&al, &be);
  twip_traction_t tc;
  twip_traction_cfg_t on = twip_traction_cfg_default;
  on.enable = 1u;
  assert_int_equal(twip_traction_init(&tc, &on), TWIP_OK);
  const twip_traction_cfg_t *c = &tc.cfg;
  const float dt = c->dt_s, r = c->wheel_radius_m;
  float f[3];
  accel_of(0.0f, f); /* the body does not accelerate ... */
  float spin = 0.0f;
  int first = -1;
  float g_min_seen = 1.0f;
  for (int k = 0; k < 60; k++) {
    /* ... while the left wheel spins up at 100 m/s^2 at its rim for 0.2 s */
    spin = k < 40 ? spin + 100.0f * dt : spin;
    const float wr[2] = {spin / r, 0.0f};
    float tau[2] = {0.5f, 0.5f};
    const int rc = twip_traction_update(&tc, f, 0.0f, 0.0f, 0.0f, 0.0f, wr, al, be, tau);
    if (rc == 1 && first < 0) {
      first = k;
    }
    assert_true(tau[1] == 0.5f);               /* the right wheel grips: untouched */
    assert_true(tau[0] <= 0.5f && tau[0] >= 0.5f * c->gain_min - 1e-6f);
    g_min_seen = fminf(g_min_seen, tc.gain[0]);
  }
  /* detected within 30 ms of the spin-up's start (0.5 m/s of slip at 100 m/s^2 is
   * 5 ms, plus the tracking loop's lag), once */
  assert_true(first >= 0 && first <= 6);
  assert_int_equal(tc.n_events, 1);
  assert_true(tc.slipping[0] == 1u);
  assert_float_equal(g_min_seen, c->gain_min, 1e-6f);
  /* the wheel grips again (spins with the ground): the gain ramps back to 1 in t_up */
  int back = -1;
  for (int k = 0; k < 200; k++) {
    const float wr[2] = {0.0f, 0.0f};
    float tau[2] = {0.5f, 0.5f};
    (void)twip_traction_update(&tc, f, 0.0f, 0.0f, 0.0f, 0.0f, wr, al, be, tau);
    if (back < 0 && tc.slipping[0] == 0u && tc.gain[0] == 1.0f) {
      back = k;
      assert_true(tau[0] == 0.5f);
    }
  }
  assert_true(back > 0 && (float)back * dt < 0.3f);
  assert_int_equal(tc.n_events, 1);
}

static void disabled_passes_through_and_bad_cfg_refused(void **state)
{
  (void)state;
  float al, be;
  loop_gains(&al, &be);
  twip_traction_cfg_t c = twip_traction_cfg_default;
  c.enable = 0u;
  twip_traction_t tc;
  assert_int_equal(twip_traction_init(&tc, &c), TWIP_OK);
  float f[3];
  accel_of(0.0f, f);
  const float wr[2] = {500.0f, -500.0f};   /* 20 m/s of slip each */
  float tau[2] = {0.7f, -0.7f};
  assert_int_equal(twip_traction_update(&tc, f, 0.0f, 0.0f, 0.0f, 0.0f, wr, al, be, tau), 0);
  assert_true(tau[0] == 0.7f && tau[1] == -0.7f && tc.n_events == 0u);
  const float nan_w[2] = {NAN, 0.0f};
  assert_int_equal(twip_traction_update(&tc, f, 0.0f, 0.0f, 0.0f, 0.0f, nan_w, al, be, tau),
                   TWIP_ERR_NAN);
  c = twip_traction_cfg_default;
  c.slip_off_mps = c.slip_on_mps;          /* no hysteresis */
  assert_int_equal(twip_traction_init(&tc, &c), TWIP_ERR_RANGE);
  c = twip_traction_cfg_default;
  c.gain_min = 1.0f;
  assert_int_equal(twip_traction_init(&tc, &c), TWIP_ERR_RANGE);
  assert_int_equal(twip_traction_init(NULL, &c), TWIP_ERR_NULL);
}

static void the_firmware_has_the_parameters_and_the_flag(void **state)
{
  (void)state;
  static twip_fw_t fw;
  twip_cfg_t cfg;
  twip_cfg_defaults(&cfg);
  assert_int_equal(twip_init(&fw, &cfg), TWIP_OK);
  float v = 0.0f;
  const int32_t en = twip_param_index("TC_ENABLE"), off = twip_param_index("TC_SLIP_OFF");
  const int32_t gm = twip_param_index("TC_GAIN_MIN");
  assert_true(en >= 0 && off >= 0 && gm >= 0);
  assert_int_equal(twip_param_read(&fw, (uint32_t)en, &v), TWIP_OK);
  assert_true(v == 0.0f);                  /* off by default (docs/firmware.md) */
  assert_int_equal(twip_param_write(&fw, (uint32_t)off, 9.0f), TWIP_ERR_RANGE);
  assert_int_equal(twip_param_write(&fw, (uint32_t)off, 0.6f), TWIP_ERR_RANGE); /* > ON */
  assert_int_equal(twip_param_write(&fw, (uint32_t)gm, 0.5f), TWIP_OK);
  assert_true(fw.tc.cfg.gain_min == 0.5f);
  assert_true(TWIP_FLAG_WHEEL_SLIP == (1u << 14));
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(rolling_wheels_are_left_alone),
    cmocka_unit_test(a_spinning_wheel_is_backed_off_then_recovers),
    cmocka_unit_test(disabled_passes_through_and_bad_cfg_refused),
    cmocka_unit_test(the_firmware_has_the_parameters_and_the_flag),
  };
  return cmocka_run_group_tests_name("traction", tests, NULL, NULL);
}
