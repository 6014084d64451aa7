/* Time you can trust (firmware/include/twip/tick.h): wrap-safe tick
 * comparisons; the tick policy (missed ticks integrated, a stall, a jump and a
 * counter set back are faults, the clock goes on by one period per call); the
 * firmware's reaction (TRACK stops in BALANCE, armed and balancing, never zero
 * torque; TRACK refused until the counter is healthy again); the trajectory
 * clock across the 2^32 wrap and its fold of whole laps. */
#include "twip_test.h"

static void wrap_safe_comparisons(void **state)
{
  (void)state;
  assert_true(twip_tick_newer(1u, 0u));
  assert_false(twip_tick_newer(0u, 0u));
  assert_false(twip_tick_newer(0u, 1u));
  /* across the wrap: 0 comes after 0xFFFFFFFF, 5 is 7 after 0xFFFFFFFE */
  assert_true(twip_tick_newer(0u, 0xFFFFFFFFu));
  assert_false(twip_tick_newer(0xFFFFFFFFu, 0u));
  assert_int_equal(twip_tick_diff(5u, 0xFFFFFFFEu), 7);
  assert_int_equal(twip_tick_diff(0xFFFFFFFEu, 5u), -7);
  assert_int_equal(twip_tick_diff(0x80000000u, 0u), INT32_MIN);
  assert_int_equal(twip_tick_diff(0x7FFFFFFFu, 0u), INT32_MAX);
  assert_int_equal(twip_tick_diff(100u, 200u), -100);
}

static twip_tick_t new_clk(void)
{
  twip_tick_t t;
  const twip_tick_cfg_t c = {.gap_max = 10u, .stall_max = 50u, .ok_ticks = 200u};
  assert_int_equal(twip_tick_init(&t, &c), TWIP_OK);
  return t;
}

static void policy_normal_wrap_and_gaps(void **state)
{
  (void)state;
  twip_tick_t t = new_clk();
  /* the clock starts where the board's counter is and crosses the wrap */
  uint32_t b = 0xFFFFFFF0u;
  for (int k = 0; k < 40; k++, b++) {
    assert_int_equal(twip_tick_advance(&t, b), TWIP_TICK_EV_NONE);
    assert_int_equal(t.now, b);
    assert_int_equal(t.elapsed, 1u);
  }
  assert_true(t.now < 0x100u && !twip_tick_fault(&t));
  /* missed ticks up to SAFE_TICK_GAP: integrated (elapsed = the gap) */
  b += 9u; /* 10 ahead of the last one */
  assert_int_equal(twip_tick_advance(&t, b), TWIP_TICK_EV_NONE);
  assert_int_equal(t.elapsed, 10u);
  assert_int_equal(t.now, b);
  assert_int_equal(t.n_missed, 9u);
  /* one beyond: a JUMP fault; the clock goes on by one period */
  const uint32_t now0 = t.now;
  b += 11u;
  assert_int_equal(twip_tick_advance(&t, b), TWIP_TICK_EV_JUMP);
  assert_int_equal(t.elapsed, 1u);
  assert_int_equal(t.now, now0 + 1u);
  assert_true(twip_tick_fault(&t));
  assert_int_equal(t.n_jumps, 1u);
  /* the board's counter is the new reference: the next +1 is a good tick */
  b++;
  assert_int_equal(twip_tick_advance(&t, b), TWIP_TICK_EV_NONE);
  assert_int_equal(t.now, now0 + 2u);
  /* the fault clears after ok_ticks good ticks, not before */
  for (uint32_t k = 1u; k < 199u; k++) {
    assert_int_equal(twip_tick_advance(&t, ++b), TWIP_TICK_EV_NONE);
  }
  assert_true(twip_tick_fault(&t));
  assert_int_equal(twip_tick_advance(&t, ++b), TWIP_TICK_EV_NONE);
  assert_false(twip_tick_fault(&t));
  /* a huge jump (+1e9) and a counter set back by 100 are faults too */
  assert_int_equal(twip_tick_advance(&t, b + 1000000000u), TWIP_TICK_EV_JUMP);
  b += 1000000000u;
  assert_int_equal(twip_tick_advance(&t, b - 100u), TWIP_TICK_EV_BACK);
  assert_int_equal(t.n_back, 1u);
  assert_int_equal(t.last_jump, -100);
}

