/* Push recovery (firmware/include/twip/recovery.h): a large tilt or tilt rate
 * starts CATCH, upright and still again starts REJOIN, the speed back at the
 * reference's ends it; REJOIN moves the trajectory clock by the along-path
 * error; disabled it never leaves NORMAL; bad configurations refused. And the
 * controller's side: in recovery the speed part of s2 is off, the torque cap
 * is RCV_TAU_MAX and the speed integral is held, then cleared. */
#include "twip_test.h"

static twip_recovery_cfg_t on_cfg(void)
{
  twip_recovery_cfg_t c = twip_recovery_cfg_default;
  c.enable = 1u;
  return c;
}

static void detection_and_phases(void **state)
{
  (void)state;
  twip_recovery_t r;
  const twip_recovery_cfg_t c = on_cfg();
  assert_int_equal(twip_recovery_init(&r, &c, 0.005f), TWIP_OK);
  /* ordinary balancing (a few degrees, under 1 rad/s): NORMAL */
  for (int k = 0; k < 200; k++) {
    const float th = 0.05f * sinf(0.1f * (float)k);
    assert_int_equal(twip_recovery_update(&r, th, 0.9f * cosf(0.1f * (float)k), 0.3f),
                     TWIP_RCV_NORMAL);
  }
  /* just inside both bounds: still NORMAL; a pitch rate beyond RCV_RATE: CATCH */
  assert_int_equal(twip_recovery_update(&r, c.tilt_on_rad, c.rate_on_radps, 0.0f),
                   TWIP_RCV_NORMAL);
  assert_int_equal(twip_recovery_update(&r, 0.0f, -1.01f * c.rate_on_radps, 0.0f),
                   TWIP_RCV_CATCH);
  assert_int_equal(r.n_events, 1u);
  /* leaning back below RCV_TILT_OFF but still pitching: CATCH holds */
  assert_int_equal(twip_recovery_update(&r, 0.5f * c.tilt_off_rad, 1.5f * c.rate_off_radps, 1.0f),
                   TWIP_RCV_CATCH);
  /* upright and still: REJOIN; the speed still off: REJOIN holds */
  assert_int_equal(twip_recovery_update(&r, 0.5f * c.tilt_off_rad, 0.5f * c.rate_off_radps, 1.0f),
                   TWIP_RCV_REJOIN);
  assert_int_equal(twip_recovery_update(&r, 0.0f, 0.0f, -0.8f), TWIP_RCV_REJOIN);
  /* a new shove while rejoining: CATCH again (a second event) */
  assert_int_equal(twip_recovery_update(&r, 1.1f * c.tilt_on_rad, 0.0f, 0.0f), TWIP_RCV_CATCH);
  assert_int_equal(r.n_events, 2u);
  assert_int_equal(twip_recovery_update(&r, 0.0f, 0.0f, 0.5f), TWIP_RCV_REJOIN);
  /* the speed back within RCV_V_TOL of the reference's: NORMAL */
  assert_int_equal(twip_recovery_update(&r, 0.0f, 0.0f, 0.5f * TWIP_RCV_V_TOL_MPS), TWIP_RCV_NORMAL);
  /* a NaN estimate is a disturbance */
  assert_int_equal(twip_recovery_update(&r, NAN, 0.0f, 0.0f), TWIP_RCV_CATCH);
}

static void time_limits(void **state)
{
  (void)state;
  twip_recovery_t r;
  const twip_recovery_cfg_t c = on_cfg();
  assert_int_equal(twip_recovery_init(&r, &c, 0.005f), TWIP_OK);
  assert_int_equal(twip_recovery_update(&r, 0.6f, 0.0f, 0.0f), TWIP_RCV_CATCH);
  const int n_catch = (int)r.catch_max_ticks;
  for (int k = 1; k < n_catch; k++) { /* never calm: CATCH for RCV_CATCH_MAX */
    assert_int_equal(twip_recovery_update(&r, 0.2f, 0.0f, 0.0f), TWIP_RCV_CATCH);
  }
  assert_int_equal(twip_recovery_update(&r, 0.2f, 0.0f, 0.0f), TWIP_RCV_REJOIN);
  assert_int_equal(r.n_timeouts, 1u);
  const int n_rej = (int)r.rejoin_max_ticks;
  assert_int_equal(n_rej, 600); /* 3 s at 200 Hz */
  for (int k = 1; k < n_rej; k++) { /* never at speed: REJOIN for RCV_REJOIN_MAX */
    assert_int_equal(twip_recovery_update(&r, 0.0f, 0.0f, 1.0f), TWIP_RCV_REJOIN);
  }
  assert_int_equal(twip_recovery_update(&r, 0.0f, 0.0f, 1.0f), TWIP_RCV_NORMAL);
  assert_int_equal(r.n_timeouts, 2u);
}

