/* The complementary filter (attitude.c): the first sample sets the tilt from
 * the accelerometer, a static tilt converges as 1 - K^n, the gyro integrates
 * with the right sign, NaN and out-of-range input is refused unchanged. */
#include "twip_test.h"

static twip_attitude_t att;

static twip_imu_sample_t sample(float theta, float gyro_y)
{
  twip_imu_sample_t s;
  memset(&s, 0, sizeof s);
  s.accel_mps2[0] = -TT_G0 * sinf(theta);
  s.accel_mps2[2] = TT_G0 * cosf(theta);
  s.gyro_radps[1] = gyro_y;
  s.temp_degc = 25.0f;
  return s;
}

static void init_from_accel_and_converge(void **state)
{
  (void)state;
  twip_attitude_cfg_t cfg = twip_attitude_cfg_default;
  cfg.mount_height_m = 0.0f; /* a still IMU: no mount compensation terms */
  assert_int_equal(twip_attitude_init(&att, &cfg), TWIP_OK);
  twip_imu_sample_t s = sample(0.2f, 0.0f);
  assert_int_equal(twip_attitude_update(&att, &s, 0.0f), TWIP_OK);
  assert_true(att.initialised);
  assert_float_equal(twip_attitude_theta_rad(&att), 0.2f, 1e-5); /* first update: accel alone */

  /* a step from 0 to 0.2 rad converges as 1 - K^n, K = tau/(tau + dt) */
  assert_int_equal(twip_attitude_reset(&att), TWIP_OK);
  s = sample(0.0f, 0.0f);
  assert_int_equal(twip_attitude_update(&att, &s, 0.0f), TWIP_OK);
  s = sample(0.2f, 0.0f);
  const float k = cfg.tau_s / (cfg.tau_s + cfg.dt_s);
  const uint32_t n_tau = (uint32_t)(cfg.tau_s / cfg.dt_s);
  for (uint32_t n = 1; n <= 5u * n_tau; n++) {
    assert_int_equal(twip_attitude_update(&att, &s, 0.0f), TWIP_OK);
    if (n == 1u) {
      assert_true(twip_attitude_theta_rad(&att) < 0.02f); /* filtered, not jumped */
    }
    if (n == n_tau) {
      assert_float_equal(twip_attitude_theta_rad(&att), 0.2f * (1.0f - powf(k, (float)n)), 1e-4);
    }
  }
  assert_float_equal(twip_attitude_theta_rad(&att), 0.2f, 0.2f * 0.01f);
  assert_int_equal(twip_attitude_n_gated(&att), 0u);
}

static void gyro_integration_sign(void **state)
{
  (void)state;
  for (int sign = -1; sign <= 1; sign += 2) {
    assert_int_equal(twip_attitude_init(&att, &twip_attitude_cfg_default), TWIP_OK);
    twip_imu_sample_t s = sample(0.0f, 0.0f);
    assert_int_equal(twip_attitude_update(&att, &s, 0.0f), TWIP_OK);
    const float rate = 0.5f * (float)sign; /* pitching forward (+) or back (-) */
    s = sample(0.0f, rate);
    for (int n = 0; n < 20; n++) {
      assert_int_equal(twip_attitude_update(&att, &s, 0.0f), TWIP_OK);
    }
    assert_float_equal(twip_attitude_theta_rate_radps(&att), rate, 1e-6);
    /* 0.1 s at 0.5 rad/s, less what the accelerometer (still at 0) pulls back */
    const float th = twip_attitude_theta_rad(&att) * (float)sign;
    assert_true(th > 0.03f && th < 0.05f);
  }
}

static void bad_input_changes_nothing(void **state)
{
  (void)state;
  static twip_attitude_t zero;
  assert_int_equal(twip_attitude_update(&zero, NULL, 0.0f), TWIP_ERR_NULL);
  twip_imu_sample_t s = sample(0.1f, 0.0f);
  assert_int_equal(twip_attitude_update(&zero, &s, 0.0f), TWIP_ERR_STATE); /* never initialised */
  assert_int_equal(twip_attitude_init(&att, &twip_attitude_cfg_default), TWIP_OK);
  assert_int_equal(twip_attitude_update(&att, &s, 0.0f), TWIP_OK);
  const twip_attitude_t before = att;
  twip_imu_sample_t bad = s;
  bad.accel_mps2[2] = NAN;
  assert_int_equal(twip_attitude_update(&att, &bad, 0.0f), TWIP_ERR_NAN);
  bad = s;
  bad.gyro_radps[1] = INFINITY;
  assert_int_equal(twip_attitude_update(&att, &bad, 0.0f), TWIP_ERR_NAN);
  assert_int_equal(twip_attitude_update(&att, &s, NAN), TWIP_ERR_NAN);
  assert_int_equal(twip_attitude_update(&att, &s, 200.0f), TWIP_ERR_RANGE);
  assert_memory_equal(&att, &before, sizeof att);
  const float nan_bias[3] = {0.0f, NAN, 0.0f};
  assert_int_equal(twip_attitude_set_gyro_bias(&att, nan_bias), TWIP_ERR_NAN);
  const float big_bias[3] = {0.0f, 2.0f, 0.0f};
  assert_int_equal(twip_attitude_set_gyro_bias(&att, big_bias), TWIP_ERR_RANGE);
  assert_memory_equal(&att, &before, sizeof att);
  twip_attitude_cfg_t cfg = twip_attitude_cfg_default;
  cfg.tau_s = NAN;
  assert_int_equal(twip_attitude_init(&att, &cfg), TWIP_ERR_NAN);
}

