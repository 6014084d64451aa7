/**
 * @file attitude.h
 * @brief Complementary filter for the body tilt theta, its rate and the
 *        heading (yaw) rate, from one MPU-6050 sample per control tick.
 *
 * Per update (dt = cfg.dt_s, K = tau/(tau + dt), docs/model.md section 6):
 *   gyro  = sample gyro - gyro bias                  (bias: calibration hook)
 *   accel, gyro rotated by -trim about body y        (trim = cfg.trim_y_rad, the
 *                 level trim: the tilt the accelerometer reads when the body is
 *                 level; x' = x cos(trim) + z sin(trim), z' = z cos(trim) - x sin(trim);
 *                 skipped for trim 0, so a zero trim leaves the sample bit for bit)
 *   theta_rate  = gyro_y - b                         (pitch rate, body y; b the online
 *                 bias estimate, 0 unless bias_tau_s > 0)
 *   theta_ddot  = (theta_rate - previous theta_rate)/dt   (0 on the first update)
 *   theta_pred  = theta + (theta_rate + previous theta_rate)/2 dt   (trapezoid:
 *                 the rectangle rule would put the estimate dt/2 ahead)
 *   f = accel with the non-gravity specific force of the mount point removed,
 *       using theta_pred as the current tilt:
 *         f_x -= a cos(theta) + h theta_ddot      (axle acceleration, tangential)
 *         f_z -= a sin(theta) - h theta_rate^2    (axle acceleration, centripetal)
 *       with a = fwd_accel_mps2 (axle forward acceleration from odometry, 0 if
 *       unknown) and h = mount_height_m.
 *   theta_acc   = atan2(-f_x, f_z)
 *   accel used only while | |f|/g - 1 | < accel_gate (|f| the 3-axis norm);
 *   otherwise the sample is "gated": theta = theta_pred and n_gated += 1.
 *   theta = K theta_pred + (1 - K) theta_acc   (blended on the short arc), wrapped
 *   b -= (1 - K) (theta_acc - theta_pred) / bias_tau_s   (bias_tau_s > 0, accel used;
 *                 |b| <= 0.05 rad/s): the integral path of a PI complementary
 *                 filter, theta' = w - b + kp e, b' = -kp e / T_b with kp = 1/tau.
 *                 A constant rate error (the calibration's residue, the bias's
 *                 random walk, the yaw rate the gyro's misalignment and cross-axis
 *                 sensitivity put on its y axis) then leaves no tilt error; without
 *                 it a rate error c tilts the estimate by c tau.
 *   yaw_rate    = gyro_z cos(theta) - gyro_x sin(theta)
 * The first update after init/reset sets theta from the accelerometer alone
 * (no gate; three fixed-point passes of the fwd_accel compensation).
 *
 * Not compensated: the IMU's centripetal terms from yawing (they act mostly on
 * body y, which theta_acc does not use) and accelerometer bias (calibrate).
 *
 * Measured (tests/firmware/test_attitude.py, defaults):
 *   - static tilt with 3 mg accel and 0.04 deg/s gyro noise per sample:
 *     0.014 deg RMS (theory sigma_a/g sqrt((1-K)/(1+K)) = 2.4e-4 rad);
 *   - step response: 1 - K^n, 63.0 % after tau (effective time constant
 *     dt / ln(1 + dt/tau) = tau + dt/2);
 *   - body pitching 0.1 rad at 2 Hz with the IMU 0.1 m above the axle:
 *     0.95 mrad peak error with the mount compensation (what is left is the
 *     dt/2 lag of the differenced gyro), 32 mrad without;
 *   - 1 m/s^2 forward acceleration not passed in: tilt off by atan(a/g)
 *     = 0.10 rad; passed in: < 1e-4 rad.
 */
#ifndef TWIP_ATTITUDE_H
#define TWIP_ATTITUDE_H
#include "twip/common.h"
#include "twip/imu.h"

/** Configuration. */
typedef struct {
  float dt_s;            /**< update period, 1e-3 .. 1e-2 s */
  float tau_s;           /**< filter time constant, 0.01 .. 10 s (default 0.4) */
  float accel_gate;      /**< relative |f|/g deviation allowed, (0, 1] (default 0.15) */
  float mount_height_m;  /**< IMU height above the axle along body z, |h| <= 1 m (default 0.1) */
  float g_mps2;          /**< gravity, 9 .. 10.5 (default 9.80665, as the IMU scale) */
  float trim_y_rad;      /**< level trim (ATT_TRIM_Y): the accelerometer's tilt reading with the
                              body level, |trim| <= 0.1745 rad (10 deg; default 0) */
  float bias_tau_s;      /**< time constant of the online pitch-rate bias estimate (ATT_BIAS_TAU),
                              0 (off, the default) or 1 .. 1000 s */
} twip_attitude_cfg_t;

/** Defaults: dt 5 ms (200 Hz), tau 0.4 s, gate 0.15, h 0.1 m, g 9.80665. */
extern const twip_attitude_cfg_t twip_attitude_cfg_default;

