/**
 * @file supervisor.c
 * @brief The table-driven supervisor state machine. See supervisor.h and
 *        docs/firmware.md ("The supervisor"), whose state table is generated
 *        from k_rows below by tools/supervisor_table.py.
 */
#include "twip/supervisor.h"
#include "common_priv.h"

#include "twip/twip.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

const twip_supervisor_cfg_t twip_supervisor_cfg_default = {
  .dt_s = 0.005f,
  .tip_angle_rad = 0.7f,
  .arm_max_tilt_rad = 0.35f,
  .imu_fault_ticks = 10u,
  .stop_decel_mps2 = 0.5f,
  .stop_wdecel_radps2 = 3.0f,
  .fs_hold_ticks = 400u,
  .fs_stop_ticks = 2000u,
  /* a 3S lithium pack: 3.5 V per cell low, 3.3 V per cell critical */
  .batt_low_v = 10.5f,
  .batt_crt_v = 9.9f,
  .batt_low_timer_s = 10.0f, /* ArduPilot's BATT_LOW_TIMER default */
  .batt_filt_tau_s = 1.0f,
  .batt_fs_low_act = (uint8_t)TWIP_BATT_ACT_NONE,
  .batt_fs_crt_act = (uint8_t)TWIP_BATT_ACT_DISARM,
  /* the 37D 30:1 gearmotor stalls at 5.5 A (12 V); 5 A for a whole second is a
   * blocked wheel or a short, not a manoeuvre (0.8 N.m is about 3.2 A) */
  .oc_limit_a = 5.0f,
  .oc_time_s = 1.0f,
  .stopped_v_mps = 0.05f,
  .brake_timeout_s = 3.0f,
};

/* ---- states, events ------------------------------------------------------- */
#define S(k) ((uint16_t)(1u << (unsigned)(k)))
#define S_DISARMED_ALL (S(TWIP_SUP_DISARMED) | S(TWIP_SUP_TIPPED) | S(TWIP_SUP_IMU_FS))
#define S_ARMED_ALL                                                                          \
  (S(TWIP_SUP_IDLE) | S(TWIP_SUP_BALANCE) | S(TWIP_SUP_TRACK) | S(TWIP_SUP_MANUAL) |       \
   S(TWIP_SUP_BRAKING))

/* The names are for the host's documentation tool (tools/supervisor_table.py);
 * TWIP_PARAM_DOCS=0 (the Cortex-M4F image, like the parameter descriptions)
 * leaves them out: every name is then "". */
#ifndef TWIP_PARAM_DOCS
#define TWIP_PARAM_DOCS 1
#endif
#if TWIP_PARAM_DOCS
static const char *const k_state_names[TWIP_SUP_N_STATES] = {
  "DISARMED", "TIPPED", "IMU_FS", "IDLE", "BALANCE", "TRACK", "MANUAL", "BRAKING"};
static const char *const k_event_names[TWIP_SUP_N_EVENTS] = {
  "ARM", "DISARM", "MODE_IDLE", "MODE_BALANCE", "MODE_TRACK", "MODE_MANUAL", "GCS_LOST",
  "GCS_STOP", "GCS_BACK", "IMU_FAULT", "TIP", "BATT_LOW", "BATT_CRIT", "OVERCURRENT", "STOPPED",
  "TICK_FAULT"};
#endif

static bool is_armed_state(uint8_t st)
{
  return (S(st) & S_ARMED_ALL) != 0u;
}

/* A GCS was seen and its heartbeat is at least FS_GCS_HOLD_S old. */
static bool gcs_lost(const twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  return x->gcs_seen && x->gcs_age_ticks >= s->cfg.fs_hold_ticks;
}

/* The battery failsafe action of the current stage. */
static uint8_t batt_act(const twip_supervisor_t *s)
{
  switch (s->batt_stage) {
  case TWIP_BATT_LOW: return s->cfg.batt_fs_low_act;
  case TWIP_BATT_CRITICAL: return s->cfg.batt_fs_crt_act;
  default: return (uint8_t)TWIP_BATT_ACT_NONE;
  }
}

static uint8_t batt_reason(const twip_supervisor_t *s)
{
  return (s->batt_stage == TWIP_BATT_CRITICAL) ? (uint8_t)TWIP_REASON_BATTERY_CRITICAL
                                               : (uint8_t)TWIP_REASON_BATTERY_LOW;
}

/* ---- guards: TWIP_REASON_NONE passes --------------------------------------- */
/* Pre-arm checks, in ArduPilot's spirit: each failing check has its reason. */
static uint8_t g_prearm(const twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  if (x->boot_reason != TWIP_REASON_NONE) {
    return x->boot_reason;
  }
  if (!x->att_ready) {
    return TWIP_REASON_ATTITUDE_NOT_READY;
  }
  if (x->tick_fault) {
    return TWIP_REASON_TICK_FAULT; /* the board's clock is not to be trusted (tick.h) */
  }
  if (!x->uwb_cal_done) {
    return TWIP_REASON_UWB_NOT_CALIBRATED; /* the stand's range offsets are not averaged enough */
  }
  if (s->imu_fail_run > 0u) {
    return TWIP_REASON_IMU_FAILING;
  }
  if (fabsf(x->theta_rad) > s->cfg.arm_max_tilt_rad) {
    return TWIP_REASON_TILT_TOO_LARGE;
  }
  if (gcs_lost(s, x)) {
    return TWIP_REASON_GCS_LINK_LOST;
  }
  const float v = s->vbatt_filt_v;
  if (s->batt_stage == TWIP_BATT_CRITICAL ||
      (s->cfg.batt_crt_v > 0.0f && twip_finite(v) && v < s->cfg.batt_crt_v)) {
    return TWIP_REASON_BATTERY_CRITICAL;
  }
  if (s->batt_stage == TWIP_BATT_LOW ||
      (s->cfg.batt_low_v > 0.0f && twip_finite(v) && v < s->cfg.batt_low_v)) {
    return TWIP_REASON_BATTERY_LOW;
  }
  return TWIP_REASON_NONE;
}

