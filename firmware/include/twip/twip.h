/**
 * @file twip.h
 * @brief The firmware's top level: one object, one fixed-rate step function.
 *
 * The board (a real MCU's timer interrupt, or the SIL) fills a twip_inputs_t
 * with what its peripherals delivered — the raw 14-byte MPU-6050 burst, the two
 * 16-bit encoder counters, the UWB ranges with per-anchor "new" flags, the tick
 * number — and calls twip_step() at the configured control rate. It returns the
 * wheel torque commands. Time is the tick count times the configured period;
 * nothing reads a clock.
 *
 * Mode machine (custom_mode numbers are the MAVLink link's; the supervisor,
 * supervisor.h, decides every change through its transition table, and adds
 * the battery-low/critical and motor-overcurrent failsafes):
 *   IDLE (0): torques zero. Sensing and estimation keep running.
 *   BALANCE (1): balance in place (v_d = omega_d = 0). Needs armed. Entered
 *              from TRACK or MANUAL (command or failsafe), the commands in force
 *              ramp down to 0 at SAFE_STOP_DECEL / SAFE_STOP_WDECEL instead of
 *              stepping, so a vehicle at speed brakes without a large lean.
 *   TRACK (2): follow the configured trajectory; its clock starts (t = 0) on
 *              the tick TRACK is entered. Needs armed.
 *   MANUAL (3): the inner loop tracks v_d, omega_d from the link's MANUAL_CONTROL
 *               joystick (x → forward speed, r → yaw rate, bounded by MAN_V_MAX,
 *               MAN_W_MAX; a joystick older than MAN_TIMEOUT_S → zero). Needs armed.
 * Disarming returns to IDLE. |theta| above tip_angle_rad while in BALANCE or
 * TRACK drops to IDLE, disarms and latches TWIP_FLAG_TIP_LATCHED; only a new
 * arm request (with the vehicle back within arm_max_tilt_rad) clears it.
 * Consecutive IMU read failures (imu_ok == 0 or an undecodable burst) beyond
 * imu_fault_ticks disarm the same way.
 *
 * Ground-station failsafe (link.h, docs/link.md): once a GCS heartbeat has been
 * seen, its age is counted in controller ticks. After FS_GCS_HOLD_S, TRACK and
 * MANUAL switch to BALANCE (stop in place); after FS_GCS_STOP_S a controlled
 * stop latches (keeps balancing at standstill, TRACK/MANUAL and arming refused,
 * system_status CRITICAL). Nothing resumes by itself when heartbeats return:
 * recovery is a mode or arm command with the heartbeat fresh again. Before any
 * GCS heartbeat there is no failsafe (direct API use).
 *
 * Parameters: every tunable is an entry of the parameter table (name, type,
 * default, min, max, unit). Rule: parameters are written only while disarmed
 * (TWIP_ERR_STATE otherwise) — a deliberate choice, so a gain, a rate or a
 * trajectory never changes under a balancing vehicle. The exception, marked
 * per entry with TWIP_PARAM_ARMED_OK in the descriptor's groups: what only
 * shapes the link's traffic or its failsafe timing and never the control
 * loop (TEL_*_HZ, LINK_PARAM_HZ, FS_GCS_HOLD_S, FS_GCS_STOP_S) may change
 * while armed. A refused write (range, NaN, type, or the module rejecting the
 * combination) changes nothing.
 */
#ifndef TWIP_TWIP_H
#define TWIP_TWIP_H

#include "twip/common.h"
#include "twip/params.h"
#include "twip/imu.h"
#include "twip/attitude.h"
#include "twip/odometry.h"
#include "twip/uwb.h"
#include "twip/estimator.h"
#include "twip/trajectory.h"
#include "twip/control.h"
#include "twip/traction.h"
#include "twip/recovery.h"
#include "twip/motor.h"
#include "twip/link.h"
#include "twip/board.h"
#include "twip/supervisor.h"
#include "twip/tick.h"

/** Operating modes (MAVLink custom_mode values). */
typedef enum {
  TWIP_MODE_IDLE = 0,
  TWIP_MODE_BALANCE = 1,
  TWIP_MODE_TRACK = 2,
  TWIP_MODE_MANUAL = 3
} twip_mode_t;

