/**
 * @file supervisor.h
 * @brief The vehicle supervisor: arming, modes, failsafes, tip-over, the
 *        brake ramp, battery and motor-overcurrent protection, as one
 *        table-driven state machine (docs/firmware.md, "The supervisor").
 *
 * The supervisor decides what the vehicle may do; it owns the armed state,
 * the operating mode, the latches (tip-over, IMU failsafe, motor
 * overcurrent), the ground-station (GCS) failsafe stage, the battery stage
 * and the brake ramp. Every change of state goes through one const
 * transition table (supervisor.c: k_rows), rows of
 *   {set of from-states, event, guard, to-state, action};
 * twip_supervisor_dispatch() takes the first row whose from-set holds the
 * current state, whose event matches and whose guard passes. A guard that
 * refuses gives a reason (twip_reason_t, the dialect's TWIP_CMD_REASON); an
 * event no row handles is ignored (TWIP_SUP_IGNORED).
 *
 * The supervisor reads nothing of the firmware object: what a guard needs
 * (the attitude, the IMU start-up state, the GCS heartbeat age, ...) comes in
 * a twip_sup_ctx_t the caller fills (twip.c), and what an action needs done
 * outside the supervisor (the controller reset) comes back as effect bits.
 *
 * Battery and motor currents: twip_supervisor_set_power() once per tick with
 * the battery voltage and the two wheel-current estimates; NaN means "no
 * information" (counted in n_power_unknown, never a failsafe).
 */
#ifndef TWIP_SUPERVISOR_H
#define TWIP_SUPERVISOR_H

#include "twip/common.h"

/** Supervisor states. The MAVLink mode (twip_mode_t) and the armed flag are
 *  functions of the state (twip_supervisor_mode, twip_supervisor_armed). */
typedef enum {
  TWIP_SUP_DISARMED = 0, /**< not armed, mode IDLE */
  TWIP_SUP_TIPPED = 1,   /**< not armed: cut off by a tip-over (latched until an accepted arm) */
  TWIP_SUP_IMU_FS = 2,   /**< not armed: cut off by consecutive IMU failures (latched until an accepted arm) */
  TWIP_SUP_IDLE = 3,     /**< armed, mode IDLE: torques zero */
  TWIP_SUP_BALANCE = 4,  /**< armed, mode BALANCE: balance in place along the brake ramp */
  TWIP_SUP_TRACK = 5,    /**< armed, mode TRACK */
  TWIP_SUP_MANUAL = 6,   /**< armed, mode MANUAL */
  TWIP_SUP_BRAKING = 7,  /**< armed, mode BALANCE: brake ramp to a standstill, then disarm (battery / overcurrent) */
  TWIP_SUP_N_STATES = 8
} twip_sup_state_t;

/** Events. */
typedef enum {
  TWIP_SUP_EV_ARM = 0,          /**< arm request */
  TWIP_SUP_EV_DISARM = 1,       /**< disarm request */
  TWIP_SUP_EV_MODE_IDLE = 2,    /**< mode request IDLE */
  TWIP_SUP_EV_MODE_BALANCE = 3, /**< mode request BALANCE */
  TWIP_SUP_EV_MODE_TRACK = 4,   /**< mode request TRACK */
  TWIP_SUP_EV_MODE_MANUAL = 5,  /**< mode request MANUAL */
  TWIP_SUP_EV_GCS_LOST = 6,     /**< GCS heartbeat older than FS_GCS_HOLD_S (every tick while lost) */
  TWIP_SUP_EV_GCS_STOP = 7,     /**< GCS heartbeat older than FS_GCS_STOP_S (once) */
  TWIP_SUP_EV_GCS_BACK = 8,     /**< GCS heartbeat fresh again while in the HOLD stage */
  TWIP_SUP_EV_IMU_FAULT = 9,    /**< more than SAFE_IMU_FAULT_N consecutive IMU failures */
  TWIP_SUP_EV_TIP = 10,         /**< |theta| > SAFE_TIP_RAD */
  TWIP_SUP_EV_BATT_LOW = 11,    /**< filtered battery voltage below BATT_LOW_VOLT for BATT_LOW_TIMER */
  TWIP_SUP_EV_BATT_CRIT = 12,   /**< filtered battery voltage below BATT_CRT_VOLT for BATT_LOW_TIMER */
  TWIP_SUP_EV_OVERCURRENT = 13, /**< a wheel current above SAFE_OC_A for longer than SAFE_OC_TIME */
  TWIP_SUP_EV_STOPPED = 14,     /**< BRAKING: the ramp is at zero and the vehicle stopped (or SAFE_BRAKE_TMO) */
  TWIP_SUP_EV_TICK_FAULT = 15,  /**< the board's tick counter stalled, jumped or went back (tick.h) */
  TWIP_SUP_N_EVENTS = 16
} twip_sup_event_t;