static uint8_t g_not_armed(const twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  (void)s;
  (void)x;
  return TWIP_REASON_NOT_ARMED;
}

static uint8_t g_manual(const twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  if (x->tick_fault) {
    return TWIP_REASON_TICK_FAULT; /* motion waits for a healthy clock (tick.h) */
  }
  if (gcs_lost(s, x)) {
    return TWIP_REASON_GCS_LINK_LOST;
  }
  if (batt_act(s) != TWIP_BATT_ACT_NONE) {
    return batt_reason(s); /* a battery failsafe holds the vehicle in place */
  }
  return TWIP_REASON_NONE;
}

static uint8_t g_track(const twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  const uint8_t why = g_manual(s, x);
  if (why != TWIP_REASON_NONE) {
    return why;
  }
  if (!x->pos_valid) {
    return TWIP_REASON_NO_POSITION; /* tracking needs to know where the vehicle is */
  }
  return TWIP_REASON_NONE;
}

/* BRAKING to a disarm: motion requests are refused with the cause. */
static uint8_t g_braking(const twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  (void)x;
  return (s->brake_cause != TWIP_REASON_NONE) ? s->brake_cause : (uint8_t)TWIP_REASON_INTERNAL;
}

static uint8_t g_batt_hold(const twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  (void)x;
  return (batt_act(s) == TWIP_BATT_ACT_HOLD) ? (uint8_t)TWIP_REASON_NONE : batt_reason(s);
}

static uint8_t g_batt_disarm(const twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  (void)x;
  return (batt_act(s) == TWIP_BATT_ACT_DISARM) ? (uint8_t)TWIP_REASON_NONE : batt_reason(s);
}

/* ---- actions: run before the state changes (they see the from-state) -------- */
/* An accepted command with the GCS heartbeat fresh clears the GCS latch. */
static uint32_t a_cmd(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  if (!gcs_lost(s, x)) {
    s->fs_stage = TWIP_FS_NONE;
  }
  return 0u;
}

static uint32_t a_arm(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  (void)x;
  s->fs_stage = TWIP_FS_NONE;
  s->oc_latched = false;
  s->oc_ticks[0] = 0u;
  s->oc_ticks[1] = 0u;
  return TWIP_SUP_FX_RESET_CTRL;
}

static uint32_t a_disarm(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  (void)x;
  s->fs_stage = TWIP_FS_NONE; /* nothing left to hold */
  return 0u;
}

/* BALANCE from TRACK/MANUAL: the commands in force start the brake ramp. */
static void brake_from_commands(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  s->brake_v_mps = x->v_ref_mps;
  s->brake_w_radps = x->w_ref_radps;
}

static uint32_t a_balance_from_idle(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  s->brake_v_mps = 0.0f;
  s->brake_w_radps = 0.0f;
  return a_cmd(s, x) | TWIP_SUP_FX_RESET_CTRL;
}

static uint32_t a_balance_from_motion(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  brake_from_commands(s, x);
  return a_cmd(s, x);
}

static void track_start(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  s->track_start_tick = x->have_tick ? x->now_tick + 1u : 0u; /* t = 0 on the next tick */
}

static uint32_t a_track_from_idle(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  track_start(s, x);
  return a_cmd(s, x) | TWIP_SUP_FX_RESET_CTRL | TWIP_SUP_FX_TRACK_START;
}

static uint32_t a_track(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  track_start(s, x);
  return a_cmd(s, x) | TWIP_SUP_FX_TRACK_START;
}

static uint32_t a_manual_from_idle(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  return a_cmd(s, x) | TWIP_SUP_FX_RESET_CTRL;
}

static uint32_t a_fs_hold(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  (void)x;
  if (s->fs_stage == TWIP_FS_NONE) {
    s->fs_stage = TWIP_FS_HOLD;
    s->n_fs_holds++;
  }
  return 0u;
}

static uint32_t a_fs_hold_from_motion(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  brake_from_commands(s, x); /* stop in place, braking along the ramp */
  return a_fs_hold(s, x);
}

static uint32_t a_fs_stop(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  (void)x;
  s->fs_stage = TWIP_FS_STOP;
  s->n_fs_stops++;
  return 0u;
}

static uint32_t a_fs_back(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  (void)x;
  s->fs_stage = TWIP_FS_NONE; /* link back; the vehicle stays in BALANCE until commanded */
  return 0u;
}

/* Start BRAKING: from TRACK/MANUAL the commands in force start the ramp; from
 * BALANCE the ramp already running continues. */
static void brake_start(twip_supervisor_t *s, const twip_sup_ctx_t *x, uint8_t cause)
{
  if (s->state == TWIP_SUP_TRACK || s->state == TWIP_SUP_MANUAL) {
    brake_from_commands(s, x);
  }
  s->brake_zero_ticks = 0u;
  s->brake_cause = cause;
}

static uint32_t a_brake_batt(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  brake_start(s, x, batt_reason(s));
  return 0u;
}

static uint32_t a_oc_latch(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  (void)x;
  s->oc_latched = true;
  s->brake_cause = TWIP_REASON_MOTOR_OVERCURRENT;
  return 0u;
}

static uint32_t a_brake_oc(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  brake_start(s, x, TWIP_REASON_MOTOR_OVERCURRENT);
  return a_oc_latch(s, x);
}

