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

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(init_from_accel_and_converge),
    cmocka_unit_test(gyro_integration_sign),
    cmocka_unit_test(bad_input_changes_nothing),
  };
  return cmocka_run_group_tests_name("attitude", tests, NULL, NULL);
}
