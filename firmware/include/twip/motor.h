/**
 * @file motor.h
 * @brief Motor drive: wheel torque request -> signed PWM duty per wheel
 *        (docs/model.md, "Gearmotor, H-bridge and battery"; docs/firmware.md).
 *
 * The vehicle's wheels are driven by brushed DC gearmotors (Pololu 37D 30:1
 * class) through H-bridges switched at a PWM duty, from a 3S battery whose
 * voltage the board measures through a resistor divider on a 12-bit ADC
 * input. With drive = 1 or 2 (MOT_DRIVE; 2, the default, adds the current
 * loop below) the
 * module inverts the motor's quasi-static electrical model per wheel, with
 * the constants at the gearbox output shaft:
 *
 *     tau = eta Kt i - f(w),   f(w) = ff (Tc sat(w / w_stick) + b w)
 *     i   = (tau + f(w)) / (eta Kt),          clamped to +-i_max_a
 *     V   = i R + k_bemf Ke w,                 w: the wheel's speed RELATIVE
 *                                              to the body (the motor is on it)
 *     duty = V / V_batt + sgn(V) duty_dead,    clamped to +-duty_max
 *
 * (duty_dead compensates the H-bridge's dead time; V_batt is the ADC
 * reading, low-passed with vbat_tau_s). The duty acts from the next tick
 * (the computation delay) and the measured speed lags, while at speed the
 * back-EMF Ke w is most of V: a 1 rad/s error at 0.33 V s/rad is 0.15 A, 0.04
 * N m. So w is the measured speed predicted lead_s ahead with its filtered
 * rate of change, w + lead_s dw/dt. The torque the clamped duty and the
 * current limit actually give is reported per wheel (twip_motor_get_achieved),
 * and before the controller runs, twip_motor_limits() gives the achievable
 * torque range of each wheel at its present speed,
 *
 *     [eta Kt i_lo - f(w), eta Kt i_hi - f(w)],
 *     i_hi = min(i_max, ((duty_max - duty_dead) V_batt - k_bemf Ke w) / R),
 *     i_lo = max(-i_max, (-(duty_max - duty_dead) V_batt - Ke w) / R),
 *
 * which twip.c hands to the controller's allocation and anti-windup
 * (twip_control_set_wheel_limits) in place of the fixed +-CTRL_TAU_MAX (the
 * range is also intersected with +-CTRL_TAU_MAX). At speed the forward
 * limit shrinks along the motor's torque-speed line and reaches 0 at the
 * free-run speed; braking torque grows.
 *
 * drive = 0: a torque-controlled driver (the paper's ideal actuator: the
 * current loop is in the driver). The achievable range is +-CTRL_TAU_MAX and
 * the duty is the command as a fraction of it, tau / CTRL_TAU_MAX; the
 * battery reading is not used and not checked.
 *
 * Battery ADC (twip_motor_battery, every tick): V_batt = raw / 4095 *
 * adc_vref_v * batt_vdiv. Invalid -> the status says why and the module
 * uses vbat_nom_v (the documented fallback) in place of the filtered
 * value, counting the tick (n_adc_invalid):
 *   flag off (the board had no conversion)  -> TWIP_ERR_UNAVAILABLE,
 *   raw > 4095 (not a 12-bit value)          -> TWIP_ERR_RANGE,
 *   V outside [vbat_min_v, vbat_max_v]       -> TWIP_ERR_INVALID (a
 *     disconnected divider reads ~0, a shorted one full scale).
 * The first valid reading initialises the filter; a valid reading after
 * invalid ones re-initialises it.
 *
 * Current loop (drive = 2, MOT_DRIVE's default; docs/firmware.md, "The
 * drive's current loop"). The board measures each motor's armature current
 * (a shunt and an amplifier about mid-rail, cur_gain_v_per_a V/A about
 * cur_zero_v, read by the 12-bit ADC in step with the PWM) and delivers the
 * raw conversions every tick (twip_inputs_t.adc_cur_raw, adc_cur_valid).
 * twip_motor_current validates them (flag, 12 bit, not railed) and, while
 * disarmed with no duty for longer than the lag and the wheels at rest,
 * averages cur_cal_s of them into each channel's zero offset (|offset| >
 * cur_cal_max_v: TWIP_MOTOR_CAL_IMPLAUSIBLE). With a valid reading of a
 * calibrated sensor:
 *   - the identification (cur_adapt 1) fits each motor's Ke to the voltage
 *     equation of its readings, V_applied(n - L) = R i_meas(n) + Ke' w(n)
 *     (a Kalman filter with a random walk of memory cur_adapt_t_s), and the
 *     feed-forward above and the limits use that Ke' (cur_adapt 2: R' too);
 *   - the PI correction (cur_ki_v_per_as > 0) adds to the feed-forward the
 *     integral of request - measured current, Smith-predictor style (the
 *     reading of tick n is the current of the duty of tick n - L, L =
 *     cur_lag_ticks), with conditional integration at the duty limit;
 *   - the supervisor's overcurrent check and the achieved torque use the
 *     measured current.
 * An invalid reading, or no calibration (yet, or an implausible one), leaves
 * that wheel feed-forward only (with the identified constants so far):
 * status per wheel, counters n_cur_invalid / n_cur_fallback, and twip.c sets
 * TWIP_FLAG_CUR_FALLBACK. The limits in drive 2 use the physical back-EMF,
 * Ke' w, whatever share of it the feed-forward compensates.
 */
