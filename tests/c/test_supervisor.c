/* The supervisor (supervisor.h) on its own: every row of the transition
 * table taken from every state of its from-set, every guard's refusals, the
 * GCS / IMU / tip-over / overcurrent / battery monitors, the brake-to-disarm,
 * the getters and the configuration checks; then in the firmware: power
 * "unknown" (NaN) never raises a failsafe. */
#include "twip_test.h"

static twip_supervisor_t sup;

/* A context in which every guard passes (armed-ready, link fine, position known). */
static twip_sup_ctx_t ok_ctx(void)
{
  twip_sup_ctx_t x;
  memset(&x, 0, sizeof x);
  x.now_tick = 100u;
  x.have_tick = true;
  x.boot_reason = TWIP_REASON_NONE;
  x.att_ready = true;
  x.theta_rad = 0.0f;
  x.pos_valid = true;
  x.uwb_cal_done = true;
  x.gcs_seen = false;
  x.gcs_age_ticks = 0u;
  x.v_ref_mps = 0.3f;
  x.w_ref_radps = 0.2f;
  x.v_mps = 0.0f;
  return x;
}

static void new_sup(void)
{
  assert_int_equal(twip_supervisor_init(&sup, &twip_supervisor_cfg_default), TWIP_OK);
}

/* Put the supervisor in state st with what a row's guard needs to pass. */
static void prepare(uint8_t st, uint8_t guard, uint8_t event)
{
  new_sup();
  sup.state = st;
  if (st == TWIP_SUP_BRAKING) {
    sup.brake_cause = TWIP_REASON_BATTERY_CRITICAL;
  }
  if (event == TWIP_SUP_EV_BATT_LOW || event == TWIP_SUP_EV_BATT_CRIT) {
    const uint8_t act = (guard == TWIP_SUP_G_BATT_HOLD) ? (uint8_t)TWIP_BATT_ACT_HOLD
                                                        : (uint8_t)TWIP_BATT_ACT_DISARM;
    sup.cfg.batt_fs_low_act = act;
    sup.cfg.batt_fs_crt_act = act;
    sup.batt_stage = (event == TWIP_SUP_EV_BATT_LOW) ? (uint8_t)TWIP_BATT_LOW
                                                     : (uint8_t)TWIP_BATT_CRITICAL;
  }
  if (event == TWIP_SUP_EV_GCS_BACK) {
    sup.fs_stage = TWIP_FS_HOLD;
  }
}

/* Guards that refuse by design: the row is a refusal with its reason. */
static bool refusal_guard(uint8_t g)
{
  return g == TWIP_SUP_G_NOT_ARMED || g == TWIP_SUP_G_BRAKING;
}

static void every_row_from_every_state(void **state)
{
  (void)state;
  uint32_t n = 0u;
  const twip_sup_row_t *rows = twip_supervisor_table(&n);
  assert_non_null(rows);
  assert_true(n > 20u);
  uint32_t taken = 0u;
  uint32_t refused = 0u;
  for (uint32_t i = 0u; i < n; i++) {
    const twip_sup_row_t *r = &rows[i];
    assert_true(r->event < TWIP_SUP_N_EVENTS);
    assert_true(r->guard < TWIP_SUP_N_GUARDS);
    assert_true(r->action < TWIP_SUP_N_ACTIONS);
    assert_true(r->to < TWIP_SUP_N_STATES || r->to == TWIP_SUP_SAME);
    assert_true(r->from_mask != 0u && r->from_mask < (1u << TWIP_SUP_N_STATES));
    for (uint8_t st = 0u; st < TWIP_SUP_N_STATES; st++) {
      if ((r->from_mask & (1u << st)) == 0u) {
        continue;
      }
      prepare(st, r->guard, r->event);
      const twip_sup_ctx_t x = ok_ctx();
      uint32_t fx = 0xFFFFu;
      const uint8_t why = twip_supervisor_dispatch(&sup, &x, r->event, &fx);
      if (refusal_guard(r->guard)) {
        assert_int_not_equal(why, TWIP_REASON_NONE);
        assert_int_equal(sup.state, st);
        assert_int_equal(fx, 0u);
        refused++;
        continue;
      }
      assert_int_equal(why, TWIP_REASON_NONE);
      assert_int_equal(sup.last_row, i); /* this row, not another */
      assert_int_equal(sup.state, (r->to == TWIP_SUP_SAME) ? st : r->to);
      taken++;
    }
  }
  assert_true(taken > 40u);
  assert_true(refused >= 9u); /* 3 disarmed states x 3 motion modes (+ BRAKING x 3) */
  /* every (state, event) pair of a mode or arm request has a row */
  for (uint8_t st = 0u; st < TWIP_SUP_N_STATES; st++) {
    for (uint8_t ev = TWIP_SUP_EV_ARM; ev <= TWIP_SUP_EV_MODE_MANUAL; ev++) {
      new_sup();
      sup.state = st;
      sup.brake_cause = TWIP_REASON_MOTOR_OVERCURRENT;
      const twip_sup_ctx_t x = ok_ctx();
      assert_int_not_equal(twip_supervisor_check(&sup, &x, ev), TWIP_SUP_IGNORED);
    }
  }
}