static void rejoin_moves_the_clock_along_the_path(void **state)
{
  (void)state;
  twip_recovery_t r;
  const twip_recovery_cfg_t c = on_cfg();
  assert_int_equal(twip_recovery_init(&r, &c, 0.005f), TWIP_OK);
  /* outside REJOIN nothing moves */
  assert_true(twip_recovery_rejoin(&r, 1.0f, 0.0f, 0.0f, 0.5f) == 0.0f);
  (void)twip_recovery_update(&r, 0.0f, 5.0f, 0.0f);
  (void)twip_recovery_update(&r, 0.0f, 0.0f, 1.0f);
  assert_int_equal(r.phase, TWIP_RCV_REJOIN);
  /* one tick into the recovery (the tick that began it counts 0) its shift may
   * move by at most 2 x 1 x 5 ms */
  assert_true(fabsf(twip_recovery_rejoin(&r, 0.0f, -1.0f, 1.5707963f, 0.5f) + 0.01f) < 1e-6f);
  assert_true(fabsf(twip_recovery_clock_shift_s(&r) + 0.01f) < 1e-6f);
  assert_true(twip_recovery_rejoin(&r, 0.0f, -1.0f, 1.5707963f, 0.5f) == 0.0f); /* at the bound */
  for (int k = 0; k < 98; k++) { /* 0.5 s into it: up to 1 s either way */
    (void)twip_recovery_update(&r, 0.0f, 0.0f, 1.0f);
  }
  assert_int_equal(r.phase, TWIP_RCV_REJOIN);
  (void)twip_recovery_rejoin(&r, 0.0f, 0.005f, 1.5707963f, 0.5f); /* back to 0 */
  assert_true(fabsf(twip_recovery_clock_shift_s(&r)) < 1e-6f);
  /* the path heads +y (delta_r = pi/2) at 0.5 m/s; the vehicle 0.05 m ahead
   * along it and 0.3 m to the side: the clock moves 0.1 s forward */
  const float d = twip_recovery_rejoin(&r, 0.3f, 0.05f, 1.5707963f, 0.5f);
  assert_true(fabsf(d - 0.1f) < 1e-5f);
  assert_true(fabsf(twip_recovery_clock_shift_s(&r) - 0.1f) < 1e-5f);
  /* 1 m behind: one step of at most TWIP_RCV_SHIFT_MAX_S back */
  assert_true(twip_recovery_rejoin(&r, 0.0f, -1.0f, 1.5707963f, 0.5f) == -TWIP_RCV_SHIFT_MAX_S);
  /* a reference at rest: no projection */
  assert_true(twip_recovery_rejoin(&r, 0.0f, -1.0f, 1.5707963f, 0.01f) == 0.0f);
  /* the caller keeps the trajectory time at or after the path's start */
  assert_true(fabsf(twip_recovery_floor_shift(&r, 0.0f)) < 1e-6f);
  assert_true(twip_recovery_clock_shift_s(&r) == 0.0f);
  assert_true(fabsf(twip_recovery_floor_shift(&r, -1.0f)) < 1e-6f); /* above the floor: kept */
  assert_true(twip_recovery_floor_shift(NULL, 0.0f) == 0.0f);
  /* leaving TRACK: the shift is gone */
  twip_recovery_reset(&r);
  assert_true(twip_recovery_clock_shift_s(&r) == 0.0f && r.phase == TWIP_RCV_NORMAL);
}

static void disabled_and_bad_cfg(void **state)
{
  (void)state;
  twip_recovery_t r;
  assert_int_equal(twip_recovery_init(&r, &twip_recovery_cfg_default, 0.005f), TWIP_OK);
  assert_int_equal(r.cfg.enable, 0u); /* off by default: the paper's controller */
  assert_int_equal(twip_recovery_update(&r, 1.0f, 20.0f, 0.0f), TWIP_RCV_NORMAL);
  assert_int_equal(r.n_events, 0u);
  twip_recovery_cfg_t c = on_cfg();
  c.tilt_off_rad = c.tilt_on_rad; /* no hysteresis */
  assert_int_equal(twip_recovery_init(&r, &c, 0.005f), TWIP_ERR_RANGE);
  c = on_cfg();
  c.tau_max_nm = 0.0f;
  assert_int_equal(twip_recovery_init(&r, &c, 0.005f), TWIP_ERR_RANGE);
  c = on_cfg();
  c.rate_on_radps = NAN;
  assert_int_equal(twip_recovery_init(&r, &c, 0.005f), TWIP_ERR_RANGE);
  c = on_cfg();
  assert_int_equal(twip_recovery_init(&r, &c, 0.0f), TWIP_ERR_RANGE);
  assert_true(sizeof(twip_recovery_cfg_t) <= 32u); /* the twip_cfg_t frame budget */
  assert_int_equal(twip_recovery_init(NULL, &c, 0.005f), TWIP_ERR_NULL);
}

/* the controller's side: a state falling back (0.4 rad, 8 rad/s) with a 1 m/s speed
 * error; in recovery the speed part of s2 is 0 and the torque cap is the
 * recovery's, the speed integral held; off again, the integral is cleared */