#ifndef TWIP_MOTOR_H
#define TWIP_MOTOR_H
#include "twip/common.h"

/** Full scale of the battery ADC (12 bit). */
#define TWIP_MOTOR_ADC_MAX 4095
/** |correction| limit of the current loop's integral, V. */
#define TWIP_MOTOR_CUR_UMAX_V 4.0f
/** Voltage-equation noise the motor identification assumes (the speed's and the
 *  timing's errors at speed: measured, docs/firmware.md), V. */
#define TWIP_MOTOR_ID_NOISE_V 2.0f
/** Length of the current loop's request history (the largest cur_lag_ticks). */
#define TWIP_MOTOR_CUR_HIST 4

/** State of the current sensor's zero-offset calibration (twip_motor_t.cur_cal). */
enum {
  TWIP_MOTOR_CAL_NONE = 0,        /**< no window completed yet: feed-forward only */
  TWIP_MOTOR_CAL_OK = 1,          /**< offsets from the last complete window */
  TWIP_MOTOR_CAL_IMPLAUSIBLE = 2  /**< the last window's |offset| > cur_cal_max_v: feed-forward only */
};

enum { TWIP_MOTOR_LEFT = 0, TWIP_MOTOR_RIGHT = 1 };

/** Configuration (validated by twip_motor_init). Defaults: Pololu 37D 30:1
 *  at 12 V (1.37 N m stall, 5.5 A stall, 34.6 rad/s free run, 0.2 A free-run
 *  current), constants at the gearbox output (docs/model.md). */