static void names_and_table_ids(void **state)
{
  (void)state;
  assert_string_equal(twip_supervisor_state_name(TWIP_SUP_BRAKING), "BRAKING");
  assert_string_equal(twip_supervisor_state_name(TWIP_SUP_N_STATES), "?");
  assert_string_equal(twip_supervisor_event_name(TWIP_SUP_EV_STOPPED), "STOPPED");
  assert_string_equal(twip_supervisor_event_name(TWIP_SUP_N_EVENTS), "?");
  assert_string_equal(twip_supervisor_guard_name(TWIP_SUP_G_PREARM), "prearm");
  assert_string_equal(twip_supervisor_guard_name(TWIP_SUP_N_GUARDS), "?");
  assert_string_equal(twip_supervisor_action_name(TWIP_SUP_A_POWER_DISARM), "power_disarm");
  assert_string_equal(twip_supervisor_action_name(TWIP_SUP_N_ACTIONS), "?");
  assert_non_null(twip_supervisor_table(NULL));
}

static void prearm_refusals_in_order(void **state)
{
  (void)state;
  new_sup();
  twip_sup_ctx_t x = ok_ctx();
  x.boot_reason = TWIP_REASON_NOT_CALIBRATED;
  x.att_ready = false;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_NOT_CALIBRATED);
  x.boot_reason = TWIP_REASON_NONE;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_ATTITUDE_NOT_READY);
  x.att_ready = true;
  x.uwb_cal_done = false; /* the stand's UWB range calibration (UWB_CAL_N) still running */
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_UWB_NOT_CALIBRATED);
  x.uwb_cal_done = true;
  sup.imu_fail_run = 1u;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_IMU_FAILING);
  sup.imu_fail_run = 0u;
  x.theta_rad = -(sup.cfg.arm_max_tilt_rad + 0.01f);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_TILT_TOO_LARGE);
  x.theta_rad = sup.cfg.arm_max_tilt_rad; /* the limit itself is allowed */
  x.gcs_seen = true;
  x.gcs_age_ticks = sup.cfg.fs_hold_ticks;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_GCS_LINK_LOST);
  x.gcs_age_ticks = sup.cfg.fs_hold_ticks - 1u;
  sup.batt_stage = TWIP_BATT_CRITICAL;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_BATTERY_CRITICAL);
  sup.batt_stage = TWIP_BATT_LOW;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_BATTERY_LOW);
  sup.batt_stage = TWIP_BATT_OK;
  /* a filtered voltage under a threshold refuses before its timer ran out */
  sup.vbatt_filt_v = sup.cfg.batt_crt_v - 0.1f;
  assert_int_equal(twip_supervisor_prearm(&sup, &x), TWIP_REASON_BATTERY_CRITICAL);
  sup.vbatt_filt_v = sup.cfg.batt_low_v - 0.1f;
  assert_int_equal(twip_supervisor_prearm(&sup, &x), TWIP_REASON_BATTERY_LOW);
  sup.cfg.batt_low_v = 0.0f; /* off */
  assert_int_equal(twip_supervisor_prearm(&sup, &x), TWIP_REASON_NONE);
  sup.vbatt_filt_v = NAN; /* unknown: no information, no refusal */
  sup.cfg.batt_low_v = twip_supervisor_cfg_default.batt_low_v;
  assert_int_equal(sup.n_refused, 8u);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_NONE);
  assert_int_equal(sup.state, TWIP_SUP_IDLE);
  assert_int_equal(twip_supervisor_prearm(NULL, &x), TWIP_REASON_INTERNAL);
}