static void controller_balances_only(void **state)
{
  (void)state;
  static twip_control_t ctl, ctl2;
  /* the realistic world's model with the rotors (MDL_JM, docs/model.md §1.8):
   * the fall asks for more torque than CTRL_TAU_MAX */
  twip_control_cfg_t cc = twip_control_cfg_default;
  cc.plant.jm_kgm2 = 1.35e-3f;
  assert_int_equal(twip_control_init(&ctl, &cc), TWIP_OK);
  const twip_state_t est = {.x_m = 0.0f, .y_m = 0.0f, .delta_rad = 0.0f, .v_mps = 0.0f,
                            .w_radps = 0.0f, .theta_rad = -0.4f, .theta_rate_radps = -8.0f};
  twip_control_out_t o, o2;
  /* normal, upright and still: a 1 m/s speed demand asks for a lean */
  const twip_state_t still = {.x_m = 0.0f, .y_m = 0.0f, .delta_rad = 0.0f, .v_mps = 0.0f,
                              .w_radps = 0.0f, .theta_rad = 0.0f, .theta_rate_radps = 0.0f};
  for (int k = 0; k < 20; k++) {
    assert_int_equal(twip_control_step_hold(&ctl, &still, 1.0f, 0.0f, &o), TWIP_OK);
  }
  assert_true(fabsf(o.theta_ref_rad) > 0.01f);
  assert_true(ctl.e_s_m != 0.0f);
  const float es = ctl.e_s_m;
  ctl2 = ctl;
  /* recovery: no lean command, the integral held, the torque up to the cap */
  const float cap = 1.25f;
  assert_true(cap > twip_control_cfg_default.tau_wheel_max_nm);
  assert_int_equal(twip_control_set_recovery(&ctl, cap, false), TWIP_OK);
  assert_int_equal(twip_control_step_hold(&ctl, &est, 1.0f, 0.0f, &o), TWIP_OK);
  assert_true(o.theta_ref_rad == 0.0f);
  assert_true(ctl.e_s_m == es);
  assert_true(o.tau_l_nm < -twip_control_cfg_default.tau_wheel_max_nm); /* beyond CTRL_TAU_MAX */
  assert_true(o.tau_l_nm >= -cap);
  /* the same tick without recovery: clamped at CTRL_TAU_MAX, a lean asked for */
  assert_int_equal(twip_control_step_hold(&ctl2, &est, 1.0f, 0.0f, &o2), TWIP_OK);
  assert_true(o2.tau_l_nm >= -twip_control_cfg_default.tau_wheel_max_nm);
  assert_true(o2.theta_ref_rad != 0.0f);
  /* the drive's ranges are clamped to the recovery's cap while it is on */
  assert_int_equal(twip_control_set_wheel_limits(&ctl, true, -3.0f, 3.0f, -3.0f, 3.0f), TWIP_OK);
  assert_true(ctl.wheel_lo_nm[0] == -cap && ctl.wheel_hi_nm[1] == cap);
  /* off: the speed integral restarts from 0 */
  assert_int_equal(twip_control_set_recovery(&ctl, 0.0f, false), TWIP_OK);
  assert_true(ctl.e_s_m == 0.0f && ctl.rcv_tau_nm == 0.0f);
  assert_int_equal(twip_control_set_recovery(&ctl, -1.0f, false), TWIP_ERR_RANGE);
}

static void the_firmware_has_the_parameters(void **state)
{
  (void)state;
  static twip_fw_t fw;
  twip_cfg_t cfg;
  twip_cfg_defaults(&cfg);
  assert_int_equal(twip_init(&fw, &cfg), TWIP_OK);
  float v = 1.0f;
  const int32_t en = twip_param_index("RCV_ENABLE"), off = twip_param_index("RCV_TILT_OFF");
  const int32_t tau = twip_param_index("RCV_TAU_MAX");
  assert_true(en >= 0 && off >= 0 && tau >= 0);
  assert_int_equal(twip_param_read(&fw, (uint32_t)en, &v), TWIP_OK);
  assert_true(v == 0.0f);
  assert_int_equal(twip_param_write(&fw, (uint32_t)off, 0.5f), TWIP_ERR_RANGE); /* > RCV_TILT */
  assert_int_equal(twip_param_write(&fw, (uint32_t)tau, 1.1f), TWIP_OK);
  assert_true(fw.rcv.cfg.tau_max_nm == 1.1f);
  assert_int_equal(twip_param_write(&fw, (uint32_t)en, 1.0f), TWIP_OK);
  assert_int_equal(fw.rcv.cfg.enable, 1u);
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(detection_and_phases),
    cmocka_unit_test(time_limits),
    cmocka_unit_test(rejoin_moves_the_clock_along_the_path),
    cmocka_unit_test(disabled_and_bad_cfg),
    cmocka_unit_test(controller_balances_only),
    cmocka_unit_test(the_firmware_has_the_parameters),
  };
  return cmocka_run_group_tests_name("recovery", tests, NULL, NULL);
}
