/* The outer loops (firmware/include/twip/control.h, docs/model.md section 2.2 and section 2.3):
 * at the firmware's defaults B's backstepping term is active -- its v_d on a
 * known error state moves with lambda1 by the amount the law says, and differs
 * from D's -- and the term is scheduled on the reference's yaw rate and yaw
 * acceleration, not on the measured yaw rate or the w_d prefilter. */
#include "twip_test.h"

/* the firmware's controller configuration (twip_cfg_defaults: the system tuning) */
static twip_control_cfg_t system_ctrl(void)
{
  static twip_cfg_t cfg;
  twip_cfg_defaults(&cfg);
  return cfg.ctrl;
}

/* v_d of one track step from a freshly initialised controller */
static float v_d_of(const twip_control_cfg_t *c, const twip_state_t *est, const twip_ref_t *ref)
{
  static twip_control_t ctl;
  twip_control_out_t out;
  assert_int_equal(twip_control_init(&ctl, c), TWIP_OK);
  assert_int_equal(twip_control_step_track(&ctl, est, ref, &out), TWIP_OK);
  return out.v_d_mps;
}

/* On the paper circle's w_r = 0.5 rad/s, a 0.1 m lateral error with e_x = e_d = 0:
 * B's v_d is D's form minus lambda1 tanh(w_r) lambda2 e_y (docs/model.md section 2.3). */
static void lambda1_term_moves_v_d_at_the_defaults(void **state)
{
  (void)state;
  twip_control_cfg_t b = system_ctrl();
  assert_int_equal((int)b.outer, (int)TWIP_OUTER_B);
  /* the bound of docs/model.md section 2.3: lambda1 tanh(0.5) >= 0.2 */
  assert_true(b.lambda1 * tanhf(0.5f) >= 0.2f);
  twip_state_t est;
  memset(&est, 0, sizeof est);
  est.v_mps = 0.5f;
  est.w_radps = 0.5f;
  twip_ref_t ref;
  memset(&ref, 0, sizeof ref);
  ref.y_m = 0.1f;              /* e_y = 0.1 m, e_x = 0, e_d = 0 */
  ref.v_mps = 0.5f;
  ref.w_radps = 0.5f;
  const float with_l1 = v_d_of(&b, &est, &ref);
  twip_control_cfg_t b0 = b;
  b0.lambda1 = 0.0f;
  const float without = v_d_of(&b0, &est, &ref);
  const float expect = -b.lambda1 * tanhf(0.5f) * b.lambda2 * 0.1f;
  assert_float_equal(with_l1 - without, expect, 1e-6f);
  assert_true(with_l1 - without < -0.005f); /* at least 5 mm/s */
  /* with lambda1 = 0 and no w e_y term B is v_r cos e_d + lambda2 e_x: here v_r */
  assert_float_equal(without, 0.5f, 1e-6f);
  /* D at its own defaults does not see e_y in v_d at all */
  twip_control_cfg_t d = b;
  d.outer = TWIP_OUTER_D;
  assert_float_equal(v_d_of(&d, &est, &ref), 0.5f, 1e-6f);
  assert_true(fabsf(with_l1 - 0.5f) > 0.005f);
}

/* The yaw-acceleration term -lambda1 (1 - tanh^2 w_r) dw_r e_y uses the
 * reference's own dw_r. */
static void lambda1_term_uses_the_reference_yaw_acceleration(void **state)
{
  (void)state;
  twip_control_cfg_t b = system_ctrl();
  twip_state_t est;
  memset(&est, 0, sizeof est);
  twip_ref_t ref;
  memset(&ref, 0, sizeof ref);
  ref.y_m = 0.1f;
  ref.v_mps = 0.5f;
  ref.w_radps = 0.5f;
  const float a = v_d_of(&b, &est, &ref);
  ref.dw_radps2 = 2.0f;
  const float with_dw = v_d_of(&b, &est, &ref);
  const float th = tanhf(0.5f);
  assert_float_equal(with_dw - a, -b.lambda1 * (1.0f - th * th) * 2.0f * 0.1f, 1e-6f);
}

/* The measured yaw rate and the w_d prefilter's derivative state do not enter
 * B's v_d: two controllers whose second tick sees a measured w 2 rad/s apart,
 * after a w_d step that moved the prefilter derivative, give the same v_d. */
static void measured_yaw_rate_and_prefilter_do_not_enter_v_d(void **state)
{
  (void)state;
  twip_control_cfg_t b = system_ctrl();
  twip_ref_t rest;
  memset(&rest, 0, sizeof rest);
  twip_ref_t ref = rest;
  ref.x_m = 0.3f;
  ref.y_m = 0.15f;
  ref.delta_rad = 0.5f;
  ref.v_mps = 0.5f;
  ref.w_radps = 0.5f;
  ref.dw_radps2 = -0.4f;
  float v[2];
  for (int i = 0; i < 2; i++) {
    static twip_control_t ctl;
    twip_control_out_t out;
    twip_state_t est;
    memset(&est, 0, sizeof est);
    assert_int_equal(twip_control_init(&ctl, &b), TWIP_OK);
    assert_int_equal(twip_control_step_track(&ctl, &est, &rest, &out), TWIP_OK);
    est.w_radps = i == 0 ? -1.0f : 1.0f;
    assert_int_equal(twip_control_step_track(&ctl, &est, &ref, &out), TWIP_OK);
    assert_true(fabsf(out.dw_d_radps2) > 10.0f); /* the prefilter derivative moved */
    v[i] = out.v_d_mps;
  }
  assert_true(v[0] == v[1]);
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(lambda1_term_moves_v_d_at_the_defaults),
    cmocka_unit_test(lambda1_term_uses_the_reference_yaw_acceleration),
    cmocka_unit_test(measured_yaw_rate_and_prefilter_do_not_enter_v_d),
  };
  return cmocka_run_group_tests_name("control", tests, NULL, NULL);
}