/** Bits of twip_outputs_t.flags. */
typedef enum {
  TWIP_FLAG_ARMED = 1 << 0,
  TWIP_FLAG_TIP_LATCHED = 1 << 1,
  TWIP_FLAG_IMU_FAULT = 1 << 2,      /**< IMU read failed this tick */
  TWIP_FLAG_IMU_SATURATED = 1 << 3,  /**< a raw IMU channel at full scale */
  TWIP_FLAG_ATT_VALID = 1 << 4,      /**< attitude filter initialised */
  TWIP_FLAG_POS_VALID = 1 << 5,      /**< position confirmed by UWB (EST_INIT_FIXES agreeing fixes) */
  TWIP_FLAG_UWB_FIX = 1 << 6,        /**< a UWB fix was produced this tick */
  TWIP_FLAG_UWB_REJECTED = 1 << 7,   /**< a UWB range was gated out by the EKF this tick */
  TWIP_FLAG_TORQUE_SAT = 1 << 8,     /**< a wheel torque was clamped */
  TWIP_FLAG_ENC_GLITCH = 1 << 9,     /**< an implausible encoder step was ignored */
  TWIP_FLAG_INPUT_ERROR = 1 << 10,   /**< some input was refused this tick */
  TWIP_FLAG_IMU_FAILSAFE = 1 << 11,  /**< disarmed by consecutive IMU failures (latched) */
  TWIP_FLAG_GCS_FAILSAFE = 1 << 12,  /**< GCS heartbeat failsafe active (HOLD or STOP) */
  TWIP_FLAG_POS_INIT = 1 << 13,      /**< a UWB fix initialised the estimate (provisional until POS_VALID) */
  /* the supervisor's block (supervisor.h) */
  TWIP_FLAG_BATT_LOW = 1 << 20,      /**< battery LOW (or CRITICAL) stage */
  TWIP_FLAG_BATT_CRITICAL = 1 << 21, /**< battery CRITICAL stage */
  TWIP_FLAG_OVERCURRENT = 1 << 22,   /**< a motor overcurrent braked and disarmed (latched until an accepted arm) */
  TWIP_FLAG_BRAKING = 1 << 23,       /**< braking to a standstill, then disarm (battery / overcurrent failsafe) */
  TWIP_FLAG_WHEEL_SLIP = 1 << 14,    /**< traction control: a wheel slips this tick (torque backed off) */
  TWIP_FLAG_VBAT_INVALID = 1 << 15,  /**< MOT_DRIVE = 1 and the battery ADC reading was invalid this
                                          tick (motor.h): the duty uses BATT_V_NOM */
  TWIP_FLAG_TICK_FAULT = 1 << 30,    /**< a tick fault is active (tick.h: the board's counter stalled,
                                          jumped or went back; TRACK/MANUAL stopped in BALANCE) */
  TWIP_FLAG_CUR_FALLBACK = 1 << 16   /**< MOT_DRIVE = 2 and a wheel's current loop is not closed this
                                          tick (reading invalid, sensor not or implausibly
                                          calibrated; motor.h): that duty is feed-forward only */
} twip_flag_t;

/** Why an arm or mode request is refused (twip_arm_check, twip_mode_check);
 *  the numbers are the dialect's TWIP_CMD_REASON (COMMAND_ACK.result_param2). */