static void policy_stall(void **state)
{
  (void)state;
  twip_tick_t t = new_clk();
  uint32_t b = 1000u;
  assert_int_equal(twip_tick_advance(&t, b), TWIP_TICK_EV_NONE);
  /* the same tick number: one period per call; a STALL after stall_max calls, once */
  for (uint32_t k = 1u; k <= 50u; k++) {
    assert_int_equal(twip_tick_advance(&t, b), TWIP_TICK_EV_NONE);
    assert_int_equal(t.now, b + k);
  }
  assert_false(twip_tick_fault(&t));
  assert_int_equal(twip_tick_advance(&t, b), TWIP_TICK_EV_STALL);
  assert_true(twip_tick_fault(&t));
  for (int k = 0; k < 100; k++) {
    assert_int_equal(twip_tick_advance(&t, b), TWIP_TICK_EV_NONE);
  }
  assert_int_equal(t.n_stalls, 1u);
  assert_int_equal(t.now, b + 151u);
  /* the counter kept counting behind the stale value: its true value is no jump */
  b += 152u;
  assert_int_equal(twip_tick_advance(&t, b), TWIP_TICK_EV_NONE);
  assert_int_equal(t.elapsed, 1u);
  assert_int_equal(t.now, b);
  assert_int_equal(t.n_jumps, 0u);
  /* a short stall (under SAFE_TICK_STALL) is no fault at all */
  twip_tick_t u = new_clk();
  (void)twip_tick_advance(&u, 7u);
  for (int k = 0; k < 20; k++) {
    assert_int_equal(twip_tick_advance(&u, 7u), TWIP_TICK_EV_NONE);
  }
  assert_int_equal(twip_tick_advance(&u, 8u), TWIP_TICK_EV_NONE); /* halted, then resumed */
  assert_int_equal(u.now, 7u + 21u);
  assert_false(twip_tick_fault(&u));
}

static void bad_configurations(void **state)
{
  (void)state;
  twip_tick_t t;
  twip_tick_cfg_t c = {.gap_max = 0u, .stall_max = 50u, .ok_ticks = 200u};
  assert_int_equal(twip_tick_init(&t, &c), TWIP_ERR_RANGE);
  c.gap_max = TWIP_TICK_GAP_MAX + 1u;
  assert_int_equal(twip_tick_init(&t, &c), TWIP_ERR_RANGE);
  c.gap_max = 10u;
  c.stall_max = 0u;
  assert_int_equal(twip_tick_init(&t, &c), TWIP_ERR_RANGE);
  assert_int_equal(twip_tick_init(NULL, &c), TWIP_ERR_NULL);
  assert_int_equal(twip_tick_advance(NULL, 0u), TWIP_TICK_EV_NONE);
  assert_false(twip_tick_fault(NULL));
}

/* Armed in TRACK at a standstill on the origin (a circle's reference elsewhere
 * is fine: the test looks at the modes, not the tracking). */
static void arm_track(void)
{
  tt_new_fw();
  (void)tt_feed(0.0f, 300u, 1u);
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_OK);
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_TRACK), TWIP_OK);
  twip_outputs_t out = tt_feed(0.0f, 5u, 1u);
  assert_int_equal(out.mode, TWIP_MODE_TRACK);
}