/* A still body at tilt theta, yawing at w, seen by a sensor pitched by alpha
 * about body y (the mount's misalignment, or what an x zero-g offset looks
 * like): accel and gyro rotated by +alpha, the specific force with a forward
 * axle acceleration a (IMU on the axle: h = 0). */
static twip_imu_sample_t pitched_sample(float theta, float alpha, float a, float w)
{
  twip_imu_sample_t s;
  memset(&s, 0, sizeof s);
  const float fx = a * cosf(theta) - TT_G0 * sinf(theta); /* body axes */
  const float fz = a * sinf(theta) + TT_G0 * cosf(theta);
  const float gx = -w * sinf(theta);
  const float gz = w * cosf(theta);
  const float c = cosf(alpha);
  const float sn = sinf(alpha);
  s.accel_mps2[0] = fx * c - fz * sn; /* sensor axes: body rotated by +alpha about y */
  s.accel_mps2[2] = fz * c + fx * sn;
  s.gyro_radps[0] = gx * c - gz * sn;
  s.gyro_radps[2] = gz * c + gx * sn;
  s.temp_degc = 25.0f;
  return s;
}

static float settle(twip_attitude_t *ctx, const twip_imu_sample_t *s, float a, int n)
{
  for (int k = 0; k < n; k++) {
    assert_int_equal(twip_attitude_update(ctx, s, a), TWIP_OK);
  }
  return twip_attitude_theta_rad(ctx);
}

/* The level trim: a sensor pitched by 1 deg reads every tilt 1 deg high; the
 * trim measured on a level stand (or on a stand of known tilt) takes it out,
 * also with a forward acceleration being compensated (the trim rotates the
 * sample into body axes before the compensation) and with a yaw rate (the gyro
 * rotated too: projected with the body's tilt, not the sensor's). */
static void level_trim_removes_a_pitched_mount(void **state)
{
  (void)state;
  const float alpha = 0.01745f; /* 1 deg */
  twip_attitude_cfg_t cfg = twip_attitude_cfg_default;
  cfg.mount_height_m = 0.0f;
  cfg.accel_gate = 1.0f;

  /* untrimmed: the tilt reads theta + alpha */
  assert_int_equal(twip_attitude_init(&att, &cfg), TWIP_OK);
  twip_imu_sample_t s = pitched_sample(0.05f, alpha, 0.0f, 0.0f);
  assert_float_equal(settle(&att, &s, 0.0f, 10), 0.05f + alpha, 2e-5f);

  /* the level calibration: the mean f on a level stand, and on a 0.2 rad stand */
  float trim = 0.0f;
  twip_imu_sample_t lvl = pitched_sample(0.0f, alpha, 0.0f, 0.0f);
  assert_int_equal(twip_attitude_level_trim(lvl.accel_mps2, 0.0f, &trim), TWIP_OK);
  assert_float_equal(trim, alpha, 1e-6f);
  twip_imu_sample_t tilted = pitched_sample(0.2f, alpha, 0.0f, 0.0f);
  float trim2 = 0.0f;
  assert_int_equal(twip_attitude_level_trim(tilted.accel_mps2, 0.2f, &trim2), TWIP_OK);
  assert_float_equal(trim2, alpha, 1e-6f);

  cfg.trim_y_rad = trim;
  const float a = 2.0f; /* m/s^2, passed in as the odometry's dv */
  const float w = 1.5f; /* rad/s of yaw */
  for (int pass = 0; pass < 2; pass++) {
    assert_int_equal(twip_attitude_init(&att, &cfg), TWIP_OK);
    if (pass == 1) { /* the same trim set at run time */
      cfg.trim_y_rad = 0.0f;
      assert_int_equal(twip_attitude_init(&att, &cfg), TWIP_OK);
      assert_int_equal(twip_attitude_set_trim(&att, trim), TWIP_OK);
    }
    s = pitched_sample(0.05f, alpha, a, w);
    assert_float_equal(settle(&att, &s, a, 10), 0.05f, 2e-5f);
    assert_float_equal(twip_attitude_yaw_rate_radps(&att), w, 1e-4f);
    /* the body-axes specific force the traction control gets */
    assert_float_equal(att.accel_body_mps2[0], a * cosf(0.05f) - TT_G0 * sinf(0.05f), 1e-4f);
  }
}

/* A constant error c on the gyro's pitch rate (the yaw rate a misaligned or
 * cross-axis sensitive gyro puts on y, a drifted bias) holds the complementary
 * filter c tau off the true tilt; the integral path (bias_tau_s) estimates c
 * and takes the error out. */