/** Filter state (caller-owned). */
typedef struct {
  twip_attitude_cfg_t cfg;
  float k;                    /**< tau/(tau + dt) */
  float gyro_bias_radps[3];   /**< subtracted from every gyro sample */
  float theta_rad;            /**< tilt estimate, wrapped to (-pi, pi] */
  float theta_rate_radps;     /**< bias-corrected gyro y */
  float theta_accel_radps2;   /**< differenced gyro y (0 on first update) */
  float yaw_rate_radps;       /**< heading rate from body rates */
  float theta_acc_rad;        /**< last accelerometer tilt (compensated) */
  float rate_bias_radps;      /**< online pitch-rate bias estimate (0 unless bias_tau_s > 0) */
  bool initialised;           /**< false until the first update after init/reset */
  bool accel_used;            /**< the last update blended the accelerometer */
  uint32_t n_updates;         /**< successful updates since init/reset */
  uint32_t n_gated;           /**< updates whose accelerometer was gated out */
  float accel_ref_mps2;       /**< |f| at rest the gate compares with (init: cfg g_mps2) */
  float trim_cos;             /**< cos(cfg.trim_y_rad) */
  float trim_sin;             /**< sin(cfg.trim_y_rad) */
  float accel_body_mps2[3];   /**< the last sample's specific force in body axes (trimmed) */
} twip_attitude_t;

/** Validate cfg and start ctx uninitialised with zero gyro bias. */
twip_status_t twip_attitude_init(twip_attitude_t *ctx, const twip_attitude_cfg_t *cfg);

/**
 * One filter step. NULL -> TWIP_ERR_NULL, ctx not initialised -> TWIP_ERR_STATE,
 * NaN/inf in the sample's accel/gyro or in fwd_accel_mps2 -> TWIP_ERR_NAN,
 * |fwd_accel_mps2| > 100 -> TWIP_ERR_RANGE. On error the state is unchanged.
 */
twip_status_t twip_attitude_update(twip_attitude_t *ctx, const twip_imu_sample_t *s,
                                   float fwd_accel_mps2);
/** The same step over n_ticks periods since the last sample (missed ticks or
 *  failed reads: the gyro is integrated over n_ticks x dt_s and the blend gain
 *  is tau / (tau + n_ticks dt); n_ticks = 1 is twip_attitude_update exactly).
 *  n_ticks outside 1..1000 -> TWIP_ERR_RANGE. */
twip_status_t twip_attitude_update_n(twip_attitude_t *ctx, const twip_imu_sample_t *s,
                                     float fwd_accel_mps2, uint32_t n_ticks);

/**
 * Set the gyro bias (body axes, rad/s) subtracted from every later sample.
 * NaN -> TWIP_ERR_NAN; any |bias| > 1 rad/s (beyond the MPU-6050's +-40 deg/s
 * worst-case zero-rate offset) -> TWIP_ERR_RANGE.
 */
twip_status_t twip_attitude_set_gyro_bias(twip_attitude_t *ctx, const float bias_radps[3]);

/**
 * Set the accelerometer's reading of 1 g at rest (m/s^2; the gyro calibration's
 * mean |f|): the gate then passes ||f|/ref - 1| < accel_gate, so a unit's own
 * offset and scale errors do not close it. A reading within 0.5 % of g_mps2
 * (local gravity's spread over the Earth is +-0.3 %) keeps g_mps2. NaN ->
 * TWIP_ERR_NAN; outside 0.5 .. 1.5 g_mps2 -> TWIP_ERR_RANGE. Kept by reset, set
 * to g_mps2 by init.
 */
twip_status_t twip_attitude_set_accel_ref(twip_attitude_t *ctx, float ref_mps2);

/**
 * Set the level trim (cfg.trim_y_rad) without forgetting the estimate.
 * NaN -> TWIP_ERR_NAN; |trim| > 0.1745 rad -> TWIP_ERR_RANGE (unchanged).
 */
twip_status_t twip_attitude_set_trim(twip_attitude_t *ctx, float trim_y_rad);

/**
 * The level trim from the mean specific force of a still window (body axes,
 * untrimmed) with the body held at stand_tilt_rad (0: a level stand):
 * trim = atan2(-f_x, f_z) - stand_tilt. The one pitch angle absorbs what
 * tilts the accelerometer's reading at rest: the mount's pitch misalignment,
 * the x zero-g offset (about offset/g) and the z-into-x cross-axis term.
 * NULL -> TWIP_ERR_NULL, NaN -> TWIP_ERR_NAN, f_z <= 0 or |trim| > 0.1745 rad
 * -> TWIP_ERR_RANGE (*trim_y_rad unchanged).
 */
twip_status_t twip_attitude_level_trim(const float accel_mean_mps2[3], float stand_tilt_rad,
                                       float *trim_y_rad);

/** Forget the estimate (next update re-initialises from the accelerometer);
 *  keeps cfg and gyro bias, zeroes the counters. */
twip_status_t twip_attitude_reset(twip_attitude_t *ctx);

/** Getters (return 0 for a NULL ctx). */
float twip_attitude_theta_rad(const twip_attitude_t *ctx);
float twip_attitude_theta_rate_radps(const twip_attitude_t *ctx);
float twip_attitude_yaw_rate_radps(const twip_attitude_t *ctx);
uint32_t twip_attitude_n_gated(const twip_attitude_t *ctx);

#endif /* TWIP_ATTITUDE_H */