typedef enum {
  TWIP_REASON_NONE = 0,
  TWIP_REASON_ATTITUDE_NOT_READY = 1,
  TWIP_REASON_TILT_TOO_LARGE = 2,
  TWIP_REASON_IMU_FAILING = 3,
  TWIP_REASON_NOT_ARMED = 4,
  TWIP_REASON_GCS_LINK_LOST = 5,
  TWIP_REASON_BAD_PARAM = 6,
  TWIP_REASON_INTERNAL = 7,
  TWIP_REASON_NO_POSITION = 8,
  TWIP_REASON_IMU_NOT_BOOTED = 9,  /**< IMU_BOOT_REQ = 1 and twip_imu_boot() not run (or an IMU_* parameter changed since) */
  TWIP_REASON_IMU_BOOT_FAILED = 10, /**< the MPU-6050 start-up failed (no device, wrong WHO_AM_I, verify) */
  TWIP_REASON_NOT_CALIBRATED = 11, /**< gyro calibration still running: hold the vehicle still */
  TWIP_REASON_CAL_FAILED = 12,     /**< gyro bias implausible (> CAL_MAX_BIAS); boot again */
  TWIP_REASON_BATTERY_LOW = 13,    /**< battery below BATT_LOW_VOLT (or its failsafe holds the vehicle) */
  TWIP_REASON_BATTERY_CRITICAL = 14, /**< battery below BATT_CRT_VOLT (or its failsafe is braking) */
  TWIP_REASON_MOTOR_OVERCURRENT = 15, /**< braking after a motor overcurrent (SAFE_OC_A, SAFE_OC_TIME) */
  TWIP_REASON_UWB_NOT_CALIBRATED = 16, /**< arming: the stand's UWB range calibration (UWB_CAL_EN = 1)
                                          has fewer than UWB_CAL_N ranges of an anchor */
  TWIP_REASON_TICK_FAULT = 17 /**< the board's tick counter stalled, jumped or went back (tick.h):
                                   motion modes and arming wait for TWIP_TICK_OK_S of good ticks */
} twip_reason_t;

/** Number of entries of the parameter table (twip_param_count(); twip.c
 *  fails to compile when the table has another number of entries). */
#define TWIP_PARAM_COUNT 238

/** Bit of twip_param_desc_t.groups: the entry may be written while armed. */
enum { TWIP_PARAM_ARMED_OK = 0x8000 };

/** What the board delivers every control tick. */
typedef struct {
  uint32_t tick;                               /**< tick number, +1 per call */
  uint8_t imu_ok;                              /**< 1 when the I2C burst read succeeded */
  uint8_t imu_burst[TWIP_IMU_BURST_LEN];       /**< MPU-6050 registers 0x3B..0x48 */
  uint16_t enc_left;                           /**< raw 16-bit left encoder counter */
  uint16_t enc_right;                          /**< raw 16-bit right encoder counter */
  uint8_t uwb_new_mask;                        /**< bit i: uwb_range_m[i] is a new range */
  float uwb_range_m[TWIP_UWB_N_ANCHORS];       /**< latest tag-anchor ranges */
  uint16_t adc_vbat_raw;                       /**< battery voltage ADC conversion, 12 bit
                                                    (0..4095) behind the BATT_VDIV divider */
  uint8_t adc_vbat_valid;                      /**< 1 when adc_vbat_raw is a new conversion;
                                                    0: none (motor.h: BATT_V_NOM is used) */
  uint16_t adc_cur_raw[2];                     /**< motor current-sense ADC conversions, 12 bit
                                                    (0..4095), left, right: the shunt amplifier's
                                                    output (MOT_CUR_GAIN V/A about MOT_CUR_ZERO),
                                                    sampled with the PWM (the period's average) */
  uint8_t adc_cur_valid;                       /**< 1 when adc_cur_raw are new conversions; 0:
                                                    none (MOT_DRIVE 2 drives feed-forward only) */
} twip_inputs_t;

/** What the firmware returns every tick. */
typedef struct {
  float tau_left_nm;   /**< left wheel torque command (clamped) */
  float tau_right_nm;  /**< right wheel torque command (clamped) */
  uint8_t mode;        /**< twip_mode_t */
  uint32_t flags;      /**< twip_flag_t bits */
  int32_t status;      /**< first error of this tick, TWIP_OK if none */
  float duty_left;     /**< left H-bridge PWM duty, signed, -1..1 (motor.h; 0 while no torque
                            is commanded: disarmed, IDLE or a control error) */
  float duty_right;    /**< right H-bridge PWM duty, signed, -1..1 */
} twip_outputs_t;

/** What a data logger records per tick (twip_get_log): the estimate, the
 *  reference, the controller's output and the cumulative UWB / estimator
 *  counters, by name, so a logger does not depend on the layout of twip_fw_t. */