/** GCS failsafe stage values are twip_fs_stage_t (link.h). */

/** Battery stage. */
typedef enum {
  TWIP_BATT_OK = 0,
  TWIP_BATT_LOW = 1,
  TWIP_BATT_CRITICAL = 2
} twip_batt_stage_t;

/** Battery failsafe actions (BATT_FS_LOW_ACT, BATT_FS_CRT_ACT). */
typedef enum {
  TWIP_BATT_ACT_NONE = 0,   /**< report only (flag, SYS_STATUS, STATUSTEXT) */
  TWIP_BATT_ACT_HOLD = 1,   /**< TRACK/MANUAL -> BALANCE (stop in place), motion modes refused */
  TWIP_BATT_ACT_DISARM = 2  /**< brake to a standstill, then disarm */
} twip_batt_act_t;

/** Effect bits an accepted transition asks the caller to carry out. */
enum {
  TWIP_SUP_FX_RESET_CTRL = 1u << 0, /**< reset the controller's integrators and adaptive gains */
  TWIP_SUP_FX_TRACK_START = 1u << 1 /**< the trajectory clock restarts (track_start_tick set) */
};

/** twip_supervisor_dispatch(): no row handled the event (nothing changed). */
enum { TWIP_SUP_IGNORED = 0xFF };

/** Notices for the link's STATUSTEXT (twip_supervisor_take_notices bits). */
enum {
  TWIP_SUP_NOTE_BATT_LOW = 1u << 0,
  TWIP_SUP_NOTE_BATT_CRIT = 1u << 1,
  TWIP_SUP_NOTE_OVERCURRENT = 1u << 2,
  TWIP_SUP_NOTE_BRAKE_DISARM = 1u << 3,
  TWIP_SUP_NOTE_TICK_STALL = 1u << 4, /**< a tick fault: the counter stalled (tick.h) */
  TWIP_SUP_NOTE_TICK_JUMP = 1u << 5,  /**< ... jumped forward beyond SAFE_TICK_GAP */
  TWIP_SUP_NOTE_TICK_BACK = 1u << 6   /**< ... went back */
};

/** Configuration. The first block is derived by twip.c from the top-level
 *  settings (SAFE_*, FS_GCS_*, SYS_RATE_HZ); the rest are parameters. */
typedef struct {
  float dt_s;                  /**< control period (1 / SYS_RATE_HZ) */
  float tip_angle_rad;         /**< SAFE_TIP_RAD */
  float arm_max_tilt_rad;      /**< SAFE_ARM_TILT */
  uint16_t imu_fault_ticks;    /**< SAFE_IMU_FAULT_N */
  float stop_decel_mps2;       /**< SAFE_STOP_DECEL: brake ramp of v_d */
  float stop_wdecel_radps2;    /**< SAFE_STOP_WDEC: brake ramp of w_d */
  uint32_t fs_hold_ticks;      /**< ceil(FS_GCS_HOLD_S x rate) */
  uint32_t fs_stop_ticks;      /**< ceil(FS_GCS_STOP_S x rate) */
  float batt_low_v;            /**< BATT_LOW_VOLT: low stage below this (0 off) */
  float batt_crt_v;            /**< BATT_CRT_VOLT: critical stage below this (0 off) */
  float batt_low_timer_s;      /**< BATT_LOW_TIMER: time below a threshold before the stage rises (and above it before it clears, disarmed) */
  float batt_filt_tau_s;       /**< BATT_FILT_TAU: time constant of the voltage low-pass */
  uint8_t batt_fs_low_act;     /**< BATT_FS_LOW_ACT: twip_batt_act_t */
  uint8_t batt_fs_crt_act;     /**< BATT_FS_CRT_ACT: twip_batt_act_t */
  float oc_limit_a;            /**< SAFE_OC_A: per-wheel |current| limit (0 off) */
  float oc_time_s;             /**< SAFE_OC_TIME: time above the limit before brake-and-disarm */
  float stopped_v_mps;         /**< SAFE_STOPPED_V: BRAKING ends (disarm) once |v| is below this */
  float brake_timeout_s;       /**< SAFE_BRAKE_TMO: ... or this long after the ramp reached zero */
} twip_supervisor_cfg_t;