static void firmware_stall_stops_in_balance(void **state)
{
  (void)state;
  arm_track();
  /* the counter stuck for 1 s: TRACK goes on for SAFE_TICK_STALL, then BALANCE */
  const uint32_t stuck = tt_k;
  const uint32_t stall_max = (uint32_t)ceilf(tt_param("SAFE_TICK_STALL") * 200.0f);
  twip_outputs_t out;
  for (uint32_t k = 0; k < 200u; k++) {
    tt_k = stuck;
    out = tt_feed(0.0f, 1u, 1u);
    assert_int_equal(out.status, TWIP_OK); /* no tick is refused */
    assert_true((out.flags & TWIP_FLAG_ARMED) != 0u);
    if (k <= stall_max) {
      assert_int_equal(out.mode, TWIP_MODE_TRACK);
      assert_true((out.flags & TWIP_FLAG_TICK_FAULT) == 0u);
    } else {
      assert_int_equal(out.mode, TWIP_MODE_BALANCE);
      assert_true((out.flags & TWIP_FLAG_TICK_FAULT) != 0u);
    }
  }
  assert_int_equal(tt_fw.clk.n_stalls, 1u);
  /* the controller keeps balancing: a lean gives a torque */
  tt_k = stuck + 201u;
  out = tt_feed(0.1f, 1u, 1u);
  assert_true(fabsf(out.tau_left_nm) > 0.0f && (out.flags & TWIP_FLAG_ARMED) != 0u);
  /* TRACK refused with the reason while the fault lasts, then accepted */
  assert_int_equal(twip_mode_check(&tt_fw, TWIP_MODE_TRACK), TWIP_REASON_TICK_FAULT);
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_TRACK), TWIP_ERR_STATE);
  (void)tt_feed(0.0f, 205u, 1u);
  assert_int_equal(twip_mode_check(&tt_fw, TWIP_MODE_TRACK), TWIP_REASON_NONE);
  out = tt_feed(0.0f, 1u, 1u);
  assert_true((out.flags & TWIP_FLAG_TICK_FAULT) == 0u);
}

static void firmware_jumps_and_back(void **state)
{
  (void)state;
  const uint32_t jumps[3] = {2000u, 1000000000u, (uint32_t)-100};
  for (int j = 0; j < 3; j++) {
    arm_track();
    const uint32_t now0 = tt_fw.clk.now;
    tt_k += jumps[j];
    twip_outputs_t out = tt_feed(0.0f, 1u, 1u);
    assert_int_equal(out.status, TWIP_OK);
    assert_int_equal(out.mode, TWIP_MODE_BALANCE);
    assert_true((out.flags & TWIP_FLAG_ARMED) != 0u && (out.flags & TWIP_FLAG_TICK_FAULT) != 0u);
    /* the firmware's clock did not jump: one period */
    assert_int_equal(tt_fw.clk.now, now0 + 1u);
    assert_int_equal(tt_fw.tick, tt_fw.clk.now);
    out = tt_feed(0.0f, 50u, 1u);
    assert_int_equal(out.mode, TWIP_MODE_BALANCE);
    assert_true((out.flags & TWIP_FLAG_ARMED) != 0u);
  }
}

static void firmware_tracks_across_the_wrap(void **state)
{
  (void)state;
  tt_new_fw();
  tt_k = 0xFFFFFFFFu - 400u;
  (void)tt_feed(0.0f, 300u, 1u);
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_OK);
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_TRACK), TWIP_OK);
  float last = -1.0f;
  for (int k = 0; k < 400; k++) { /* the counter wraps 100 ticks into TRACK */
    const twip_outputs_t out = tt_feed(0.0f, 1u, 1u);
    assert_int_equal(out.status, TWIP_OK);
    assert_int_equal(out.mode, TWIP_MODE_TRACK);
    assert_true((out.flags & TWIP_FLAG_TICK_FAULT) == 0u);
    if (last >= 0.0f) {
      assert_true(fabsf(tt_fw.traj_t_s - last - 0.005f) < 1e-5f); /* one period per tick */
    }
    last = tt_fw.traj_t_s;
  }
  assert_true(tt_k < 1000u);
  assert_true(fabsf(last - 399.0f * 0.005f) < 1e-4f);
}