typedef struct {
  twip_state_t state;                            /**< estimate used this tick */
  twip_ref_t ref;                                /**< reference this tick (TRACK) */
  twip_control_out_t ctrl;                       /**< the controller's output this tick */
  uint32_t uwb_accepted[TWIP_UWB_N_ANCHORS];     /**< uwb module: ranges stored, per anchor */
  uint32_t uwb_rejected[TWIP_UWB_N_ANCHORS];     /**< uwb module: NaN / out-of-range ranges */
  uint32_t est_range_accepted;                   /**< estimator: ranges used in an update */
  uint32_t est_range_gated;                      /**< estimator: ranges gated */
  uint32_t est_anchor_gated[TWIP_EST_N_ANCHORS]; /**< estimator: gated ranges per anchor */
  uint32_t tc_events;                            /**< traction control: slips detected */
  float tc_gain[2];                              /**< traction control: torque gains (left, right) */
  float tc_slip_mps[2];                          /**< traction control: slip velocity estimates */
} twip_log_t;

/** Top-level configuration: the firmware's own settings and every module's. */
typedef struct {
  float rate_hz;             /**< control rate, 100 .. 1000; sets every module's dt */
  float tip_angle_rad;       /**< |theta| beyond this in BALANCE/TRACK → IDLE, latched */
  float arm_max_tilt_rad;    /**< arming refused while |theta| exceeds this */
  uint16_t imu_fault_ticks;  /**< consecutive IMU failures tolerated before disarm */
  uint16_t tick_gap;         /**< SAFE_TICK_GAP: most board ticks one step may advance (missed ticks,
                                  integrated); beyond it a tick-jump fault (tick.h) */
  float tick_stall_s;        /**< SAFE_TICK_STALL: a board counter stalled longer is a tick fault */
  twip_tick_cfg_t clk;       /**< derived from SAFE_TICK_GAP, SAFE_TICK_STALL and the rate */
  float yaw0_rad;            /**< heading the vehicle is placed at (EST_YAW0) */
  float tag_height_m;        /**< UWB tag height above the axle along body z */
  float uwb_max_age_s;       /**< staleness limit of a stored UWB range */
  uint8_t uwb_cal_en;        /**< 1: measure per-anchor range offsets at the stand (UWB_CAL_EN) */
  float uwb_cal_x_m;         /**< surveyed stand position X (UWB_CAL_X) */
  float uwb_cal_y_m;         /**< surveyed stand position Y (UWB_CAL_Y) */
  float uwb_cal_gate_m;      /**< |range - expected| beyond this is not averaged (UWB_CAL_GATE) */
  uint16_t uwb_cal_n_min;    /**< ranges per anchor the calibration needs before arming (UWB_CAL_N; 0: none) */
  float stop_decel_mps2;     /**< BALANCE entered while moving: v_d ramps to 0 at this rate */
  float stop_wdecel_radps2;  /**< ... and w_d at this rate */
  uint8_t imu_boot_req;      /**< IMU_BOOT_REQ: 1 = arming needs twip_imu_boot() first */
  float cal_time_s;          /**< CAL_TIME_S: still time the gyro calibration averages */
  uint8_t att_trim_cal;      /**< 1: each gyro calibration also measures the level trim ATT_TRIM_Y
                                  (ATT_TRIM_CAL; the vehicle held still at ATT_CAL_TILT) */
  float att_cal_tilt_rad;    /**< ATT_CAL_TILT: the stand's tilt during that calibration (0: level) */
  twip_mpu_boot_cfg_t boot;  /**< start-up register values (fs fields derived from imu) */
  twip_gyrocal_cfg_t cal;    /**< n_samples derived from cal_time_s x rate_hz */
  twip_imu_cfg_t imu;
  twip_attitude_cfg_t att;
  twip_odometry_cfg_t odo;
  twip_uwb_cfg_t uwb;
  twip_estimator_cfg_t est;
  twip_traj_cfg_t traj;
  twip_control_cfg_t ctrl;
  twip_link_cfg_t link;
  twip_supervisor_cfg_t sup; /**< BATT_*, SAFE_OC_*, SAFE_STOPPED_V, SAFE_BRAKE_TMO; the rest derived */
  twip_traction_cfg_t tc;    /**< traction control (TC_*; r, D, h, dt derived) */
  twip_motor_cfg_t mot;      /**< motor drive (MOT_*, BATT_*, ADC_VREF; dt derived) */
  twip_recovery_cfg_t rcv;   /**< push recovery (RCV_*) */
} twip_cfg_t;