static void mode_guard_refusals(void **state)
{
  (void)state;
  new_sup();
  twip_sup_ctx_t x = ok_ctx();
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_TRACK, NULL), TWIP_REASON_NOT_ARMED);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_BALANCE, NULL), TWIP_REASON_NOT_ARMED);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_MANUAL, NULL), TWIP_REASON_NOT_ARMED);
  sup.state = TWIP_SUP_IDLE;
  x.pos_valid = false;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_TRACK, NULL), TWIP_REASON_NO_POSITION);
  x.gcs_seen = true;
  x.gcs_age_ticks = sup.cfg.fs_hold_ticks; /* the link's refusal comes first */
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_TRACK, NULL), TWIP_REASON_GCS_LINK_LOST);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_MANUAL, NULL), TWIP_REASON_GCS_LINK_LOST);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_BALANCE, NULL), TWIP_REASON_NONE);
  assert_int_equal(sup.state, TWIP_SUP_BALANCE); /* balancing in place is always allowed */
  x = ok_ctx();
  /* a battery failsafe whose action holds refuses the motion modes */
  sup.batt_stage = TWIP_BATT_LOW;
  sup.cfg.batt_fs_low_act = TWIP_BATT_ACT_HOLD;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_TRACK, NULL), TWIP_REASON_BATTERY_LOW);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_MANUAL, NULL), TWIP_REASON_BATTERY_LOW);
  sup.cfg.batt_fs_low_act = TWIP_BATT_ACT_NONE; /* report only: allowed */
  assert_int_equal(twip_supervisor_check(&sup, &x, TWIP_SUP_EV_MODE_TRACK), TWIP_REASON_NONE);
  sup.batt_stage = TWIP_BATT_CRITICAL;
  assert_int_equal(twip_supervisor_check(&sup, &x, TWIP_SUP_EV_MODE_MANUAL), TWIP_REASON_BATTERY_CRITICAL);
  /* BRAKING refuses the motion modes with its cause; IDLE and disarm pass */
  sup.batt_stage = TWIP_BATT_OK;
  sup.state = TWIP_SUP_BRAKING;
  sup.brake_cause = TWIP_REASON_MOTOR_OVERCURRENT;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_BALANCE, NULL), TWIP_REASON_MOTOR_OVERCURRENT);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_TRACK, NULL), TWIP_REASON_MOTOR_OVERCURRENT);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_MANUAL, NULL), TWIP_REASON_MOTOR_OVERCURRENT);
  sup.brake_cause = TWIP_REASON_NONE; /* never a pass by accident */
  assert_int_equal(twip_supervisor_check(&sup, &x, TWIP_SUP_EV_MODE_TRACK), TWIP_REASON_INTERNAL);
  assert_int_equal(sup.state, TWIP_SUP_BRAKING);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_IDLE, NULL), TWIP_REASON_NONE);
  assert_int_equal(sup.state, TWIP_SUP_IDLE);
  /* bad calls */
  assert_int_equal(twip_supervisor_dispatch(NULL, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_INTERNAL);
  assert_int_equal(twip_supervisor_dispatch(&sup, NULL, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_INTERNAL);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_N_EVENTS, NULL), TWIP_REASON_INTERNAL);
  assert_int_equal(twip_supervisor_check(&sup, &x, 200u), TWIP_REASON_INTERNAL);
  /* an event no row handles in this state is ignored */
  sup.state = TWIP_SUP_DISARMED;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_TIP, NULL), TWIP_SUP_IGNORED);
  assert_int_equal(sup.last_row, TWIP_SUP_IGNORED);
}

static void actions_and_effects(void **state)
{
  (void)state;
  new_sup();
  twip_sup_ctx_t x = ok_ctx();
  uint32_t fx = 0u;
  sup.oc_latched = true;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, &fx), TWIP_REASON_NONE);
  assert_int_equal(fx, TWIP_SUP_FX_RESET_CTRL);
  assert_false(sup.oc_latched); /* an accepted arm clears the overcurrent latch */
  assert_int_equal(twip_supervisor_mode(&sup), TWIP_MODE_IDLE);
  assert_true(twip_supervisor_armed(&sup));
  /* IDLE -> TRACK: controller reset, clock restarts on the next tick */
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_TRACK, &fx), TWIP_REASON_NONE);
  assert_int_equal(fx, TWIP_SUP_FX_RESET_CTRL | TWIP_SUP_FX_TRACK_START);
  assert_int_equal(twip_supervisor_track_start_tick(&sup), 101u);
  assert_int_equal(twip_supervisor_mode(&sup), TWIP_MODE_TRACK);
  /* TRACK -> BALANCE: the commands in force start the brake ramp */
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_BALANCE, &fx), TWIP_REASON_NONE);
  assert_int_equal(fx, 0u);
  assert_float_equal(sup.brake_v_mps, 0.3f, 0.0f);
  assert_float_equal(sup.brake_w_radps, 0.2f, 0.0f);
  /* ramp: 0.5 m/s^2 and 3 rad/s^2 at 200 Hz */
  float v = 0.0f;
  float w = 0.0f;
  assert_int_equal(twip_supervisor_brake_cmd(&sup, &v, &w), TWIP_OK);
  assert_float_equal(v, 0.3f, 0.0f);
  assert_float_equal(sup.brake_v_mps, 0.3f - 0.5f * 0.005f, 1e-7f);
  assert_float_equal(sup.brake_w_radps, 0.2f - 3.0f * 0.005f, 1e-7f);
  for (int k = 0; k < 200; k++) {
    (void)twip_supervisor_brake_cmd(&sup, &v, &w);
  }
  assert_float_equal(sup.brake_v_mps, 0.0f, 0.0f);
  assert_float_equal(sup.brake_w_radps, 0.0f, 0.0f);
  sup.brake_v_mps = -0.3f;
  (void)twip_supervisor_brake_cmd(&sup, &v, &w);
  assert_float_equal(sup.brake_v_mps, -0.3f + 0.5f * 0.005f, 1e-7f);
  assert_int_equal(twip_supervisor_brake_cmd(&sup, NULL, &w), TWIP_ERR_NULL);
  /* BALANCE -> MANUAL -> TRACK (no reset, clock restarts) */
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_MANUAL, &fx), TWIP_REASON_NONE);
  assert_int_equal(fx, 0u);
  x.have_tick = false;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_TRACK, &fx), TWIP_REASON_NONE);
  assert_int_equal(fx, TWIP_SUP_FX_TRACK_START);
  assert_int_equal(twip_supervisor_track_start_tick(&sup), 0u); /* before any tick: t = 0 at tick 0 */
  /* IDLE -> BALANCE: zero ramp, reset */
  sup.state = TWIP_SUP_IDLE;
  sup.brake_v_mps = 1.0f;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_BALANCE, &fx), TWIP_REASON_NONE);
  assert_int_equal(fx, TWIP_SUP_FX_RESET_CTRL);
  assert_float_equal(sup.brake_v_mps, 0.0f, 0.0f);
  /* IDLE -> MANUAL: reset */
  sup.state = TWIP_SUP_IDLE;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_MANUAL, &fx), TWIP_REASON_NONE);
  assert_int_equal(fx, TWIP_SUP_FX_RESET_CTRL);
  /* a re-arm while armed does nothing but clear a GCS latch (link fresh) */
  sup.fs_stage = TWIP_FS_STOP;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, &fx), TWIP_REASON_NONE);
  assert_int_equal(fx, 0u);
  assert_int_equal(sup.state, TWIP_SUP_MANUAL);
  assert_int_equal(twip_supervisor_gcs_stage(&sup), TWIP_FS_NONE);
  /* ... but not while the heartbeat is still lost */
  sup.fs_stage = TWIP_FS_STOP;
  x.gcs_seen = true;
  x.gcs_age_ticks = sup.cfg.fs_stop_ticks;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_BALANCE, &fx), TWIP_REASON_NONE);
  assert_int_equal(twip_supervisor_gcs_stage(&sup), TWIP_FS_STOP);
  /* disarm clears it, from any armed state */
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_DISARM, &fx), TWIP_REASON_NONE);
  assert_int_equal(twip_supervisor_gcs_stage(&sup), TWIP_FS_NONE);
  assert_int_equal(sup.state, TWIP_SUP_DISARMED);
}