typedef struct {
  uint8_t drive;          /**< 0 torque-controlled driver, 1 voltage PWM H-bridge, 2 (default)
                               the same with the current loop (MOT_DRIVE) */
  float kt_nm_per_a;      /**< torque constant at the output shaft, (0, 10] (0.3342) */
  float ke_vs_per_rad;    /**< back-EMF constant at the output shaft, (0, 10] (0.3342) */
  float r_ohm;            /**< armature resistance, (0, 100] (2.182) */
  float eta;              /**< gearbox efficiency, (0, 1] (0.759) */
  float tc_nm;            /**< Coulomb friction at the output, [0, 1] (0.0254) */
  float b_nms_per_rad;    /**< viscous friction at the output, [0, 0.1] (7.33e-4) */
  float w_stick_radps;    /**< friction's sign blends over |w| < this, (0, 10] (0.5) */
  float ff_friction;      /**< weight of the friction feed-forward, [0, 1] (1) */
  float i_max_a;          /**< current limit of the drive, (0, 50] A (5.0) */
  float duty_max;         /**< |duty| limit, (0, 1] (0.98) */
  float duty_dead;        /**< dead-time compensation added to |duty|, [0, 0.2] (0.02) */
  float vbat_nom_v;       /**< fallback battery voltage, [vbat_min_v, vbat_max_v] (11.1) */
  float vbat_min_v;       /**< a reading below this is implausible, (0, 100) (6) */
  float vbat_max_v;       /**< a reading above this is implausible, (vbat_min_v, 100] (13.5) */
  float adc_vref_v;       /**< ADC reference, (0, 10] V (3.3) */
  float batt_vdiv;        /**< divider ratio V_batt / V_adc, [1, 100] (5.0) */
  float vbat_tau_s;       /**< low-pass time constant of V_batt, [0, 10] s (0.05) */
  float lead_s;           /**< the back-EMF uses the speed predicted this far ahead (the
                               computation delay until the duty acts, plus the speed
                               estimate's lag), [0, 0.1] s (0.005) */
  float accel_tau_s;      /**< low-pass time constant of the wheel acceleration used by
                               the prediction, [0, 1] s (0.01) */
  float dt_s;             /**< update period, (0, 0.1] s (0.005; twip.c derives it) */
  float bemf_comp;        /**< share of the back-EMF the duty compensates, [0, 1] (1): below 1
                               a motor whose Ke is under the nominal keeps some of its own
                               back-EMF damping, at a cost of torque at speed (the measured
                               trade-off: docs/model.md §5.13) */
  /* ---- the current loop (drive = 2, MOT_CUR_*; see "Current loop" above) */
  float cur_gain_v_per_a; /**< current-sense gain, shunt x amplifier, (0, 10] V/A (0.2:
                               10 mOhm x 20 V/V) (MOT_CUR_GAIN) */
  float cur_zero_v;       /**< current-sense output at 0 A, [0, 10] V (1.65: mid-rail) */
  float cur_ki_v_per_as;  /**< integral gain of the PI correction, [0, 1e5] V/(A s) (0: off,
                               measured harmful in the world, docs/firmware.md; 218 =
                               0.5 R / dt converges on a quasi-static motor in a few ticks) */
  float cur_cal_s;        /**< zero-offset calibration window, [0.01, 10] s (0.25) */
  float cur_cal_max_v;    /**< a calibrated |offset| above this is implausible, (0, 2] V (0.1) */
  float cur_adapt_t_s;    /**< the identification's memory: its parameter random walk
                               reaches the prior's spread in this time, [0.05, 1000] s (5) */
  uint8_t cur_adapt;      /**< feed-forward constants from the readings (MOT_CUR_ADAPT): 0 the
                               nominal, 1 each motor's Ke identified (default), 2 Ke and R */
  uint8_t cur_lag_ticks;  /**< ticks from a duty's computation to the reading of its
                               current, 1 .. TWIP_MOTOR_CUR_HIST (2: the duty acts one tick
                               later and is sampled at the end of that tick) */
} twip_motor_cfg_t;

extern const twip_motor_cfg_t twip_motor_cfg_default;