/** The firmware object; caller-owned, one per vehicle (twip_fw_t, typedef in link.h). */
struct twip_fw_s {
  twip_cfg_t cfg;
  twip_imu_t imu;
  twip_attitude_t att;
  twip_odometry_t odo;
  twip_uwb_t uwb;
  twip_estimator_t est;
  twip_traj_t traj;
  twip_control_t ctrl;
  twip_gyrocal_t cal;        /**< still-rig gyro calibration (runs in IDLE after a boot) */
  twip_mpu_boot_info_t boot; /**< result of the last twip_imu_boot() */
  /** The supervisor (supervisor.h): armed state, mode, latches, failsafes,
   *  brake ramp; read through twip_get_mode / twip_get_armed / its getters. */
  twip_supervisor_t sup;
  bool boot_attempted;       /**< twip_imu_boot() was called (or a boot was invalidated) */
  bool level_cal_once;       /**< twip_level_calibrate(): ATT_TRIM_CAL back to 0 after this window */
  bool have_tick;
  uint32_t tick;             /**< the firmware's clock at the last step (tick.h: the board's
                                  tick while its counter is healthy) */
  twip_tick_t clk;           /**< the tick policy (tick.h): the clock and the counter's health */
  uint32_t att_tick;         /**< clock of the last good attitude update (its dt) */
  uint32_t traj_start_tick;  /**< the TRACK start the trajectory clock counts from */
  uint32_t traj_base_tick;   /**< trajectory time = traj_base_s + (tick - traj_base_tick) / rate */
  float traj_base_s;         /**< ... + the push recovery's shift (whole laps folded out: tick.h) */
  uint32_t n_steps;
  uint32_t n_imu_failures;
  uint32_t n_input_errors;
  uint32_t last_flags;
  twip_imu_sample_t imu_sample;
  twip_state_t state;        /**< estimate used this tick */
  twip_ref_t ref;            /**< reference this tick (TRACK) */
  float traj_t_s;            /**< trajectory time this tick (TRACK) */
  twip_control_out_t ctrl_out;
  twip_uwb_fix_t uwb_fix;    /**< last UWB fix */
  /** Per-anchor range offsets measured at the stand (see UWB_CAL_EN): the mean
   *  of (range - expected range) over the ranges inside UWB_CAL_GATE while
   *  disarmed in IDLE; subtracted from every range before the solver and the EKF. */
  float uwb_cal_sum_m[TWIP_UWB_N_ANCHORS];
  uint32_t uwb_cal_n[TWIP_UWB_N_ANCHORS];
  float uwb_bias_m[TWIP_UWB_N_ANCHORS];
  /** Scratch space where a parameter write is validated by the modules
   *  before anything live changes (static memory, not stack). */
  union {
    twip_imu_t imu;
    twip_attitude_t att;
    twip_odometry_t odo;
    twip_uwb_t uwb;
    twip_estimator_t est;
    twip_traj_t traj;
    twip_control_t ctrl;
    twip_gyrocal_t cal;
    twip_motor_t mot;
    twip_traction_t tc;
    twip_recovery_t rcv;
  } scratch;
  twip_cfg_t scratch_cfg;
  twip_link_t link;          /**< the MAVLink command link */
  /** The user's path (TRAJ_TYPE = 3), as stored in flash: loaded by
   *  twip_path_load while disarmed; fw->traj points at it, so a twip_fw_t
   *  must not be copied by value. */
  twip_path_t path;
  bool path_loaded;
  /** The parameter table's indices sorted by name (twip_param_sort), built
   *  by twip_init: twip_param_index_fw's binary search. In the object, not a
   *  global, so any number of firmware objects coexist without shared state. */
  uint8_t param_by_name[TWIP_PARAM_COUNT];
  uint8_t param_first[TWIP_PARAM_BUCKETS]; /**< its first-char buckets (twip_param_sort) */
  twip_traction_t tc;        /**< traction control (traction.h) */
  twip_motor_t mot;          /**< the motor drive: torque requests -> duties (motor.h) */
  twip_recovery_t rcv;       /**< push recovery in TRACK (recovery.h) */
};

/** Fill cfg with the firmware's defaults (every module's default config). */
void twip_cfg_defaults(twip_cfg_t *cfg);