static void gcs_stages(void **state)
{
  (void)state;
  new_sup();
  twip_sup_ctx_t x = ok_ctx();
  x.gcs_seen = true;
  x.gcs_age_ticks = sup.cfg.fs_stop_ticks + 10u;
  twip_supervisor_gcs_tick(&sup, &x); /* disarmed: no failsafe */
  assert_int_equal(twip_supervisor_gcs_stage(&sup), TWIP_FS_NONE);
  sup.state = TWIP_SUP_TRACK;
  x.gcs_age_ticks = sup.cfg.fs_hold_ticks - 1u;
  twip_supervisor_gcs_tick(&sup, &x);
  assert_int_equal(sup.state, TWIP_SUP_TRACK);
  x.gcs_age_ticks = sup.cfg.fs_hold_ticks;
  twip_supervisor_gcs_tick(&sup, &x);
  assert_int_equal(sup.state, TWIP_SUP_BALANCE); /* stop in place */
  assert_float_equal(sup.brake_v_mps, 0.3f, 0.0f);
  assert_int_equal(twip_supervisor_gcs_stage(&sup), TWIP_FS_HOLD);
  assert_true((twip_supervisor_flags(&sup) & TWIP_FLAG_GCS_FAILSAFE) != 0u);
  assert_true(twip_supervisor_critical(&sup));
  twip_supervisor_gcs_tick(&sup, &x);
  assert_int_equal(sup.n_fs_holds, 1u); /* entered once */
  x.gcs_age_ticks = 0u; /* heartbeat back: HOLD clears, BALANCE stays */
  twip_supervisor_gcs_tick(&sup, &x);
  assert_int_equal(twip_supervisor_gcs_stage(&sup), TWIP_FS_NONE);
  assert_int_equal(sup.state, TWIP_SUP_BALANCE);
  x.gcs_age_ticks = sup.cfg.fs_stop_ticks;
  twip_supervisor_gcs_tick(&sup, &x);
  assert_int_equal(twip_supervisor_gcs_stage(&sup), TWIP_FS_STOP);
  assert_int_equal(sup.n_fs_holds, 2u);
  assert_int_equal(sup.n_fs_stops, 1u);
  twip_supervisor_gcs_tick(&sup, &x);
  assert_int_equal(sup.n_fs_stops, 1u);
  x.gcs_age_ticks = 0u; /* STOP is latched: heartbeats alone do not clear it */
  twip_supervisor_gcs_tick(&sup, &x);
  assert_int_equal(twip_supervisor_gcs_stage(&sup), TWIP_FS_STOP);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_TRACK, NULL), TWIP_REASON_NONE);
  assert_int_equal(twip_supervisor_gcs_stage(&sup), TWIP_FS_NONE); /* a command with the link back */
  twip_supervisor_gcs_tick(NULL, &x);
}