/** Motor-drive state (caller-owned). */
typedef struct {
  twip_motor_cfg_t cfg;
  bool initialised;
  bool vbat_valid;        /**< the filter holds a valid reading */
  float vbat_v;           /**< filtered battery voltage (valid readings only) */
  float vbat_used_v;      /**< what the duty is computed with this tick */
  int32_t vbat_status;    /**< status of the last reading (TWIP_OK or why invalid) */
  uint32_t n_adc_invalid; /**< ticks with an invalid reading */
  float omega_radps[2];   /**< wheel speeds relative to the body the back-EMF is computed
                               with: the given ones predicted lead_s ahead */
  float omega_meas_radps[2]; /**< the speeds given to the last twip_motor_limits */
  float alpha_radps2[2];  /**< their filtered rate of change */
  bool have_prev;         /**< omega_meas_radps holds a previous tick's speeds */
  /* derived from cfg at init (no division on the tick) */
  float inv_r;            /**< 1 / r_ohm */
  float gain_nm_per_a;    /**< eta kt */
  float inv_gain;         /**< 1 / (eta kt) */
  float inv_w_stick;      /**< 1 / w_stick_radps */
  float v_per_count;      /**< adc_vref_v / 4095 x batt_vdiv */
  float k_vbat;           /**< dt / (vbat_tau_s + dt) */
  float k_acc;            /**< dt / (accel_tau_s + dt) */
  float inv_dt;           /**< 1 / dt_s */
  float inv_vbat;         /**< 1 / vbat_used_v */
  float tau_lo_nm[2];     /**< achievable torque range this tick */
  float tau_hi_nm[2];
  float duty[2];          /**< last duties */
  float current_a[2];     /**< the current the last duties give (model) */
  float tau_ach_nm[2];    /**< the torque the last duties give (model) */
  uint32_t n_current_limited; /**< wheel-ticks where the current limit clipped a request */
  uint32_t n_duty_limited;    /**< wheel-ticks where the duty limit clipped a request */
  /* ---- the current loop (drive = 2) */
  float cur_v_per_count;  /**< adc_vref_v / 4095 */
  float lim_emf_k;        /**< the limits' back-EMF share: bemf_comp (drive 1), 1 (drive 2) */
  float cur_inv_gain;     /**< 1 / cur_gain_v_per_a */
  float cur_offset_v[2];  /**< calibrated zero offset beyond cur_zero_v (V) */
  float cur_cal_sum_v[2]; /**< the calibration window's running sums */
  uint16_t cur_cal_n;     /**< samples in the window so far */
  uint16_t cur_cal_len;   /**< samples per window (cur_cal_s / dt_s) */
  uint8_t cur_cal;        /**< TWIP_MOTOR_CAL_* */
  uint8_t cur_idle;       /**< consecutive ticks without a duty (saturating) */
  bool cur_drove;         /**< twip_motor_drive ran since the last twip_motor_current */
  bool cur_skip;          /**< this tick had no conversion: the drive records nothing */
  uint8_t id_n_counts;    /**< consecutive ticks with counts (saturates at 2) */
  bool cur_meas_ok[2];    /**< this tick's reading is valid */
  bool cur_err_ok[2];     /**< cur_err_a holds this tick's loop error (the loop is closed) */
  int32_t cur_status[2];  /**< status of this tick's reading (TWIP_OK or why invalid) */
  float cur_meas_a[2];    /**< this tick's measured current (valid readings only) */
  float cur_err_a[2];     /**< request cur_lag_ticks ago - measured */
  float cur_int_v[2];     /**< the integral correction */
  int8_t cur_sat[2];      /**< the last duty at a limit: +1 / -1 (duty or current), 0 not */
  float cur_corr_v[2];    /**< the correction voltage of the last duties */
  float cur_req_a[2];     /**< the current requests of the last duties */
  float cur_hist_a[TWIP_MOTOR_CUR_HIST][2];   /**< the corrections the last duties applied, a ring */
  float cur_req_hist[TWIP_MOTOR_CUR_HIST][2]; /**< ... and their current requests */
  uint8_t cur_hist_ok[TWIP_MOTOR_CUR_HIST]; /**< ... 1 where a duty was driven */
  uint8_t cur_head;       /**< the ring's next slot */
  bool cur_fallback[2];   /**< the last duty of the wheel was feed-forward only */
  uint32_t n_cur_invalid; /**< wheel-ticks with an invalid current reading */
  uint32_t n_cur_fallback; /**< wheel-ticks driven feed-forward only in drive 2 */
  /* ---- the motor identification (drive 2, cur_adapt) */
  float id_r_ohm[2];      /**< each motor's R estimate (the feed-forward's R) */
  float id_inv_r[2];      /**< 1 / id_r_ohm */
  float id_ke[2];         /**< each motor's Ke estimate (V s/rad) */
  float id_p[2][3];       /**< their covariance: P11 (R), P12, P22 (Ke) */
  float id_q[2];          /**< its random walk per tick: R, Ke */
  float id_p0[2];         /**< the prior's variance (the cap): R, Ke */
  float id_inv_rn;        /**< 1 / TWIP_MOTOR_ID_NOISE_V^2 */
  int32_t id_counts[2];   /**< encoder counts of the last tick */
  float id_w_avg[2];      /**< relative wheel speed over the last tick (counts) */
  float cur_vapp_hist[TWIP_MOTOR_CUR_HIST][2]; /**< the voltage each of the last duties
                                                    applied (d_eff V_batt) */
  uint32_t n_id_updates;  /**< wheel-ticks the identification used */
} twip_motor_t;

/** Validate cfg and start (no battery reading yet: the fallback voltage). */
twip_status_t twip_motor_init(twip_motor_t *ctx, const twip_motor_cfg_t *cfg);