/** Initialise a firmware object; the cfg is validated by every module. cfg may be
 *  the object's own scratch_cfg (filled by twip_cfg_defaults and edited): a board
 *  with a small stack then needs no twip_cfg_t of its own (firmware/target/main.c). */
twip_status_t twip_init(twip_fw_t *fw, const twip_cfg_t *cfg);

/**
 * Start the MPU-6050 through the board's I2C interface (board.h: reset, wake,
 * WHO_AM_I, configure from IMU_SMPLRT_DIV / IMU_DLPF / IMU_GYRO_FS /
 * IMU_ACC_FS, verify), like a real main() before the control timer starts.
 * The board pointer is used only during this call. On success the gyro
 * calibration starts: in IDLE and disarmed, CAL_TIME_S of still samples are
 * averaged, the bias goes to the attitude filter and the filter re-initialises
 * from the accelerometer. Once a boot was attempted (or with IMU_BOOT_REQ = 1)
 * arming needs a successful boot and a finished calibration
 * (TWIP_REASON_IMU_NOT_BOOTED / IMU_BOOT_FAILED / NOT_CALIBRATED / CAL_FAILED).
 * Writing IMU_GYRO_FS, IMU_ACC_FS, IMU_DLPF or IMU_SMPLRT_DIV after a boot
 * means the device no longer matches: boot again. Writing the mount
 * (IMU_MAP_*, IMU_SIGN_*) or a CAL_* parameter restarts the calibration.
 * NULL fw -> TWIP_ERR_NULL; armed -> TWIP_ERR_STATE (nothing done); otherwise
 * the status of twip_mpu_boot_run() (dead bus TWIP_ERR_NOT_FOUND, wrong
 * WHO_AM_I TWIP_ERR_INVALID, reset/verify TWIP_ERR_STATE); the details are in
 * fw->boot.
 */
twip_status_t twip_imu_boot(twip_fw_t *fw, const twip_board_t *board);

/**
 * The level calibration, once (MAVLink: MAV_CMD_PREFLIGHT_CALIBRATION with
 * param5 = 2, as ArduPilot's "level"): the vehicle stands still at ATT_CAL_TILT
 * (0: level); the gyro calibration restarts and its window also measures the
 * level trim ATT_TRIM_Y (docs/firmware.md, "Level calibration"); ATT_TRIM_CAL
 * is 1 for that window and 0 again after it, whatever the result (a failed one
 * keeps the old trim, cal state FAILED). NULL -> TWIP_ERR_NULL; armed ->
 * TWIP_ERR_STATE; no successful IMU start-up (IMU_BOOT_REQ = 1) ->
 * TWIP_ERR_STATE (nothing done).
 */
twip_status_t twip_level_calibrate(twip_fw_t *fw);

/** Copy the last start-up result and the calibration state. */
twip_status_t twip_get_imu_boot(const twip_fw_t *fw, twip_mpu_boot_info_t *boot, twip_gyrocal_t *cal);

/** One control tick. Always writes out (zero torques on any error). */
twip_status_t twip_step(twip_fw_t *fw, const twip_inputs_t *in, twip_outputs_t *out);

/** Arm (true) or disarm (false). Arming is refused with TWIP_ERR_STATE when
 *  a pre-arm check fails (twip_arm_check says which): the IMU start-up, the
 *  attitude, IMU failures, |theta| > arm_max_tilt_rad, the GCS heartbeat,
 *  the battery. */
twip_status_t twip_arm(twip_fw_t *fw, bool arm);

/** Request a mode (twip_mode_t). BALANCE/TRACK/MANUAL need armed; TRACK and
 *  MANUAL are refused while the GCS heartbeat is lost (TWIP_ERR_STATE). */
twip_status_t twip_set_mode(twip_fw_t *fw, uint8_t mode);

/** Would twip_arm(fw, true) be refused, and why (TWIP_REASON_NONE: allowed).
 *  Refused while the attitude is not initialised, the IMU is failing,
 *  |theta| > arm_max_tilt_rad, or a GCS was seen and its heartbeat is lost. */
uint8_t twip_arm_check(const twip_fw_t *fw);