/* Times (BATT_LOW_TIMER, SAFE_OC_TIME, SAFE_BRAKE_TMO) are counted in ticks:
 * t_s / dt_s rounded to the nearest tick. */

/** Defaults (a 3S pack: 3.5 V and 3.3 V per cell; 37D motor stall 5.5 A). */
extern const twip_supervisor_cfg_t twip_supervisor_cfg_default;

/** What the guards and actions see, filled by the caller for every call. */
typedef struct {
  uint32_t now_tick;      /**< tick the event belongs to */
  bool have_tick;         /**< a tick was stepped (now_tick is valid) */
  uint8_t boot_reason;    /**< the IMU start-up / calibration pre-arm check (twip_reason_t) */
  bool att_ready;         /**< attitude filter initialised */
  float theta_rad;        /**< tilt estimate */
  bool pos_valid;         /**< position confirmed by UWB (TRACK needs it) */
  bool uwb_cal_done;      /**< the stand's UWB range calibration is complete or not asked for (arming needs it) */
  bool gcs_seen;          /**< a GCS heartbeat was ever received */
  uint32_t gcs_age_ticks; /**< its age at now_tick */
  float v_ref_mps;        /**< the speed command in force (start of a brake ramp) */
  float w_ref_radps;      /**< the yaw-rate command in force */
  float v_mps;            /**< speed estimate (BRAKING's end) */
  bool tick_fault;        /**< a tick fault is active (tick.h): motion modes and arming refused */
} twip_sup_ctx_t;

/** The supervisor's state; caller-owned. */
typedef struct {
  twip_supervisor_cfg_t cfg;
  uint8_t state;            /**< twip_sup_state_t */
  uint8_t fs_stage;         /**< GCS failsafe stage, twip_fs_stage_t */
  uint8_t batt_stage;       /**< twip_batt_stage_t (latched while armed) */
  uint8_t brake_cause;      /**< why BRAKING: TWIP_REASON_BATTERY_* or TWIP_REASON_MOTOR_OVERCURRENT */
  bool oc_latched;          /**< a motor-overcurrent brake-and-disarm happened (until an accepted arm) */
  uint16_t imu_fail_run;    /**< consecutive IMU failures */
  uint32_t track_start_tick;/**< tick TRACK was entered (trajectory t = 0) */
  float brake_v_mps;        /**< BALANCE/BRAKING: speed command ramping down to 0 */
  float brake_w_radps;      /**< BALANCE/BRAKING: yaw-rate command ramping down to 0 */
  uint32_t brake_zero_ticks;/**< BRAKING: ticks since the ramp reached zero */
  float vbatt_in_v;         /**< last battery voltage given (NaN: unknown) */
  float i_in_a[2];          /**< last wheel currents given (NaN: unknown) */
  float vbatt_filt_v;       /**< low-passed battery voltage (NaN until a first value) */
  uint32_t batt_low_ticks;  /**< ticks the filtered voltage has been below BATT_LOW_VOLT */
  uint32_t batt_crt_ticks;  /**< ... below BATT_CRT_VOLT */
  uint32_t batt_ok_ticks;   /**< ... at or above BATT_LOW_VOLT (clears the stage while disarmed) */
  uint32_t oc_ticks[2];     /**< ticks each wheel has been above SAFE_OC_A */
  uint8_t notices;          /**< TWIP_SUP_NOTE_* not yet taken */
  uint8_t last_event;       /**< last event dispatched */
  uint8_t last_row;         /**< index of the table row it took (TWIP_SUP_IGNORED: none) */
  uint8_t last_reason;      /**< its guard's refusal (TWIP_REASON_NONE when accepted) */
  uint32_t n_fs_holds;      /**< times the GCS HOLD stage was entered */
  uint32_t n_fs_stops;      /**< times the GCS STOP stage was entered */
  uint32_t n_power_unknown; /**< set_power values that were NaN (no information) */
  uint32_t n_power_invalid; /**< set_power values refused (negative, infinite, absurd) */
  uint32_t n_batt_low;      /**< times the battery LOW stage was entered */
  uint32_t n_batt_crit;     /**< times the battery CRITICAL stage was entered */
  uint32_t n_overcurrent;   /**< motor-overcurrent events */
  uint32_t n_transitions;   /**< accepted transitions */
  uint32_t n_refused;       /**< events refused by a guard */
} twip_supervisor_t;