/** One battery ADC reading (see above). Returns TWIP_OK or why it was
 *  refused; the fallback applies until the next valid reading. */
twip_status_t twip_motor_battery(twip_motor_t *ctx, uint16_t raw, uint8_t valid);

/** The achievable torque range of each wheel at relative speeds w_l, w_r
 *  (rad/s), intersected with +-tau_cap_nm (CTRL_TAU_MAX); remembers the speeds
 *  for twip_motor_drive. NaN -> TWIP_ERR_NAN (speeds taken as 0). */
twip_status_t twip_motor_limits(twip_motor_t *ctx, float w_l_radps, float w_r_radps,
                                float tau_cap_nm);

/** Duties for the torque requests (at the speeds of the last
 *  twip_motor_limits); non-finite request -> 0 duty and TWIP_ERR_NAN. */
twip_status_t twip_motor_drive(twip_motor_t *ctx, float tau_l_nm, float tau_r_nm, float *duty_l,
                               float *duty_r);

/** Getters (NULL ctx: TWIP_ERR_NULL). */
twip_status_t twip_motor_get_limits(const twip_motor_t *ctx, float *lo_l, float *hi_l,
                                    float *lo_r, float *hi_r);
twip_status_t twip_motor_get_achieved(const twip_motor_t *ctx, float *tau_l_nm, float *tau_r_nm);
float twip_motor_vbat_v(const twip_motor_t *ctx);
/** What the supervisor's battery and overcurrent checks get (supervisor.h,
 *  twip_supervisor_set_power): with MOT_DRIVE 1 the filtered battery voltage
 *  (NaN while no valid reading has arrived) and each wheel's armature current
 *  of the last duties (the drive's model, A; MOT_DRIVE 2: the measured current
 *  while the reading is valid and the sensor calibrated); with MOT_DRIVE 0 (a torque-
 *  controlled driver: no ADC, no duty) NaN for all three = no information.
 *  NULL ctx or outputs: TWIP_ERR_NULL. */
twip_status_t twip_motor_get_power(const twip_motor_t *ctx, float *vbat_v, float *i_l_a,
                                   float *i_r_a);
uint32_t twip_motor_adc_invalid_count(const twip_motor_t *ctx);

/** The current-sense ADC readings of this tick (drive 2; every tick, before
 *  twip_motor_drive; with drive 0 / 1 it only validates). raw: 12-bit
 *  conversions, valid: the board's "new conversion" flag, cal_allowed: the
 *  vehicle is disarmed (the zero-offset calibration may run). Each reading
 *  i = (raw / 4095 x adc_vref_v - cur_zero_v - offset) / cur_gain_v_per_a is
 *  validated: flag off -> TWIP_ERR_UNAVAILABLE, raw > 4095 -> TWIP_ERR_RANGE,
 *  raw 0 or 4095 (railed: beyond +-8.25 A, or the sensor open / shorted) ->
 *  TWIP_ERR_INVALID (counted, n_cur_invalid). Returns
 *  TWIP_OK or the first wheel's reason. */
twip_status_t twip_motor_current(twip_motor_t *ctx, const uint16_t raw[2], uint8_t valid,
                                 bool cal_allowed, const int32_t counts[2],
                                 float rad_per_count);
/** A tick without current-sense conversions (the board's flag off): what
 *  twip_motor_current does then, without its other arguments. */
void twip_motor_current_none(twip_motor_t *ctx, bool cal_allowed);
/** The identified motor constants (drive 2 with cur_adapt; else the nominal). */
twip_status_t twip_motor_get_ident(const twip_motor_t *ctx, float r_ohm[2], float ke[2]);
/** Each wheel's current-loop state: measured current (NaN while invalid), the
 *  reading's status, 1 while the loop is closed (0: feed-forward only), the
 *  calibration state (TWIP_MOTOR_CAL_*) and the fallback count. NULL outputs
 *  are skipped; NULL ctx: TWIP_ERR_NULL. */
twip_status_t twip_motor_get_current(const twip_motor_t *ctx, float i_meas_a[2],
                                     int32_t status[2], uint8_t closed[2], uint8_t *cal,
                                     uint32_t *n_fallback);

#endif /* TWIP_MOTOR_H */