static void imu_and_tip(void **state)
{
  (void)state;
  new_sup();
  twip_sup_ctx_t x = ok_ctx();
  sup.state = TWIP_SUP_BALANCE;
  for (uint16_t k = 0u; k < sup.cfg.imu_fault_ticks; k++) {
    twip_supervisor_imu_tick(&sup, &x, false);
  }
  assert_int_equal(sup.state, TWIP_SUP_BALANCE); /* SAFE_IMU_FAULT_N tolerated */
  assert_int_equal(twip_supervisor_imu_fail_run(&sup), sup.cfg.imu_fault_ticks);
  twip_supervisor_imu_tick(&sup, &x, false);
  assert_int_equal(sup.state, TWIP_SUP_IMU_FS);
  assert_true(twip_supervisor_imu_failsafe(&sup));
  assert_true((twip_supervisor_flags(&sup) & TWIP_FLAG_IMU_FAILSAFE) != 0u);
  assert_false(twip_supervisor_armed(&sup));
  twip_supervisor_imu_tick(&sup, &x, false); /* disarmed: ignored, latched */
  assert_int_equal(sup.state, TWIP_SUP_IMU_FS);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_IMU_FAILING);
  twip_supervisor_imu_tick(&sup, &x, true);
  assert_int_equal(twip_supervisor_imu_fail_run(&sup), 0u);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_NONE);
  assert_false(twip_supervisor_imu_failsafe(&sup));
  /* tip-over: armed IDLE is not cut, BALANCE is */
  x.theta_rad = sup.cfg.tip_angle_rad + 0.01f;
  twip_supervisor_tick(&sup, &x);
  assert_int_equal(sup.state, TWIP_SUP_IDLE);
  sup.state = TWIP_SUP_BALANCE;
  x.theta_rad = sup.cfg.tip_angle_rad; /* at the limit: not yet */
  twip_supervisor_tick(&sup, &x);
  assert_int_equal(sup.state, TWIP_SUP_BALANCE);
  x.theta_rad = -(sup.cfg.tip_angle_rad + 0.01f);
  twip_supervisor_tick(&sup, &x);
  assert_int_equal(sup.state, TWIP_SUP_TIPPED);
  assert_true(twip_supervisor_tip_latched(&sup));
  assert_true((twip_supervisor_flags(&sup) & TWIP_FLAG_TIP_LATCHED) != 0u);
  assert_true(twip_supervisor_critical(&sup));
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_DISARM, NULL), TWIP_REASON_NONE);
  assert_int_equal(sup.state, TWIP_SUP_TIPPED); /* a disarm does not clear the latch */
  x.theta_rad = 0.0f;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_NONE);
  assert_int_equal(twip_supervisor_flags(&sup), (uint32_t)TWIP_FLAG_ARMED);
}

/* Run n supervisor ticks with the given power values. */
static void power_ticks(twip_sup_ctx_t *x, uint32_t n, float v, float il, float ir)
{
  for (uint32_t k = 0u; k < n; k++) {
    assert_int_equal(twip_supervisor_set_power(&sup, v, il, ir), TWIP_OK);
    twip_supervisor_tick(&sup, x);
    x->now_tick++;
  }
}

static void overcurrent_brakes_then_disarms(void **state)
{
  (void)state;
  new_sup();
  twip_sup_ctx_t x = ok_ctx();
  sup.state = TWIP_SUP_TRACK;
  /* SAFE_OC_TIME = 1 s at 200 Hz: 200 ticks above the limit are tolerated */
  power_ticks(&x, 200u, NAN, 5.1f, 1.0f);
  assert_int_equal(sup.state, TWIP_SUP_TRACK);
  power_ticks(&x, 1u, NAN, 1.0f, 1.0f); /* back under: the timer restarts */
  power_ticks(&x, 200u, NAN, 1.0f, -5.1f);
  assert_int_equal(sup.state, TWIP_SUP_TRACK);
  power_ticks(&x, 10u, NAN, NAN, NAN); /* unknown: the timer holds */
  assert_int_equal(sup.state, TWIP_SUP_TRACK);
  power_ticks(&x, 1u, NAN, 1.0f, -5.1f);
  assert_int_equal(sup.state, TWIP_SUP_BRAKING);
  assert_int_equal(sup.n_overcurrent, 1u);
  assert_true(sup.oc_latched);
  assert_int_equal(sup.brake_cause, TWIP_REASON_MOTOR_OVERCURRENT);
  assert_float_equal(sup.brake_v_mps, 0.3f, 0.0f); /* from the commands in force */
  assert_int_equal(twip_supervisor_mode(&sup), TWIP_MODE_BALANCE);
  assert_int_equal(twip_supervisor_flags(&sup),
                   (uint32_t)(TWIP_FLAG_ARMED | TWIP_FLAG_OVERCURRENT | TWIP_FLAG_BRAKING));
  assert_int_equal(twip_supervisor_take_notices(&sup), TWIP_SUP_NOTE_OVERCURRENT);
  assert_int_equal(twip_supervisor_take_notices(&sup), 0u);
  /* the ramp runs (0.3 m/s at 0.5 m/s^2: 120 ticks), then the vehicle must stop */
  x.v_mps = 0.2f;
  float v = 0.0f;
  float w = 0.0f;
  for (int k = 0; k < 121; k++) {
    (void)twip_supervisor_brake_cmd(&sup, &v, &w);
    power_ticks(&x, 1u, NAN, 1.0f, 1.0f);
  }
  assert_int_equal(sup.state, TWIP_SUP_BRAKING); /* ramp at zero, still rolling */
  x.v_mps = 0.04f;
  power_ticks(&x, 1u, NAN, 1.0f, 1.0f);
  assert_int_equal(sup.state, TWIP_SUP_DISARMED);
  assert_true(sup.oc_latched);
  assert_int_equal(twip_supervisor_take_notices(&sup), TWIP_SUP_NOTE_BRAKE_DISARM);
  assert_true(twip_supervisor_critical(&sup));
  /* armed IDLE: straight to DISARMED; SAFE_OC_A = 0: off */
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_NONE);
  power_ticks(&x, 202u, NAN, 9.0f, 0.0f);
  assert_int_equal(sup.state, TWIP_SUP_DISARMED);
  sup.state = TWIP_SUP_BALANCE;
  sup.cfg.oc_limit_a = 0.0f;
  power_ticks(&x, 400u, NAN, 50.0f, 50.0f);
  assert_int_equal(sup.state, TWIP_SUP_BALANCE);
}