/** Guards of the transition table (supervisor.c; docs/firmware.md says what each checks). */
typedef enum {
  TWIP_SUP_G_NONE = 0, /**< always passes */
  TWIP_SUP_G_PREARM = 1,
  TWIP_SUP_G_NOT_ARMED = 2,
  TWIP_SUP_G_MANUAL = 3,
  TWIP_SUP_G_TRACK = 4,
  TWIP_SUP_G_BRAKING = 5,
  TWIP_SUP_G_BATT_HOLD = 6,
  TWIP_SUP_G_BATT_DISARM = 7,
  TWIP_SUP_N_GUARDS = 8
} twip_sup_guard_t;

/** Actions of the transition table (supervisor.c). */
typedef enum {
  TWIP_SUP_A_NONE = 0, /**< nothing */
  TWIP_SUP_A_CMD = 1,
  TWIP_SUP_A_ARM = 2,
  TWIP_SUP_A_DISARM = 3,
  TWIP_SUP_A_BALANCE_FROM_IDLE = 4,
  TWIP_SUP_A_BALANCE_FROM_MOTION = 5,
  TWIP_SUP_A_TRACK_FROM_IDLE = 6,
  TWIP_SUP_A_TRACK = 7,
  TWIP_SUP_A_MANUAL_FROM_IDLE = 8,
  TWIP_SUP_A_FS_HOLD = 9,
  TWIP_SUP_A_FS_HOLD_FROM_MOTION = 10,
  TWIP_SUP_A_FS_STOP = 11,
  TWIP_SUP_A_FS_BACK = 12,
  TWIP_SUP_A_BRAKE_BATT = 13,
  TWIP_SUP_A_OC_LATCH = 14,
  TWIP_SUP_A_BRAKE_OC = 15,
  TWIP_SUP_A_OC_DISARM = 16,
  TWIP_SUP_A_POWER_DISARM = 17,
  TWIP_SUP_A_TICK_HOLD = 18,
  TWIP_SUP_N_ACTIONS = 19
} twip_sup_action_t;

/** A row of the transition table (exposed for the documentation tool and
 *  the tests). Guards and actions are ids dispatched by a switch, not
 *  function pointers, so the tick's call graph stays static. */
typedef struct {
  uint16_t from_mask; /**< bit k: the row applies in state k */
  uint8_t event;      /**< twip_sup_event_t */
  uint8_t guard;      /**< twip_sup_guard_t; TWIP_REASON_NONE from it passes */
  uint8_t to;         /**< twip_sup_state_t, or TWIP_SUP_SAME */
  uint8_t action;     /**< twip_sup_action_t; returns TWIP_SUP_FX_* bits */
} twip_sup_row_t;

/** to-state of a row that keeps the state. */
enum { TWIP_SUP_SAME = 0xFE };

/** Validate a configuration (TWIP_ERR_NULL / NAN / RANGE). */
twip_status_t twip_supervisor_cfg_check(const twip_supervisor_cfg_t *cfg);
/** Initialise: DISARMED, no latch, no failsafe, power unknown. */
twip_status_t twip_supervisor_init(twip_supervisor_t *s, const twip_supervisor_cfg_t *cfg);
/** Replace the configuration keeping the state (a parameter write). */
twip_status_t twip_supervisor_set_cfg(twip_supervisor_t *s, const twip_supervisor_cfg_t *cfg);

/**
 * Dispatch an event. Returns TWIP_REASON_NONE when a row was taken (its
 * effect bits in *fx, if fx is not NULL), the first refusing guard's reason
 * when rows matched but every guard refused, TWIP_SUP_IGNORED when no row
 * matches; TWIP_REASON_INTERNAL for NULL s/x or an unknown event.
 */
uint8_t twip_supervisor_dispatch(twip_supervisor_t *s, const twip_sup_ctx_t *x, uint8_t event,
                                 uint32_t *fx);