static void trajectory_fold(void **state)
{
  (void)state;
  twip_traj_t tr;
  twip_traj_cfg_t c = twip_traj_cfg_default; /* the circle, raw */
  assert_int_equal(twip_traj_init(&tr, &c), TWIP_OK);
  float P = 0.0f;
  assert_int_equal(twip_traj_period(&tr, &P), TWIP_OK);
  /* a time well inside float32's exact range: folding it gives the same reference */
  const float t = 4000.25f;
  const float f = twip_traj_fold_s(&tr, t, 3.0f);
  assert_true(f < t && f >= 3.0f + P && f <= 3.0f + 2.0f * P);
  twip_ref_t a, b;
  assert_int_equal(twip_traj_eval(&tr, t, &a), TWIP_OK);
  assert_int_equal(twip_traj_eval(&tr, f, &b), TWIP_OK);
  assert_true(fabsf(a.x_m - b.x_m) < 1e-3f && fabsf(a.y_m - b.y_m) < 1e-3f);
  /* below the threshold: unchanged */
  assert_true(twip_traj_fold_s(&tr, 10.0f, 0.0f) == 10.0f);
  /* the feasible hexagon keeps its lead-in (first leg) out of the fold */
  c.type = TWIP_TRAJ_HEXAGON;
  c.ref_mode = TWIP_REF_FEASIBLE;
  assert_int_equal(twip_traj_init(&tr, &c), TWIP_OK);
  assert_int_equal(twip_traj_period(&tr, &P), TWIP_OK);
  const float th = 3000.125f;
  const float fh = twip_traj_fold_s(&tr, th, 0.0f);
  assert_true(fh < th && fh > c.ref_start_s + tr.plan.first.dur + P);
  assert_int_equal(twip_traj_eval(&tr, th, &a), TWIP_OK);
  assert_int_equal(twip_traj_eval(&tr, fh, &b), TWIP_OK);
  assert_true(fabsf(a.x_m - b.x_m) < 2e-3f && fabsf(a.y_m - b.y_m) < 2e-3f);
}

static void trajectory_clock_days_of_track(void **state)
{
  (void)state;
  /* 4 days in TRACK at 200 Hz (beyond float32's exact seconds): the
   * trajectory clock still advances by one period per tick */
  arm_track();
  const uint32_t start = tt_fw.traj_start_tick;
  const uint32_t days = 4u * 86400u * 200u;
  /* jump the firmware's own clock as if it had run that long (the state the
   * fold keeps is the base tick and base time) */
  tt_fw.traj_base_tick = start;
  tt_fw.traj_base_s = 0.0f;
  tt_fw.clk.now = start + days - 1u;
  tt_fw.clk.board = start + days - 1u;
  tt_k = start + days;
  (void)tt_feed(0.0f, 1u, 1u);
  assert_true(tt_fw.traj_base_tick == start + days); /* folded once */
  float last = tt_fw.traj_t_s;
  float period = 0.0f;
  assert_int_equal(twip_traj_period(&tt_fw.traj, &period), TWIP_OK);
  assert_true(last < 3.0f * period + 60.0f);
  for (int k = 0; k < 100; k++) {
    const twip_outputs_t out = tt_feed(0.0f, 1u, 1u);
    assert_int_equal(out.mode, TWIP_MODE_TRACK);
    assert_true(fabsf(tt_fw.traj_t_s - last - 0.005f) < 1e-5f);
    last = tt_fw.traj_t_s;
  }
}

/* One step at board tick `tick` with the given burst (no UWB). */
static twip_outputs_t step_at(uint32_t tick, const float acc[3], const float gyro[3],
                              uint8_t imu_ok, uint16_t enc)
{
  twip_inputs_t in;
  twip_outputs_t out;
  memset(&in, 0, sizeof in);
  in.tick = tick;
  in.imu_ok = imu_ok;
  tt_burst(in.imu_burst, acc, gyro);
  in.enc_left = enc;
  in.enc_right = enc;
  (void)twip_step(&tt_fw, &in, &out);
  return out;
}