static void brake_timeout(void **state)
{
  (void)state;
  new_sup();
  twip_sup_ctx_t x = ok_ctx();
  sup.state = TWIP_SUP_BALANCE;
  sup.cfg.batt_fs_crt_act = TWIP_BATT_ACT_DISARM;
  sup.batt_stage = TWIP_BATT_CRITICAL;
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_BATT_CRIT, NULL), TWIP_REASON_NONE);
  assert_int_equal(sup.state, TWIP_SUP_BRAKING);
  assert_float_equal(sup.brake_v_mps, 0.0f, 0.0f); /* from BALANCE the ramp in force continues */
  x.v_mps = 0.5f; /* pushed along: never stops, the timeout disarms */
  power_ticks(&x, 599u, NAN, NAN, NAN); /* SAFE_BRAKE_TMO 3 s = 600 ticks */
  assert_int_equal(sup.state, TWIP_SUP_BRAKING);
  power_ticks(&x, 1u, NAN, NAN, NAN);
  assert_int_equal(sup.state, TWIP_SUP_DISARMED);
}

static void battery_stages(void **state)
{
  (void)state;
  new_sup();
  twip_sup_ctx_t x = ok_ctx();
  sup.cfg.batt_low_timer_s = 1.0f; /* 200 ticks */
  sup.cfg.batt_filt_tau_s = 0.0f;  /* no filtering: the timer alone */
  sup.state = TWIP_SUP_TRACK;
  power_ticks(&x, 1u, 11.0f, NAN, NAN);
  assert_float_equal(twip_supervisor_vbatt_v(&sup), 11.0f, 0.0f);
  power_ticks(&x, 199u, 10.4f, NAN, NAN);
  assert_int_equal(twip_supervisor_batt_stage(&sup), TWIP_BATT_OK);
  power_ticks(&x, 50u, NAN, NAN, NAN); /* unknown: the timer holds */
  assert_int_equal(twip_supervisor_batt_stage(&sup), TWIP_BATT_OK);
  assert_int_equal(sup.n_power_unknown, 200u * 2u + 50u * 3u);
  power_ticks(&x, 1u, 10.4f, NAN, NAN); /* the 200th tick below */
  assert_int_equal(twip_supervisor_batt_stage(&sup), TWIP_BATT_LOW);
  assert_int_equal(sup.state, TWIP_SUP_TRACK); /* BATT_FS_LOW_ACT 0: report only */
  assert_int_equal(twip_supervisor_flags(&sup), (uint32_t)(TWIP_FLAG_ARMED | TWIP_FLAG_BATT_LOW));
  assert_int_equal(twip_supervisor_take_notices(&sup), TWIP_SUP_NOTE_BATT_LOW);
  assert_int_equal(sup.n_batt_low, 1u);
  /* a spike back up restarts the critical timer (time hysteresis) */
  power_ticks(&x, 150u, 9.8f, NAN, NAN);
  power_ticks(&x, 1u, 10.0f, NAN, NAN);
  power_ticks(&x, 199u, 9.8f, NAN, NAN);
  assert_int_equal(twip_supervisor_batt_stage(&sup), TWIP_BATT_LOW);
  power_ticks(&x, 1u, 9.8f, NAN, NAN);
  assert_int_equal(twip_supervisor_batt_stage(&sup), TWIP_BATT_CRITICAL);
  assert_int_equal(sup.state, TWIP_SUP_BRAKING); /* BATT_FS_CRT_ACT 2: brake, then disarm */
  assert_int_equal(sup.brake_cause, TWIP_REASON_BATTERY_CRITICAL);
  assert_int_equal(twip_supervisor_flags(&sup),
                   (uint32_t)(TWIP_FLAG_ARMED | TWIP_FLAG_BATT_LOW | TWIP_FLAG_BATT_CRITICAL |
                              TWIP_FLAG_BRAKING));
  /* the stage is latched while armed, even with the voltage back */
  power_ticks(&x, 400u, 12.0f, NAN, NAN);
  assert_int_equal(twip_supervisor_batt_stage(&sup), TWIP_BATT_CRITICAL);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_DISARM, NULL), TWIP_REASON_NONE);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_BATTERY_CRITICAL);
  /* disarmed, a charged pack for BATT_LOW_TIMER clears it */
  power_ticks(&x, 199u, 12.0f, NAN, NAN);
  assert_int_equal(twip_supervisor_batt_stage(&sup), TWIP_BATT_CRITICAL);
  power_ticks(&x, 1u, 12.0f, NAN, NAN);
  assert_int_equal(twip_supervisor_batt_stage(&sup), TWIP_BATT_OK);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_ARM, NULL), TWIP_REASON_NONE);
  /* HOLD action: TRACK -> BALANCE along the ramp */
  sup.cfg.batt_fs_low_act = TWIP_BATT_ACT_HOLD;
  sup.state = TWIP_SUP_TRACK;
  power_ticks(&x, 200u, 10.0f, NAN, NAN);
  assert_int_equal(sup.state, TWIP_SUP_BALANCE);
  assert_float_equal(sup.brake_v_mps, 0.3f, 0.0f);
  assert_int_equal(twip_supervisor_dispatch(&sup, &x, TWIP_SUP_EV_MODE_TRACK, NULL), TWIP_REASON_BATTERY_LOW);
}