static void rate_bias_estimate_removes_the_c_tau_error(void **state)
{
  (void)state;
  const float c = 0.005f; /* rad/s: 0.5 rad/s of yaw through 0.6 deg of roll misalignment */
  twip_attitude_cfg_t cfg = twip_attitude_cfg_default;
  cfg.mount_height_m = 0.0f;
  cfg.tau_s = 1.2f; /* the system's ATT_TAU_S */
  twip_imu_sample_t s = sample(0.0f, c);
  const int n60 = (int)(60.0f / cfg.dt_s);

  assert_int_equal(twip_attitude_init(&att, &cfg), TWIP_OK);
  const float off = settle(&att, &s, 0.0f, n60);
  assert_float_equal(off, c * (cfg.tau_s + 0.5f * cfg.dt_s), 2e-4f); /* 6 mrad, 0.34 deg */
  assert_float_equal(att.rate_bias_radps, 0.0f, 0.0f);

  cfg.bias_tau_s = 5.0f;
  assert_int_equal(twip_attitude_init(&att, &cfg), TWIP_OK);
  const float on = settle(&att, &s, 0.0f, n60);
  assert_true(fabsf(on) < 1e-4f);                       /* < 0.006 deg after 60 s */
  assert_float_equal(att.rate_bias_radps, c, 2e-5f);
  assert_float_equal(twip_attitude_theta_rate_radps(&att), 0.0f, 2e-5f);

  /* a gated accelerometer (a shove: |f| far from g) leaves the estimate alone */
  const float b = att.rate_bias_radps;
  twip_imu_sample_t shove = s;
  shove.accel_mps2[0] += 10.0f;
  assert_int_equal(twip_attitude_update(&att, &shove, 0.0f), TWIP_OK);
  assert_false(att.accel_used);
  assert_float_equal(att.rate_bias_radps, b, 0.0f);

  /* a reset forgets it (the gyro calibration that resets the filter measured
   * the bias afresh); the estimate is clamped to 0.05 rad/s */
  assert_int_equal(twip_attitude_reset(&att), TWIP_OK);
  assert_float_equal(att.rate_bias_radps, 0.0f, 0.0f);
  s = sample(0.0f, 0.5f);
  settle(&att, &s, 0.0f, n60);
  assert_float_equal(att.rate_bias_radps, 0.05f, 1e-6f);
}

static void trim_and_bias_bad_input(void **state)
{
  (void)state;
  assert_int_equal(twip_attitude_init(&att, &twip_attitude_cfg_default), TWIP_OK);
  const twip_attitude_t before = att;
  assert_int_equal(twip_attitude_set_trim(NULL, 0.0f), TWIP_ERR_NULL);
  assert_int_equal(twip_attitude_set_trim(&att, NAN), TWIP_ERR_NAN);
  assert_int_equal(twip_attitude_set_trim(&att, 0.2f), TWIP_ERR_RANGE);
  assert_memory_equal(&att, &before, sizeof att);
  float trim = 7.0f;
  const float up[3] = {0.0f, 0.0f, TT_G0};
  const float down[3] = {0.0f, 0.0f, -TT_G0};
  const float steep[3] = {-TT_G0 * 0.5f, 0.0f, TT_G0 * 0.866f}; /* 30 deg: not a level stand */
  const float nan3[3] = {NAN, 0.0f, TT_G0};
  assert_int_equal(twip_attitude_level_trim(NULL, 0.0f, &trim), TWIP_ERR_NULL);
  assert_int_equal(twip_attitude_level_trim(up, 0.0f, NULL), TWIP_ERR_NULL);
  assert_int_equal(twip_attitude_level_trim(nan3, 0.0f, &trim), TWIP_ERR_NAN);
  assert_int_equal(twip_attitude_level_trim(up, NAN, &trim), TWIP_ERR_NAN);
  assert_int_equal(twip_attitude_level_trim(down, 0.0f, &trim), TWIP_ERR_RANGE);
  assert_int_equal(twip_attitude_level_trim(steep, 0.0f, &trim), TWIP_ERR_RANGE);
  assert_float_equal(trim, 7.0f, 0.0f);
  twip_attitude_cfg_t cfg = twip_attitude_cfg_default;
  cfg.trim_y_rad = -0.2f;
  assert_int_equal(twip_attitude_init(&att, &cfg), TWIP_ERR_RANGE);
  cfg = twip_attitude_cfg_default;
  cfg.bias_tau_s = 0.5f; /* 0 (off) or >= 1 s */
  assert_int_equal(twip_attitude_init(&att, &cfg), TWIP_ERR_RANGE);
  cfg.bias_tau_s = NAN;
  assert_int_equal(twip_attitude_init(&att, &cfg), TWIP_ERR_NAN);
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(init_from_accel_and_converge),
    cmocka_unit_test(gyro_integration_sign),
    cmocka_unit_test(bad_input_changes_nothing),
    cmocka_unit_test(level_trim_removes_a_pitched_mount),
    cmocka_unit_test(rate_bias_estimate_removes_the_c_tau_error),
    cmocka_unit_test(trim_and_bias_bad_input),
  };
  return cmocka_run_group_tests_name("attitude", tests, NULL, NULL);
}