/** Would dispatch(event) be accepted? The same answer, nothing changed. */
uint8_t twip_supervisor_check(const twip_supervisor_t *s, const twip_sup_ctx_t *x, uint8_t event);
/** The pre-arm checks alone, whatever the state (twip_arm_check): the IMU
 *  start-up / calibration, the attitude, IMU failures, the tilt, the GCS
 *  heartbeat, the battery (TWIP_REASON_NONE: all pass). */
uint8_t twip_supervisor_prearm(const twip_supervisor_t *s, const twip_sup_ctx_t *x);

/** The GCS heartbeat failsafe for this tick (after the link's input): raises
 *  GCS_LOST / GCS_STOP / GCS_BACK from x->gcs_seen and x->gcs_age_ticks. */
void twip_supervisor_gcs_tick(twip_supervisor_t *s, const twip_sup_ctx_t *x);

/** A tick fault (tick.h's twip_tick_event_t, STALL / JUMP / BACK): its
 *  STATUSTEXT notice, then TWIP_SUP_EV_TICK_FAULT (TRACK / MANUAL stop in
 *  place in BALANCE; the other states keep theirs). */
void twip_supervisor_tick_fault(twip_supervisor_t *s, const twip_sup_ctx_t *x, uint8_t tick_event);

/** This tick's IMU read: counts consecutive failures, raises IMU_FAULT
 *  beyond SAFE_IMU_FAULT_N. x may be NULL for a good read (no event). */
void twip_supervisor_imu_tick(twip_supervisor_t *s, const twip_sup_ctx_t *x, bool imu_good);

/**
 * The battery voltage (V) and the left and right wheel-current estimates (A)
 * for this tick; the board's ADC through the motor-drive module. NaN is "no
 * information": not used, counted (n_power_unknown), never a failsafe. A
 * negative or infinite voltage, or an infinite current, is refused the same
 * way (n_power_invalid). Returns TWIP_ERR_NULL for NULL s, else TWIP_OK.
 */
twip_status_t twip_supervisor_set_power(twip_supervisor_t *s, float vbatt_v, float i_left_a,
                                        float i_right_a);

/** Once per tick after the estimate: the tip-over cut-off, the motor
 *  overcurrent and battery monitors (on the values of set_power) and the end
 *  of BRAKING. */
void twip_supervisor_tick(twip_supervisor_t *s, const twip_sup_ctx_t *x);

/** BALANCE / BRAKING: the ramped (v, w) commands for this tick, then one
 *  ramp step toward zero (SAFE_STOP_DECEL, SAFE_STOP_WDEC). */
twip_status_t twip_supervisor_brake_cmd(twip_supervisor_t *s, float *v_mps, float *w_radps);

/** Getters. */
uint8_t twip_supervisor_state(const twip_supervisor_t *s);
uint8_t twip_supervisor_mode(const twip_supervisor_t *s); /**< twip_mode_t */
bool twip_supervisor_armed(const twip_supervisor_t *s);
uint8_t twip_supervisor_gcs_stage(const twip_supervisor_t *s); /**< twip_fs_stage_t */
uint8_t twip_supervisor_batt_stage(const twip_supervisor_t *s);
bool twip_supervisor_tip_latched(const twip_supervisor_t *s);
bool twip_supervisor_imu_failsafe(const twip_supervisor_t *s);
uint16_t twip_supervisor_imu_fail_run(const twip_supervisor_t *s);
uint32_t twip_supervisor_track_start_tick(const twip_supervisor_t *s);
/** Filtered battery voltage, NaN while unknown. */
float twip_supervisor_vbatt_v(const twip_supervisor_t *s);
/** A failsafe or latch is active (MAVLink system_status CRITICAL). */
bool twip_supervisor_critical(const twip_supervisor_t *s);
/** The supervisor's bits of twip_outputs_t.flags (TWIP_FLAG_*). */
uint32_t twip_supervisor_flags(const twip_supervisor_t *s);
/** TWIP_SUP_NOTE_* raised since the last call (then cleared). */
uint8_t twip_supervisor_take_notices(twip_supervisor_t *s);

/** The transition table (for the documentation tool and the tests). */
const twip_sup_row_t *twip_supervisor_table(uint32_t *n_rows);
/** Names for the documentation ("?" when out of range). */
const char *twip_supervisor_state_name(uint8_t state);
const char *twip_supervisor_event_name(uint8_t event);
const char *twip_supervisor_guard_name(uint8_t guard);
const char *twip_supervisor_action_name(uint8_t action);

#endif /* TWIP_SUPERVISOR_H */