static void battery_filter(void **state)
{
  (void)state;
  new_sup();
  twip_sup_ctx_t x = ok_ctx();
  power_ticks(&x, 1u, 12.0f, NAN, NAN);
  /* a 1 s sag to 8 V passes the 1 s low-pass at about 63 %, 9.5 V: critical
   * timer starts, but 10 s (BATT_LOW_TIMER) are needed */
  power_ticks(&x, 200u, 8.0f, NAN, NAN);
  const float f = twip_supervisor_vbatt_v(&sup);
  assert_true(f > 9.3f && f < 9.7f);
  power_ticks(&x, 600u, 12.0f, NAN, NAN);
  assert_int_equal(twip_supervisor_batt_stage(&sup), TWIP_BATT_OK);
  /* 3 s = 3 time constants later: 12 - 2.5 e^-3 = 11.88 V */
  assert_true(twip_supervisor_vbatt_v(&sup) > 11.85f && twip_supervisor_vbatt_v(&sup) < 11.9f);
  /* both thresholds off: nothing, whatever the voltage */
  sup.cfg.batt_low_v = 0.0f;
  sup.cfg.batt_crt_v = 0.0f;
  power_ticks(&x, 3000u, 1.0f, NAN, NAN);
  assert_int_equal(twip_supervisor_batt_stage(&sup), TWIP_BATT_OK);
  /* refused values: counted, not used */
  const float f0 = twip_supervisor_vbatt_v(&sup);
  const uint32_t bad0 = sup.n_power_invalid;
  power_ticks(&x, 1u, -1.0f, INFINITY, -INFINITY);
  power_ticks(&x, 1u, 1000.0f, 2000.0f, 0.0f);
  assert_int_equal(sup.n_power_invalid, bad0 + 5u);
  assert_float_equal(twip_supervisor_vbatt_v(&sup), f0, 0.0f);
  assert_int_equal(twip_supervisor_set_power(NULL, 1.0f, 0.0f, 0.0f), TWIP_ERR_NULL);
}

static void config_checks(void **state)
{
  (void)state;
  twip_supervisor_cfg_t c = twip_supervisor_cfg_default;
  assert_int_equal(twip_supervisor_cfg_check(&c), TWIP_OK);
  assert_int_equal(twip_supervisor_cfg_check(NULL), TWIP_ERR_NULL);
  c.batt_low_v = NAN;
  assert_int_equal(twip_supervisor_cfg_check(&c), TWIP_ERR_NAN);
  c = twip_supervisor_cfg_default;
  c.batt_crt_v = c.batt_low_v; /* critical must lie below low */
  assert_int_equal(twip_supervisor_cfg_check(&c), TWIP_ERR_RANGE);
  c.batt_low_v = 0.0f; /* ... unless low is off */
  assert_int_equal(twip_supervisor_cfg_check(&c), TWIP_OK);
  c = twip_supervisor_cfg_default;
  c.batt_fs_crt_act = 3u;
  assert_int_equal(twip_supervisor_cfg_check(&c), TWIP_ERR_RANGE);
  c = twip_supervisor_cfg_default;
  c.fs_stop_ticks = c.fs_hold_ticks - 1u;
  assert_int_equal(twip_supervisor_cfg_check(&c), TWIP_ERR_RANGE);
  c.fs_stop_ticks = c.fs_hold_ticks; /* FS_GCS_STOP_S > FS_GCS_HOLD_S within one tick */
  assert_int_equal(twip_supervisor_cfg_check(&c), TWIP_OK);
  c = twip_supervisor_cfg_default;
  c.arm_max_tilt_rad = c.tip_angle_rad + 0.1f;
  assert_int_equal(twip_supervisor_cfg_check(&c), TWIP_ERR_RANGE);
  c = twip_supervisor_cfg_default;
  c.oc_limit_a = -1.0f;
  assert_int_equal(twip_supervisor_init(&sup, &c), TWIP_ERR_RANGE);
  new_sup();
  sup.state = TWIP_SUP_TRACK;
  assert_int_equal(twip_supervisor_set_cfg(&sup, &c), TWIP_ERR_RANGE);
  c.oc_limit_a = 7.0f;
  assert_int_equal(twip_supervisor_set_cfg(&sup, &c), TWIP_OK);
  assert_int_equal(sup.state, TWIP_SUP_TRACK); /* the state is kept */
  assert_float_equal(sup.cfg.oc_limit_a, 7.0f, 0.0f);
  assert_int_equal(twip_supervisor_init(NULL, &c), TWIP_ERR_NULL);
  assert_int_equal(twip_supervisor_set_cfg(&sup, NULL), TWIP_ERR_NULL);
  /* NULL getters */
  assert_int_equal(twip_supervisor_state(NULL), TWIP_SUP_DISARMED);
  assert_int_equal(twip_supervisor_mode(NULL), TWIP_MODE_IDLE);
  assert_false(twip_supervisor_armed(NULL));
  assert_false(twip_supervisor_critical(NULL));
  assert_int_equal(twip_supervisor_flags(NULL), 0u);
  assert_int_equal(twip_supervisor_take_notices(NULL), 0u);
  assert_true(isnan(twip_supervisor_vbatt_v(NULL)));
}