static void attitude_integrates_the_real_time(void **state)
{
  (void)state;
  /* a pitch rate of 0.2 rad/s with the accelerometer gated out (|f| = g / 2):
   * the tilt is the gyro's integral. Every 2nd IMU read fails (issue 16: the
   * filter integrated one period per good sample, half the real time) */
  tt_new_fw();
  const float acc[3] = {0.0f, 0.0f, 0.5f * TT_G0};
  const float still[3] = {0.0f, 0.0f, 0.0f};
  const float gyro[3] = {0.0f, 0.2f, 0.0f};
  (void)step_at(0u, acc, still, 1u, 0u); /* initialises at the accelerometer's tilt */
  const float th0 = tt_fw.att.theta_rad;
  for (uint32_t k = 1u; k <= 100u; k++) {
    (void)step_at(k, acc, gyro, (k % 2u == 0u) ? 1u : 0u, 0u);
  }
  /* 100 ticks of 5 ms at 0.2 rad/s: 0.1 rad (the first good sample's trapezoid
   * starts from a zero rate: half a gap less) */
  const float dth = tt_fw.att.theta_rad - th0;
  assert_true(fabsf(dth - (0.1f - 0.5f * 2.0f * 0.005f * 0.2f)) < 1e-3f);
  /* update_n over 3 periods is three single periods of the same rate */
  twip_attitude_t a, b;
  const twip_attitude_cfg_t cfg = tt_fw.cfg.att;
  assert_int_equal(twip_attitude_init(&a, &cfg), TWIP_OK);
  assert_int_equal(twip_attitude_init(&b, &cfg), TWIP_OK);
  twip_imu_sample_t sm;
  memset(&sm, 0, sizeof sm);
  sm.accel_mps2[2] = 0.5f * TT_G0;
  sm.gyro_radps[1] = 0.3f;
  assert_int_equal(twip_attitude_update(&a, &sm, 0.0f), TWIP_OK);
  assert_int_equal(twip_attitude_update(&b, &sm, 0.0f), TWIP_OK);
  assert_int_equal(twip_attitude_update_n(&a, &sm, 0.0f, 3u), TWIP_OK);
  for (int k = 0; k < 3; k++) {
    assert_int_equal(twip_attitude_update(&b, &sm, 0.0f), TWIP_OK);
  }
  assert_true(fabsf(a.theta_rad - b.theta_rad) < 1e-6f);
  assert_int_equal(twip_attitude_update_n(&a, &sm, 0.0f, 0u), TWIP_ERR_RANGE);
}

static void missed_ticks_integrate_odometry_and_estimate(void **state)
{
  (void)state;
  /* the board delivers every 2nd tick (d = 2, within SAFE_TICK_GAP): the
   * encoders turn 2 counts per real tick, 4 per call; the speed is the real one */
  tt_new_fw();
  const float acc[3] = {0.0f, 0.0f, TT_G0};
  const float still[3] = {0.0f, 0.0f, 0.0f};
  uint16_t enc = 0u;
  for (uint32_t k = 0u; k <= 400u; k += 2u) {
    const twip_outputs_t out = step_at(k, acc, still, 1u, enc);
    assert_true((out.flags & TWIP_FLAG_TICK_FAULT) == 0u && (out.flags & TWIP_FLAG_ENC_GLITCH) == 0u);
    enc = (uint16_t)(enc + 4u);
  }
  const float w = 2.0f * (6.2831853f / (float)tt_fw.cfg.odo.counts_per_rev) * 200.0f;
  const float v = w * tt_fw.cfg.odo.wheel_radius_m;
  assert_true(fabsf(twip_odometry_v_mps(&tt_fw.odo) - v) < 0.02f * v);
  assert_int_equal(tt_fw.clk.n_missed, 200u);
  assert_int_equal(tt_fw.tick, 400u);
  /* the estimate moved v x 2 s (not half of it); its start heading is EST_YAW0 = 0 */
  assert_true(fabsf(tt_fw.est.s.x_m - v * 2.0f) < 0.05f * v * 2.0f);
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(wrap_safe_comparisons),
    cmocka_unit_test(policy_normal_wrap_and_gaps),
    cmocka_unit_test(policy_stall),
    cmocka_unit_test(bad_configurations),
    cmocka_unit_test(firmware_stall_stops_in_balance),
    cmocka_unit_test(firmware_jumps_and_back),
    cmocka_unit_test(firmware_tracks_across_the_wrap),
    cmocka_unit_test(trajectory_fold),
    cmocka_unit_test(trajectory_clock_days_of_track),
    cmocka_unit_test(attitude_integrates_the_real_time),
    cmocka_unit_test(missed_ticks_integrate_odometry_and_estimate),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