static uint32_t a_oc_disarm(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  (void)a_oc_latch(s, x);
  s->notices = (uint8_t)(s->notices | TWIP_SUP_NOTE_BRAKE_DISARM);
  return a_disarm(s, x);
}

static uint32_t a_power_disarm(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  s->notices = (uint8_t)(s->notices | TWIP_SUP_NOTE_BRAKE_DISARM);
  return a_disarm(s, x);
}

/* A tick fault in TRACK / MANUAL: stop in place along the brake ramp. */
static uint32_t a_tick_hold(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  brake_from_commands(s, x);
  return 0u;
}

/* ---- guard and action ids -> functions (a switch, not function pointers: the
 * tick's call graph stays static, docs/target.md) ------------------------------ */
static uint8_t run_guard(uint8_t g, const twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  switch (g) {
  case TWIP_SUP_G_NONE: return TWIP_REASON_NONE;
  case TWIP_SUP_G_PREARM: return g_prearm(s, x);
  case TWIP_SUP_G_NOT_ARMED: return g_not_armed(s, x);
  case TWIP_SUP_G_MANUAL: return g_manual(s, x);
  case TWIP_SUP_G_TRACK: return g_track(s, x);
  case TWIP_SUP_G_BRAKING: return g_braking(s, x);
  case TWIP_SUP_G_BATT_HOLD: return g_batt_hold(s, x);
  case TWIP_SUP_G_BATT_DISARM: return g_batt_disarm(s, x);
  default: return TWIP_REASON_INTERNAL;
  }
}

static uint32_t run_action(uint8_t a, twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  switch (a) {
  case TWIP_SUP_A_CMD: return a_cmd(s, x);
  case TWIP_SUP_A_ARM: return a_arm(s, x);
  case TWIP_SUP_A_DISARM: return a_disarm(s, x);
  case TWIP_SUP_A_BALANCE_FROM_IDLE: return a_balance_from_idle(s, x);
  case TWIP_SUP_A_BALANCE_FROM_MOTION: return a_balance_from_motion(s, x);
  case TWIP_SUP_A_TRACK_FROM_IDLE: return a_track_from_idle(s, x);
  case TWIP_SUP_A_TRACK: return a_track(s, x);
  case TWIP_SUP_A_MANUAL_FROM_IDLE: return a_manual_from_idle(s, x);
  case TWIP_SUP_A_FS_HOLD: return a_fs_hold(s, x);
  case TWIP_SUP_A_FS_HOLD_FROM_MOTION: return a_fs_hold_from_motion(s, x);
  case TWIP_SUP_A_FS_STOP: return a_fs_stop(s, x);
  case TWIP_SUP_A_FS_BACK: return a_fs_back(s, x);
  case TWIP_SUP_A_BRAKE_BATT: return a_brake_batt(s, x);
  case TWIP_SUP_A_OC_LATCH: return a_oc_latch(s, x);
  case TWIP_SUP_A_BRAKE_OC: return a_brake_oc(s, x);
  case TWIP_SUP_A_OC_DISARM: return a_oc_disarm(s, x);
  case TWIP_SUP_A_POWER_DISARM: return a_power_disarm(s, x);
  case TWIP_SUP_A_TICK_HOLD: return a_tick_hold(s, x);
  default: return 0u;
  }
}

#if TWIP_PARAM_DOCS
static const char *const k_guard_names[TWIP_SUP_N_GUARDS] = {"-", "prearm", "not_armed", "manual", "track", "braking", "batt_hold", "batt_disarm"};
static const char *const k_action_names[TWIP_SUP_N_ACTIONS] = {"-", "cmd", "arm", "disarm", "balance_from_idle", "balance_from_motion", "track_from_idle", "track", "manual_from_idle", "fs_hold", "fs_hold_from_motion", "fs_stop", "fs_back", "brake_batt", "oc_latch", "brake_oc", "oc_disarm", "power_disarm", "tick_hold"};
#endif

/* ---- the transition table ---------------------------------------------------
 * One row per line (tools/supervisor_table.py reads them for docs/firmware.md):
 * {from states, event, guard, to, action}. The first row whose from-set holds
 * the state, whose event matches and whose guard passes is taken. */