/* In the firmware: the power inputs are unknown (NaN) until the motor-drive
 * module supplies them; that is counted and never a failsafe. */
static void firmware_power_unknown_is_no_failsafe(void **state)
{
  (void)state;
  tt_new_fw();
  (void)tt_feed(0.0f, 300u, 1u);
  assert_int_equal(twip_arm(&tt_fw, true), TWIP_OK);
  assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_BALANCE), TWIP_OK);
  const twip_outputs_t out = tt_feed(0.0f, 3000u, 1u);
  assert_int_equal(out.mode, TWIP_MODE_BALANCE);
  assert_true((out.flags & TWIP_FLAG_ARMED) != 0u);
  assert_int_equal(out.flags & (uint32_t)(TWIP_FLAG_BATT_LOW | TWIP_FLAG_BATT_CRITICAL |
                                          TWIP_FLAG_OVERCURRENT | TWIP_FLAG_BRAKING),
                   0u);
  /* the motor drive (MOT_DRIVE 1, no battery ADC reading here) gives no voltage
   * but its wheel currents: one unknown per tick (was 3 per tick before the
   * supervisor got the drive's power figures) */
  assert_int_equal(tt_fw.sup.n_power_unknown, 3300u);
  assert_true(isnan(twip_supervisor_vbatt_v(&tt_fw.sup)));
  {
    /* a torque-controlled driver (MOT_DRIVE 0): nothing known, three per tick */
    twip_cfg_t cfg;
    twip_cfg_defaults(&cfg);
    cfg.imu_boot_req = 0u;
    cfg.mot.drive = 0u;
    assert_int_equal(twip_init(&tt_fw, &cfg), TWIP_OK);
    tt_k = 0u;
    (void)tt_feed(0.0f, 300u, 1u);
    assert_int_equal(twip_arm(&tt_fw, true), TWIP_OK);
    assert_int_equal(twip_set_mode(&tt_fw, TWIP_MODE_BALANCE), TWIP_OK);
    const twip_outputs_t out0 = tt_feed(0.0f, 3000u, 1u);
    assert_int_equal(out0.flags & (uint32_t)(TWIP_FLAG_BATT_LOW | TWIP_FLAG_BATT_CRITICAL |
                                             TWIP_FLAG_OVERCURRENT | TWIP_FLAG_BRAKING),
                     0u);
    assert_int_equal(tt_fw.sup.n_power_unknown, 3u * 3300u);
    assert_true(isnan(twip_supervisor_vbatt_v(&tt_fw.sup)));
  }
  /* the parameters reach the supervisor; a refused combination changes nothing */
  assert_int_equal(twip_arm(&tt_fw, false), TWIP_OK);
  const int32_t lo = twip_param_index("BATT_LOW_VOLT");
  const int32_t cr = twip_param_index("BATT_CRT_VOLT");
  assert_true(lo >= 0 && cr >= 0);
  assert_int_equal(twip_param_write(&tt_fw, (uint32_t)cr, 11.0f), TWIP_ERR_RANGE); /* above LOW */
  assert_float_equal(tt_fw.sup.cfg.batt_crt_v, 9.9f, 0.0f);
  assert_int_equal(twip_param_write(&tt_fw, (uint32_t)lo, 11.5f), TWIP_OK);
  assert_float_equal(tt_fw.sup.cfg.batt_low_v, 11.5f, 0.0f);
  const int32_t hold = twip_param_index("FS_GCS_HOLD_S");
  assert_int_equal(twip_param_write(&tt_fw, (uint32_t)hold, 3.0f), TWIP_OK);
  assert_int_equal(tt_fw.sup.cfg.fs_hold_ticks, 600u);
}

int main(void)
{
  const struct CMUnitTest tests[] = {
    cmocka_unit_test(every_row_from_every_state),
    cmocka_unit_test(names_and_table_ids),
    cmocka_unit_test(prearm_refusals_in_order),
    cmocka_unit_test(mode_guard_refusals),
    cmocka_unit_test(actions_and_effects),
    cmocka_unit_test(gcs_stages),
    cmocka_unit_test(imu_and_tip),
    cmocka_unit_test(overcurrent_brakes_then_disarms),
    cmocka_unit_test(brake_timeout),
    cmocka_unit_test(battery_stages),
    cmocka_unit_test(battery_filter),
    cmocka_unit_test(config_checks),
    cmocka_unit_test(firmware_power_unknown_is_no_failsafe),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