/** Would twip_set_mode(fw, mode) be refused, and why (TWIP_REASON_NONE: allowed). */
uint8_t twip_mode_check(const twip_fw_t *fw, uint8_t mode);

/** Number of entries of the parameter table. */
uint32_t twip_param_count(void);
/** Descriptor of entry index, NULL when out of range. */
const twip_param_desc_t *twip_param_desc(uint32_t index);
/** Index of the parameter called name, -1 if unknown (twip_param_find:
 *  compared over at most TWIP_PARAM_NAME_MAX chars; a linear scan). */
int32_t twip_param_index(const char *name);
/** twip_param_index by binary search over fw->param_by_name and
 *  param_first (built by twip_init): the same answer in O(log n) comparisons. The link resolves
 *  PARAM_SET / PARAM_REQUEST_READ names with it. NULL fw -> the linear scan. */
int32_t twip_param_index_fw(const twip_fw_t *fw, const char *name);
/** Current value of entry index. */
twip_status_t twip_param_read(const twip_fw_t *fw, uint32_t index, float *value);
/** Default value of entry index (builds a twip_cfg_t of defaults on the stack,
 *  about 1 KiB: for hosts; the firmware's own code uses twip_param_default_fw). */
twip_status_t twip_param_default(uint32_t index, float *value);
/** The same, built in fw->scratch_cfg (overwritten; nothing else of fw changes):
 *  what the link's MESSAGE_INTERVAL 0 (the default rate) uses in the tick. */
twip_status_t twip_param_default_fw(twip_fw_t *fw, uint32_t index, float *value);
/** Write entry index (disarmed only, unless the entry is TWIP_PARAM_ARMED_OK);
 *  the affected modules are re-initialised. */
twip_status_t twip_param_write(twip_fw_t *fw, uint32_t index, float value);

/**
 * Load a user's path (trajectory type TWIP_TRAJ_PATH = 3, TRAJ_TYPE = 3) into
 * the firmware's own copy, as if stored in its flash. Disarmed only
 * (TWIP_ERR_STATE while armed). The path is validated completely first
 * (twip_path_validate: NULL, NAN, RANGE, INVALID, DEGENERATE); a refused path
 * changes nothing (a previously loaded one stays). With TRAJ_TYPE = 3 in force
 * the trajectory restarts on the new path. Until a path is loaded, writing
 * TRAJ_TYPE = 3 is refused with TWIP_ERR_STATE (and twip_init refuses a cfg
 * with traj.type = 3 the same way: load after init, then select it).
 */
twip_status_t twip_path_load(twip_fw_t *fw, const twip_path_t *path);

/** Getters. */
uint8_t twip_get_mode(const twip_fw_t *fw);
bool twip_get_armed(const twip_fw_t *fw);
twip_status_t twip_get_state(const twip_fw_t *fw, twip_state_t *out);
twip_status_t twip_get_control(const twip_fw_t *fw, twip_control_out_t *out);
twip_status_t twip_get_ref(const twip_fw_t *fw, twip_ref_t *out);
/** Copy this tick's log record (twip_log_t) into out; NULL -> TWIP_ERR_NULL. */
twip_status_t twip_get_log(const twip_fw_t *fw, twip_log_t *out);
/** Start pose of the configured trajectory (where the SIL places the vehicle). */
twip_status_t twip_get_start_pose(const twip_fw_t *fw, float *x_m, float *y_m, float *delta_rad);
/** Default run length after release of the configured trajectory
 *  (twip_traj_run_time on the firmware's trajectory: the parameters and the
 *  loaded path in force). Errors: NULL (fw or out), twip_traj_run_time's. */
twip_status_t twip_get_run_time(const twip_fw_t *fw, twip_traj_run_t *out);

/**
 * Step n firmware instances (a batch of vehicles, one tick each): fws[i] runs
 * twip_step() on in[i] and writes out[i] (its status in out[i].status). The
 * three arrays are caller-owned and contiguous (e.g. numpy-owned memory).
 * Returns how many vehicles' steps did not return TWIP_OK; a NULL array
 * steps nothing and returns n.
 */
uint32_t twip_step_batch(twip_fw_t *fws, const twip_inputs_t *in, twip_outputs_t *out, uint32_t n);

#endif /* TWIP_TWIP_H */