#define ROW(from, ev, guard, to, action)                                                   \
  {(uint16_t)(from), (uint8_t)(ev), (uint8_t)TWIP_SUP_##guard, (uint8_t)(to),               \
   (uint8_t)TWIP_SUP_##action}
static const twip_sup_row_t k_rows[] = {
  ROW(S_DISARMED_ALL, TWIP_SUP_EV_ARM, G_PREARM, TWIP_SUP_IDLE, A_ARM),
  ROW(S_ARMED_ALL, TWIP_SUP_EV_ARM, G_NONE, TWIP_SUP_SAME, A_CMD),
  ROW(S_ARMED_ALL, TWIP_SUP_EV_DISARM, G_NONE, TWIP_SUP_DISARMED, A_DISARM),
  ROW(S_DISARMED_ALL, TWIP_SUP_EV_DISARM, G_NONE, TWIP_SUP_SAME, A_DISARM),
  ROW(S_DISARMED_ALL, TWIP_SUP_EV_MODE_IDLE, G_NONE, TWIP_SUP_SAME, A_CMD),
  ROW(S_ARMED_ALL, TWIP_SUP_EV_MODE_IDLE, G_NONE, TWIP_SUP_IDLE, A_CMD),
  ROW(S_DISARMED_ALL, TWIP_SUP_EV_MODE_BALANCE, G_NOT_ARMED, TWIP_SUP_SAME, A_NONE),
  ROW(S(TWIP_SUP_IDLE), TWIP_SUP_EV_MODE_BALANCE, G_NONE, TWIP_SUP_BALANCE, A_BALANCE_FROM_IDLE),
  ROW(S(TWIP_SUP_BALANCE), TWIP_SUP_EV_MODE_BALANCE, G_NONE, TWIP_SUP_SAME, A_CMD),
  ROW(S(TWIP_SUP_TRACK) | S(TWIP_SUP_MANUAL), TWIP_SUP_EV_MODE_BALANCE, G_NONE, TWIP_SUP_BALANCE, A_BALANCE_FROM_MOTION),
  ROW(S(TWIP_SUP_BRAKING), TWIP_SUP_EV_MODE_BALANCE, G_BRAKING, TWIP_SUP_SAME, A_NONE),
  ROW(S_DISARMED_ALL, TWIP_SUP_EV_MODE_TRACK, G_NOT_ARMED, TWIP_SUP_SAME, A_NONE),
  ROW(S(TWIP_SUP_IDLE), TWIP_SUP_EV_MODE_TRACK, G_TRACK, TWIP_SUP_TRACK, A_TRACK_FROM_IDLE),
  ROW(S(TWIP_SUP_BALANCE) | S(TWIP_SUP_MANUAL), TWIP_SUP_EV_MODE_TRACK, G_TRACK, TWIP_SUP_TRACK, A_TRACK),
  ROW(S(TWIP_SUP_TRACK), TWIP_SUP_EV_MODE_TRACK, G_TRACK, TWIP_SUP_SAME, A_CMD),
  ROW(S(TWIP_SUP_BRAKING), TWIP_SUP_EV_MODE_TRACK, G_BRAKING, TWIP_SUP_SAME, A_NONE),
  ROW(S_DISARMED_ALL, TWIP_SUP_EV_MODE_MANUAL, G_NOT_ARMED, TWIP_SUP_SAME, A_NONE),
  ROW(S(TWIP_SUP_IDLE), TWIP_SUP_EV_MODE_MANUAL, G_MANUAL, TWIP_SUP_MANUAL, A_MANUAL_FROM_IDLE),
  ROW(S(TWIP_SUP_BALANCE) | S(TWIP_SUP_TRACK), TWIP_SUP_EV_MODE_MANUAL, G_MANUAL, TWIP_SUP_MANUAL, A_CMD),
  ROW(S(TWIP_SUP_MANUAL), TWIP_SUP_EV_MODE_MANUAL, G_MANUAL, TWIP_SUP_SAME, A_CMD),
  ROW(S(TWIP_SUP_BRAKING), TWIP_SUP_EV_MODE_MANUAL, G_BRAKING, TWIP_SUP_SAME, A_NONE),
  ROW(S(TWIP_SUP_TRACK) | S(TWIP_SUP_MANUAL), TWIP_SUP_EV_GCS_LOST, G_NONE, TWIP_SUP_BALANCE, A_FS_HOLD_FROM_MOTION),
  ROW(S(TWIP_SUP_IDLE) | S(TWIP_SUP_BALANCE) | S(TWIP_SUP_BRAKING), TWIP_SUP_EV_GCS_LOST, G_NONE, TWIP_SUP_SAME, A_FS_HOLD),
  ROW(S_ARMED_ALL, TWIP_SUP_EV_GCS_STOP, G_NONE, TWIP_SUP_SAME, A_FS_STOP),
  ROW(S_ARMED_ALL, TWIP_SUP_EV_GCS_BACK, G_NONE, TWIP_SUP_SAME, A_FS_BACK),
  ROW(S_ARMED_ALL, TWIP_SUP_EV_IMU_FAULT, G_NONE, TWIP_SUP_IMU_FS, A_DISARM),
  ROW(S(TWIP_SUP_BALANCE) | S(TWIP_SUP_TRACK) | S(TWIP_SUP_MANUAL) | S(TWIP_SUP_BRAKING), TWIP_SUP_EV_TIP, G_NONE, TWIP_SUP_TIPPED, A_DISARM),
  ROW(S(TWIP_SUP_TRACK) | S(TWIP_SUP_MANUAL), TWIP_SUP_EV_BATT_LOW, G_BATT_HOLD, TWIP_SUP_BALANCE, A_BALANCE_FROM_MOTION),
  ROW(S(TWIP_SUP_IDLE), TWIP_SUP_EV_BATT_LOW, G_BATT_DISARM, TWIP_SUP_DISARMED, A_POWER_DISARM),
  ROW(S(TWIP_SUP_BALANCE) | S(TWIP_SUP_TRACK) | S(TWIP_SUP_MANUAL), TWIP_SUP_EV_BATT_LOW, G_BATT_DISARM, TWIP_SUP_BRAKING, A_BRAKE_BATT),
  ROW(S(TWIP_SUP_TRACK) | S(TWIP_SUP_MANUAL), TWIP_SUP_EV_BATT_CRIT, G_BATT_HOLD, TWIP_SUP_BALANCE, A_BALANCE_FROM_MOTION),
  ROW(S(TWIP_SUP_IDLE), TWIP_SUP_EV_BATT_CRIT, G_BATT_DISARM, TWIP_SUP_DISARMED, A_POWER_DISARM),
  ROW(S(TWIP_SUP_BALANCE) | S(TWIP_SUP_TRACK) | S(TWIP_SUP_MANUAL), TWIP_SUP_EV_BATT_CRIT, G_BATT_DISARM, TWIP_SUP_BRAKING, A_BRAKE_BATT),
  ROW(S(TWIP_SUP_IDLE), TWIP_SUP_EV_OVERCURRENT, G_NONE, TWIP_SUP_DISARMED, A_OC_DISARM),
  ROW(S(TWIP_SUP_BALANCE) | S(TWIP_SUP_TRACK) | S(TWIP_SUP_MANUAL), TWIP_SUP_EV_OVERCURRENT, G_NONE, TWIP_SUP_BRAKING, A_BRAKE_OC),
  ROW(S(TWIP_SUP_BRAKING), TWIP_SUP_EV_OVERCURRENT, G_NONE, TWIP_SUP_SAME, A_OC_LATCH),
  ROW(S(TWIP_SUP_BRAKING), TWIP_SUP_EV_STOPPED, G_NONE, TWIP_SUP_DISARMED, A_POWER_DISARM),
  ROW(S(TWIP_SUP_TRACK) | S(TWIP_SUP_MANUAL), TWIP_SUP_EV_TICK_FAULT, G_NONE, TWIP_SUP_BALANCE, A_TICK_HOLD),
  ROW(S(TWIP_SUP_IDLE) | S(TWIP_SUP_BALANCE) | S(TWIP_SUP_BRAKING), TWIP_SUP_EV_TICK_FAULT, G_NONE, TWIP_SUP_SAME, A_NONE),
};
#define N_ROWS ((uint32_t)(sizeof k_rows / sizeof k_rows[0]))
_Static_assert(sizeof k_rows / sizeof k_rows[0] < (size_t)TWIP_SUP_IGNORED, "a row index fits last_row");

const twip_sup_row_t *twip_supervisor_table(uint32_t *n_rows)
{
  if (n_rows != NULL) {
    *n_rows = N_ROWS;
  }
  return k_rows;
}

const char *twip_supervisor_state_name(uint8_t state)
{
#if TWIP_PARAM_DOCS
  return (state < (uint8_t)TWIP_SUP_N_STATES) ? k_state_names[state] : "?";
#else
  (void)state;
  return "";
#endif
}

const char *twip_supervisor_event_name(uint8_t event)
{
#if TWIP_PARAM_DOCS
  return (event < (uint8_t)TWIP_SUP_N_EVENTS) ? k_event_names[event] : "?";
#else
  (void)event;
  return "";
#endif
}

const char *twip_supervisor_guard_name(uint8_t guard)
{
#if TWIP_PARAM_DOCS
  return (guard < (uint8_t)TWIP_SUP_N_GUARDS) ? k_guard_names[guard] : "?";
#else
  (void)guard;
  return "";
#endif
}

const char *twip_supervisor_action_name(uint8_t action)
{
#if TWIP_PARAM_DOCS
  return (action < (uint8_t)TWIP_SUP_N_ACTIONS) ? k_action_names[action] : "?";
#else
  (void)action;
  return "";
#endif
}

/* ---- configuration ----------------------------------------------------------- */
/* The float settings and their ranges (lo, hi; hi < 0: at most tip_angle_rad). */
typedef struct {
  uint16_t off;
  float lo;
  float hi;
} frange_t;
#define FR(field, lo, hi) {(uint16_t)offsetof(twip_supervisor_cfg_t, field), lo, hi}
static const frange_t k_franges[] = {
  FR(dt_s, 0.001f, 0.01f),           FR(tip_angle_rad, 1.0e-6f, 1.5f),
  FR(arm_max_tilt_rad, 0.0f, -1.0f), FR(stop_decel_mps2, 0.05f, 10.0f),
  FR(stop_wdecel_radps2, 0.1f, 50.0f), FR(batt_low_v, 0.0f, 60.0f),
  FR(batt_crt_v, 0.0f, 60.0f),       FR(batt_low_timer_s, 0.0f, 120.0f),
  FR(batt_filt_tau_s, 0.0f, 60.0f),  FR(oc_limit_a, 0.0f, 100.0f),
  FR(oc_time_s, 0.0f, 60.0f),        FR(stopped_v_mps, 0.0f, 2.0f),
  FR(brake_timeout_s, 0.0f, 60.0f),
};

twip_status_t twip_supervisor_cfg_check(const twip_supervisor_cfg_t *c)
{
  if (c == NULL) {
    return TWIP_ERR_NULL;
  }
  twip_status_t st = TWIP_OK;
  for (uint32_t i = 0; i < (uint32_t)(sizeof k_franges / sizeof k_franges[0]); i++) {
    const frange_t *r = &k_franges[i];
    float v;
    memcpy(&v, (const unsigned char *)c + r->off, sizeof v);
    const float hi = (r->hi < 0.0f) ? c->tip_angle_rad : r->hi;
    if (!twip_finite(v)) {
      return TWIP_ERR_NAN;
    }
    if (v < r->lo || v > hi) {
      st = TWIP_ERR_RANGE;
    }
  }
  if (c->fs_hold_ticks == 0u || c->fs_stop_ticks < c->fs_hold_ticks ||
      c->batt_fs_low_act > (uint8_t)TWIP_BATT_ACT_DISARM ||
      c->batt_fs_crt_act > (uint8_t)TWIP_BATT_ACT_DISARM ||
      /* the critical threshold lies below the low one when both are on */
      (c->batt_low_v > 0.0f && c->batt_crt_v > 0.0f && !(c->batt_crt_v < c->batt_low_v))) {
    st = TWIP_ERR_RANGE;
  }
  return st;
}

twip_status_t twip_supervisor_init(twip_supervisor_t *s, const twip_supervisor_cfg_t *cfg)
{
  if (s == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  const twip_status_t st = twip_supervisor_cfg_check(cfg);
  if (st != TWIP_OK) {
    return st;
  }
  const twip_supervisor_t zero = {0};
  *s = zero;
  s->cfg = *cfg;
  s->state = TWIP_SUP_DISARMED;
  s->fs_stage = TWIP_FS_NONE;
  s->batt_stage = TWIP_BATT_OK;
  s->vbatt_in_v = NAN;
  s->i_in_a[0] = NAN;
  s->i_in_a[1] = NAN;
  s->vbatt_filt_v = NAN;
  s->last_event = TWIP_SUP_IGNORED;
  s->last_row = TWIP_SUP_IGNORED;
  return TWIP_OK;
}

twip_status_t twip_supervisor_set_cfg(twip_supervisor_t *s, const twip_supervisor_cfg_t *cfg)
{
  if (s == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  const twip_status_t st = twip_supervisor_cfg_check(cfg);
  if (st == TWIP_OK) {
    s->cfg = *cfg;
  }
  return st;
}

/* ---- dispatch ------------------------------------------------------------------ */
/* The row dispatch would take (NULL if none); *why: the first refusal. */
static const twip_sup_row_t *find_row(const twip_supervisor_t *s, const twip_sup_ctx_t *x,
                                      uint8_t event, uint8_t *why)
{
  *why = TWIP_SUP_IGNORED;
  const uint16_t here = S(s->state);
  for (uint32_t i = 0; i < N_ROWS; i++) {
    const twip_sup_row_t *r = &k_rows[i];
    if (r->event != event || (r->from_mask & here) == 0u) {
      continue;
    }
    const uint8_t g = run_guard(r->guard, s, x);
    if (g == TWIP_REASON_NONE) {
      *why = TWIP_REASON_NONE;
      return r;
    }
    if (*why == TWIP_SUP_IGNORED) {
      *why = g;
    }
  }
  return NULL;
}

uint8_t twip_supervisor_dispatch(twip_supervisor_t *s, const twip_sup_ctx_t *x, uint8_t event,
                                 uint32_t *fx)
{
  if (fx != NULL) {
    *fx = 0u;
  }
  if (s == NULL || x == NULL || event >= (uint8_t)TWIP_SUP_N_EVENTS ||
      s->state >= (uint8_t)TWIP_SUP_N_STATES) {
    return TWIP_REASON_INTERNAL;
  }
  uint8_t why = TWIP_SUP_IGNORED;
  const twip_sup_row_t *r = find_row(s, x, event, &why);
  s->last_event = event;
  s->last_reason = why;
  s->last_row = (r != NULL) ? (uint8_t)(r - k_rows) : (uint8_t)TWIP_SUP_IGNORED;
  if (r == NULL) {
    if (why != TWIP_SUP_IGNORED) {
      s->n_refused++;
    }
    return why;
  }
  const uint32_t e = run_action(r->action, s, x);
  if (r->to != TWIP_SUP_SAME) {
    s->state = r->to;
  }
  s->n_transitions++;
  if (fx != NULL) {
    *fx = e;
  }
  return TWIP_REASON_NONE;
}

uint8_t twip_supervisor_check(const twip_supervisor_t *s, const twip_sup_ctx_t *x, uint8_t event)
{
  if (s == NULL || x == NULL || event >= (uint8_t)TWIP_SUP_N_EVENTS ||
      s->state >= (uint8_t)TWIP_SUP_N_STATES) {
    return TWIP_REASON_INTERNAL;
  }
  uint8_t why = TWIP_SUP_IGNORED;
  (void)find_row(s, x, event, &why);
  return why;
}

uint8_t twip_supervisor_prearm(const twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  if (s == NULL || x == NULL) {
    return TWIP_REASON_INTERNAL;
  }
  return g_prearm(s, x);
}

/* ---- per-tick monitors ------------------------------------------------------------ */
void twip_supervisor_gcs_tick(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  if (s == NULL || x == NULL || !x->gcs_seen || !is_armed_state(s->state)) {
    return;
  }
  if (x->gcs_age_ticks < s->cfg.fs_hold_ticks) {
    if (s->fs_stage == TWIP_FS_HOLD) {
      (void)twip_supervisor_dispatch(s, x, TWIP_SUP_EV_GCS_BACK, NULL);
    }
    return;
  }
  (void)twip_supervisor_dispatch(s, x, TWIP_SUP_EV_GCS_LOST, NULL);
  if (s->fs_stage != TWIP_FS_STOP && x->gcs_age_ticks >= s->cfg.fs_stop_ticks) {
    (void)twip_supervisor_dispatch(s, x, TWIP_SUP_EV_GCS_STOP, NULL);
  }
}

void twip_supervisor_tick_fault(twip_supervisor_t *s, const twip_sup_ctx_t *x, uint8_t tick_event)
{
  if (s == NULL || x == NULL) {
    return;
  }
  const uint8_t note = (tick_event == 1u)   ? (uint8_t)TWIP_SUP_NOTE_TICK_STALL
                       : (tick_event == 2u) ? (uint8_t)TWIP_SUP_NOTE_TICK_JUMP
                       : (tick_event == 3u) ? (uint8_t)TWIP_SUP_NOTE_TICK_BACK
                                            : 0u;
  if (note == 0u) {
    return;
  }
  s->notices = (uint8_t)(s->notices | note);
  (void)twip_supervisor_dispatch(s, x, TWIP_SUP_EV_TICK_FAULT, NULL); /* ignored disarmed */
}

void twip_supervisor_imu_tick(twip_supervisor_t *s, const twip_sup_ctx_t *x, bool imu_good)
{
  if (s == NULL) {
    return;
  }
  if (imu_good) {
    s->imu_fail_run = 0u;
    return;
  }
  if (x == NULL) {
    return;
  }
  if (s->imu_fail_run < UINT16_MAX) {
    s->imu_fail_run++;
  }
  if (s->imu_fail_run > s->cfg.imu_fault_ticks) {
    (void)twip_supervisor_dispatch(s, x, TWIP_SUP_EV_IMU_FAULT, NULL); /* ignored disarmed */
  }
}

/* A battery voltage or current the supervisor accepts (NaN: unknown). */
#define VBATT_MAX_V 100.0f
#define CURRENT_MAX_A 1000.0f

twip_status_t twip_supervisor_set_power(twip_supervisor_t *s, float vbatt_v, float i_left_a,
                                        float i_right_a)
{
  if (s == NULL) {
    return TWIP_ERR_NULL;
  }
  if (isnan(vbatt_v) && isnan(i_left_a) && isnan(i_right_a)) { /* the common case: nothing known */
    s->vbatt_in_v = NAN;
    s->i_in_a[0] = NAN;
    s->i_in_a[1] = NAN;
    s->n_power_unknown += 3u;
    return TWIP_OK;
  }
  const float in[3] = {vbatt_v, i_left_a, i_right_a};
  float *const dst[3] = {&s->vbatt_in_v, &s->i_in_a[0], &s->i_in_a[1]};
  for (uint32_t k = 0; k < 3u; k++) {
    const float v = in[k];
    const float lo = (k == 0u) ? 0.0f : -CURRENT_MAX_A;
    const float hi = (k == 0u) ? VBATT_MAX_V : CURRENT_MAX_A;
    *dst[k] = NAN;
    if (isnan(v)) {
      s->n_power_unknown++; /* no information */
    } else if (!twip_finite(v) || v < lo || v > hi) {
      s->n_power_invalid++;
    } else {
      *dst[k] = v;
    }
  }
  return TWIP_OK;
}

/* A time in ticks, to the nearest tick. */
static uint32_t ticks_of(const twip_supervisor_cfg_t *c, float t_s)
{
  return (uint32_t)(t_s / c->dt_s + 0.5f);
}

static void overcurrent_tick(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  if (s->cfg.oc_limit_a <= 0.0f || !is_armed_state(s->state)) {
    s->oc_ticks[0] = 0u;
    s->oc_ticks[1] = 0u;
    return;
  }
  const uint32_t limit = ticks_of(&s->cfg, s->cfg.oc_time_s);
  bool trip = false;
  for (uint32_t k = 0; k < 2u; k++) {
    const float i = s->i_in_a[k];
    if (isnan(i)) {
      continue; /* no information: the timer holds */
    }
    if (fabsf(i) > s->cfg.oc_limit_a) {
      if (s->oc_ticks[k] < UINT32_MAX) {
        s->oc_ticks[k]++;
      }
      if (s->oc_ticks[k] == limit + 1u) { /* above for longer than SAFE_OC_TIME: once */
        trip = true;
      }
    } else {
      s->oc_ticks[k] = 0u;
    }
  }
  if (trip) {
    s->n_overcurrent++;
    s->notices = (uint8_t)(s->notices | TWIP_SUP_NOTE_OVERCURRENT);
    (void)twip_supervisor_dispatch(s, x, TWIP_SUP_EV_OVERCURRENT, NULL);
  }
}

static void battery_tick(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  const twip_supervisor_cfg_t *c = &s->cfg;
  const float v = s->vbatt_in_v;
  if (isnan(v)) {
    return; /* no information: the filter and the timers hold */
  }
  const float dt = c->dt_s;
  if (isnan(s->vbatt_filt_v)) {
    s->vbatt_filt_v = v;
  } else {
    s->vbatt_filt_v += (v - s->vbatt_filt_v) * (dt / (c->batt_filt_tau_s + dt));
  }
  const float f = s->vbatt_filt_v;
  const bool low = c->batt_low_v > 0.0f && f < c->batt_low_v;
  const bool crt = c->batt_crt_v > 0.0f && f < c->batt_crt_v;
  const uint32_t limit = ticks_of(c, c->batt_low_timer_s);
  s->batt_low_ticks = low ? s->batt_low_ticks + (s->batt_low_ticks < UINT32_MAX ? 1u : 0u) : 0u;
  s->batt_crt_ticks = crt ? s->batt_crt_ticks + (s->batt_crt_ticks < UINT32_MAX ? 1u : 0u) : 0u;
  if (s->batt_stage < TWIP_BATT_CRITICAL && crt && s->batt_crt_ticks >= limit) {
    s->batt_stage = TWIP_BATT_CRITICAL;
    s->n_batt_crit++;
    s->notices = (uint8_t)(s->notices | TWIP_SUP_NOTE_BATT_CRIT);
    (void)twip_supervisor_dispatch(s, x, TWIP_SUP_EV_BATT_CRIT, NULL);
  } else if (s->batt_stage < TWIP_BATT_LOW && low && s->batt_low_ticks >= limit) {
    s->batt_stage = TWIP_BATT_LOW;
    s->n_batt_low++;
    s->notices = (uint8_t)(s->notices | TWIP_SUP_NOTE_BATT_LOW);
    (void)twip_supervisor_dispatch(s, x, TWIP_SUP_EV_BATT_LOW, NULL);
  }
  /* the stage is latched while armed; disarmed, a voltage back above the
   * thresholds for BATT_LOW_TIMER (a charged pack) clears it */
  if (s->batt_stage != TWIP_BATT_OK && !is_armed_state(s->state) && !low && !crt) {
    s->batt_ok_ticks++;
    if (s->batt_ok_ticks >= limit) {
      s->batt_stage = TWIP_BATT_OK;
      s->batt_ok_ticks = 0u;
    }
  } else {
    s->batt_ok_ticks = 0u;
  }
}

static void braking_tick(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  if (s->state != TWIP_SUP_BRAKING || s->brake_v_mps != 0.0f || s->brake_w_radps != 0.0f) {
    return;
  }
  if (s->brake_zero_ticks < UINT32_MAX) {
    s->brake_zero_ticks++;
  }
  if (fabsf(x->v_mps) <= s->cfg.stopped_v_mps ||
      s->brake_zero_ticks >= ticks_of(&s->cfg, s->cfg.brake_timeout_s)) {
    (void)twip_supervisor_dispatch(s, x, TWIP_SUP_EV_STOPPED, NULL);
  }
}

void twip_supervisor_tick(twip_supervisor_t *s, const twip_sup_ctx_t *x)
{
  if (s == NULL || x == NULL) {
    return;
  }
  if (is_armed_state(s->state) && s->state != TWIP_SUP_IDLE &&
      fabsf(x->theta_rad) > s->cfg.tip_angle_rad) {
    (void)twip_supervisor_dispatch(s, x, TWIP_SUP_EV_TIP, NULL);
  }
  overcurrent_tick(s, x);
  battery_tick(s, x);
  braking_tick(s, x);
}

/* Move v toward 0 by at most step. */
static float toward_zero(float v, float step)
{
  if (v > step) {
    return v - step;
  }
  if (v < -step) {
    return v + step;
  }
  return 0.0f;
}

twip_status_t twip_supervisor_brake_cmd(twip_supervisor_t *s, float *v_mps, float *w_radps)
{
  if (s == NULL || v_mps == NULL || w_radps == NULL) {
    return TWIP_ERR_NULL;
  }
  *v_mps = s->brake_v_mps;
  *w_radps = s->brake_w_radps;
  const float dt = s->cfg.dt_s;
  s->brake_v_mps = toward_zero(s->brake_v_mps, s->cfg.stop_decel_mps2 * dt);
  s->brake_w_radps = toward_zero(s->brake_w_radps, s->cfg.stop_wdecel_radps2 * dt);
  return TWIP_OK;
}

/* ---- getters --------------------------------------------------------------------- */
uint8_t twip_supervisor_state(const twip_supervisor_t *s)
{
  return (s != NULL) ? s->state : (uint8_t)TWIP_SUP_DISARMED;
}

uint8_t twip_supervisor_mode(const twip_supervisor_t *s)
{
  switch (twip_supervisor_state(s)) {
  case TWIP_SUP_BALANCE:
  case TWIP_SUP_BRAKING: return TWIP_MODE_BALANCE;
  case TWIP_SUP_TRACK: return TWIP_MODE_TRACK;
  case TWIP_SUP_MANUAL: return TWIP_MODE_MANUAL;
  default: return TWIP_MODE_IDLE;
  }
}

bool twip_supervisor_armed(const twip_supervisor_t *s)
{
  return (s != NULL) && is_armed_state(s->state);
}

uint8_t twip_supervisor_gcs_stage(const twip_supervisor_t *s)
{
  return (s != NULL) ? s->fs_stage : (uint8_t)TWIP_FS_NONE;
}

uint8_t twip_supervisor_batt_stage(const twip_supervisor_t *s)
{
  return (s != NULL) ? s->batt_stage : (uint8_t)TWIP_BATT_OK;
}

bool twip_supervisor_tip_latched(const twip_supervisor_t *s)
{
  return (s != NULL) && s->state == TWIP_SUP_TIPPED;
}

bool twip_supervisor_imu_failsafe(const twip_supervisor_t *s)
{
  return (s != NULL) && s->state == TWIP_SUP_IMU_FS;
}

uint16_t twip_supervisor_imu_fail_run(const twip_supervisor_t *s)
{
  return (s != NULL) ? s->imu_fail_run : 0u;
}

uint32_t twip_supervisor_track_start_tick(const twip_supervisor_t *s)
{
  return (s != NULL) ? s->track_start_tick : 0u;
}

float twip_supervisor_vbatt_v(const twip_supervisor_t *s)
{
  return (s != NULL) ? s->vbatt_filt_v : NAN;
}

bool twip_supervisor_critical(const twip_supervisor_t *s)
{
  if (s == NULL) {
    return false;
  }
  return s->fs_stage != TWIP_FS_NONE || s->state == TWIP_SUP_TIPPED || s->state == TWIP_SUP_IMU_FS ||
         s->state == TWIP_SUP_BRAKING || s->batt_stage != TWIP_BATT_OK || s->oc_latched;
}

uint32_t twip_supervisor_flags(const twip_supervisor_t *s)
{
  if (s == NULL) {
    return 0u;
  }
  uint32_t f = 0u;
  if (is_armed_state(s->state)) {
    f |= TWIP_FLAG_ARMED;
  }
  if (s->state == TWIP_SUP_TIPPED) {
    f |= TWIP_FLAG_TIP_LATCHED;
  }
  if (s->state == TWIP_SUP_IMU_FS) {
    f |= TWIP_FLAG_IMU_FAILSAFE;
  }
  if (s->fs_stage != TWIP_FS_NONE) {
    f |= TWIP_FLAG_GCS_FAILSAFE;
  }
  if (s->batt_stage != TWIP_BATT_OK) {
    f |= TWIP_FLAG_BATT_LOW;
  }
  if (s->batt_stage == TWIP_BATT_CRITICAL) {
    f |= TWIP_FLAG_BATT_CRITICAL;
  }
  if (s->oc_latched) {
    f |= TWIP_FLAG_OVERCURRENT;
  }
  if (s->state == TWIP_SUP_BRAKING) {
    f |= TWIP_FLAG_BRAKING;
  }
  return f;
}

uint8_t twip_supervisor_take_notices(twip_supervisor_t *s)
{
  if (s == NULL) {
    return 0u;
  }
  const uint8_t n = s->notices;
  s->notices = 0u;
  return n;
}
