/* The mode machine of twip.c: IDLE -> BALANCE -> TRACK, arming refusals, the
 * tip-over cut-off latch and the IMU-failure disarm (the GCS-heartbeat
 * failsafe needs the link: test_link.c). */
#include "twip_test.h"

static void arming_refusals(void **state)
{
  (void)state;
  tt_new_fw();
  assert_int_equal(twip_arm_check(&tt_fw), TWIP_REASON_ATTITUDE_NOT_READY);
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_ERR_STATE);
  assert_false(twip_get_armed(&tt_fw));
  assert_int_equal(twip_mode_check(&tt_fw, TWIP_MODE_BALANCE), TWIP_REASON_NOT_ARMED);
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_BALANCE), TWIP_ERR_STATE);
  (void)tt_feed(0.6f, 200u, 1u); /* beyond ARM_MAX_TILT */
  assert_true(0.6f > tt_param("SAFE_ARM_TILT"));
  assert_int_equal(twip_arm_check(&tt_fw), TWIP_REASON_TILT_TOO_LARGE);
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_ERR_STATE);
  assert_false(twip_get_armed(&tt_fw));
  (void)tt_feed(0.0f, 400u, 1u);
  assert_int_equal(twip_arm_check(&tt_fw), TWIP_REASON_NONE);
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_OK);
  assert_true(twip_get_armed(&tt_fw));
  assert_int_equal(twip_get_mode(&tt_fw), TWIP_MODE_IDLE); /* arming alone does not move */
}

static void idle_balance_track(void **state)
{
  (void)state;
  tt_new_fw();
  twip_outputs_t out = tt_feed(0.0f, 300u, 1u);
  assert_int_equal(out.mode, TWIP_MODE_IDLE);
  assert_float_equal(out.tau_left_nm, 0.0f, 0.0);
  assert_true((out.flags & TWIP_FLAG_POS_VALID) != 0u);
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_OK);
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_BALANCE), TWIP_OK);
  assert_int_equal(twip_get_mode(&tt_fw), TWIP_MODE_BALANCE);
  out = tt_feed(0.1f, 1u, 1u); /* leaning forward: drive forward */
  assert_true(out.tau_left_nm > 0.0f && out.tau_right_nm > 0.0f);
  assert_true((out.flags & TWIP_FLAG_ARMED) != 0u);
  assert_int_equal(twip_set_mode(&tt_fw, 7u), TWIP_ERR_RANGE);
  assert_int_equal(twip_mode_check(&tt_fw, 7u), TWIP_REASON_BAD_PARAM);
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_TRACK), TWIP_OK);
  out = tt_feed(0.0f, 1u, 1u);
  assert_int_equal(out.mode, TWIP_MODE_TRACK);
  assert_float_equal(tt_fw.traj_t_s, 0.0f, 0.0); /* the trajectory clock starts on entry */
  (void)tt_feed(0.0f, 10u, 1u);
  assert_float_equal(tt_fw.traj_t_s, 10.0f / tt_fw.cfg.rate_hz, 1e-6);
  assert_int_equal(twip_arm(&tt_fw, false), TWIP_OK);
  assert_int_equal(twip_get_mode(&tt_fw), TWIP_MODE_IDLE);
  assert_false(twip_get_armed(&tt_fw));
  out = tt_feed(0.0f, 1u, 1u);
  assert_float_equal(out.tau_left_nm, 0.0f, 0.0);
}

static void track_needs_a_position(void **state)
{
  (void)state;
  tt_new_fw();
  tt_no_uwb = true;
  (void)tt_feed(0.0f, 300u, 1u);
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_OK);
  assert_int_equal(twip_mode_check(&tt_fw, TWIP_MODE_TRACK), TWIP_REASON_NO_POSITION);
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_TRACK), TWIP_ERR_STATE);
  assert_int_equal(twip_get_mode(&tt_fw), TWIP_MODE_IDLE);
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_BALANCE), TWIP_OK); /* balancing does not */
}

static void tip_over_latches(void **state)
{
  (void)state;
  tt_new_fw();
  (void)tt_feed(0.0f, 200u, 1u);
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_OK);
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_BALANCE), TWIP_OK);
  const float tip = tt_param("SAFE_TIP_RAD");
  twip_outputs_t out = tt_feed(tip + 0.3f, 400u, 1u);
  assert_int_equal(out.mode, TWIP_MODE_IDLE);
  assert_float_equal(out.tau_left_nm, 0.0f, 0.0);
  assert_float_equal(out.tau_right_nm, 0.0f, 0.0);
  assert_true((out.flags & TWIP_FLAG_TIP_LATCHED) != 0u);
  assert_false(twip_get_armed(&tt_fw));
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_BALANCE), TWIP_ERR_STATE);
  out = tt_feed(0.0f, 600u, 1u); /* upright again: still latched */
  assert_true((out.flags & TWIP_FLAG_TIP_LATCHED) != 0u);
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_OK); /* only a deliberate re-arm clears it */
  out = tt_feed(0.0f, 1u, 1u);
  assert_true((out.flags & TWIP_FLAG_TIP_LATCHED) == 0u);
}

static void imu_failures_disarm(void **state)
{
  (void)state;
  tt_new_fw();
  (void)tt_feed(0.0f, 200u, 1u);
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_OK);
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_BALANCE), TWIP_OK);
  const uint32_t n = (uint32_t)tt_param("SAFE_IMU_FAULT_N");
  twip_outputs_t out = tt_feed(0.0f, n, 0u);
  assert_true((out.flags & TWIP_FLAG_IMU_FAULT) != 0u);
  assert_true(twip_get_armed(&tt_fw)); /* tolerated up to n */
  out = tt_feed(0.0f, 1u, 0u);
  assert_false(twip_get_armed(&tt_fw));
  assert_int_equal(out.mode, TWIP_MODE_IDLE);
  assert_true((out.flags & TWIP_FLAG_IMU_FAILSAFE) != 0u);
}

/* A repeated tick is one period of the firmware's own clock (tick.h), not a
 * refused step: refusing it gave zero torque while armed (issue 16). */
static void repeated_tick_is_a_period(void **state)
{
  (void)state;
  tt_new_fw();
  (void)tt_feed(0.0f, 5u, 1u);
  tt_k--; /* the same tick again */
  const twip_outputs_t out = tt_feed(0.0f, 1u, 1u);
  assert_int_equal(out.status, TWIP_OK);
  assert_true((out.flags & TWIP_FLAG_INPUT_ERROR) == 0u);
  assert_int_equal(tt_fw.clk.n_repeated, 1u);
  assert_int_equal(tt_fw.tick, 5u); /* the clock went on */
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(arming_refusals),
    cmocka_unit_test(idle_balance_track),
    cmocka_unit_test(track_needs_a_position),
    cmocka_unit_test(tip_over_latches),
    cmocka_unit_test(imu_failures_disarm),
    cmocka_unit_test(repeated_tick_is_a_period),
  };
  return cmocka_run_group_tests_name("modes", tests, NULL, NULL);
}
