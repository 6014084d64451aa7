/**
 * @file odometry.h
 * @brief Wheel encoders -> forward speed v, yaw rate omega, forward
 *        acceleration dv/dt and a dead-reckoned pose.
 *
 * The encoders sit on the motor shafts, so they measure each wheel's angle
 * RELATIVE TO THE BODY, phi_rel = phi - theta (docs/model.md section 1.4). Their raw values
 * are 16-bit hardware counters that wrap; both count up when the wheel turns
 * forward relative to the body (sign_left/sign_right = -1 flips reversed
 * wiring).
 *
 * Per update:
 *   d = sign * (int16_t)(cnt - last_cnt)      wrap-safe for |d| < 32768
 *   glitch: |d| > max_wheel_speed * dt / rad_per_count * (run + 1), where run
 *     is the number of consecutive glitch ticks of that wheel. A glitch is
 *     counted (glitch_count), the counter latch is KEPT, the accumulators are
 *     not touched and the wheel's velocity is held (tracking loop predicts
 *     only). A one-sample spike therefore costs nothing: the next delta is
 *     measured from the last good latch and is accepted. After
 *     TWIP_ODOMETRY_GLITCH_RELATCH consecutive glitch ticks the jump is taken
 *     as a counter re-seat: the latch moves to the new value without adding
 *     the jump (the motion during those ticks is lost, the loop's phase is
 *     re-aligned, its rate kept).
 *   counts += d (int32), phi_rel = counts * 2 pi / counts_per_rev
 *   per-wheel rate: a 2nd-order (type-2) tracking loop on the measured
 *     relative angle, discretised as an alpha-beta filter whose poles are the
 *     z = e^(sT) images of s^2 + 2 zeta wn s + wn^2 (wn = 2 pi vel_bandwidth_hz,
 *     zeta = vel_damping):
 *       pred  = phi_rel_hat + (rate - theta_rate_avg) dt
 *       res   = phi_rel_meas - pred
 *       phi_rel_hat = pred + alpha res,   rate += (beta/dt) res
 *     The tilt rate (gyro, trapezoid mean of this and the previous call) is
 *     added back INSIDE the predictor, so the loop's rate state is the
 *     absolute wheel rate phi_dot. Why not "relative-rate loop + theta_rate
 *     afterwards": the loop lags by ~23 ms, the gyro does not, so the sum
 *     would carry r * lag * theta_ddot (16 mm/s for a 0.05 rad, 3 Hz wobble
 *     with the wheels still); with the feed-forward the same wobble gives
 *     2.8 mm/s peak (quantisation). The phase is kept as a small error in
 *     counts, so precision does not degrade as the counts grow.
 *   v = r (phi_dot_l + phi_dot_r)/2,  omega = r (phi_dot_r - phi_dot_l)/(2 D)
 *   dv/dt: first-order low-pass (accel_tau_s) of the differenced v.
 *   pose: from the exact count increments plus the tilt increment,
 *     dphi = d*rad_per_count + wrap(theta - theta_prev), ds = r (dphi_l + dphi_r)/2,
 *     ddelta = r (dphi_r - dphi_l)/(2D), midpoint rule
 *     x += ds cos(delta + ddelta/2), y += ds sin(delta + ddelta/2);
 *     x, y are Kahan-summed so long runs do not lose float32 resolution.
 *     The pose therefore has no filter lag, and the tilt's contribution to it
 *     telescopes (bounded by r * |theta change|).
 * The first update only latches the counters and the tilt.
 *
 * Measured performance of the defaults (10 Hz, zeta 0.8, 200 Hz, 1560
 * counts/rev, r = 0.04 m; tests/firmware/test_odometry.py):
 *   - constant speed: no steady-state error (type-2 loop);
 *   - constant acceleration: the rate lags by T (alpha/beta - 1/2) = 23.2 ms
 *     (~2 zeta/wn - T/2), i.e. v is 23 mm/s low per 1 m/s^2 of acceleration;
 *   - quantisation noise of v while cruising at random 0.2..1 m/s:
 *     1.0 mm/s RMS, 3.6 mm/s peak, against 12.7 mm/s RMS for raw count
 *     differencing (one count per tick = 32 mm/s);
 *   - speed step: within 2 % after 60 ms;
 *   - body pitching 0.2 rad at 1 Hz with the wheels on the ground:
 *     |v| <= 1.8 mm/s (0.85 mm/s RMS);
 *   - dv/dt (accel_tau_s = 0.05): 0.017 m/s^2 RMS noise, unbiased on a ramp;
 *     its lag is the loop's ~23 ms plus tau.
 */
#ifndef TWIP_ODOMETRY_H
#define TWIP_ODOMETRY_H
#include "twip/common.h"

enum {
  TWIP_ODOMETRY_LEFT = 0,
  TWIP_ODOMETRY_RIGHT = 1,
  TWIP_ODOMETRY_GLITCH_RELATCH = 3 /**< consecutive glitch ticks before a re-seat */
};

/** Configuration. */
typedef struct {
  uint32_t counts_per_rev;      /**< encoder counts per wheel revolution, 1..65535 (1560) */
  float wheel_radius_m;         /**< r, 0.005 .. 1 m (0.04) */
  float half_track_m;           /**< D, half the wheel distance, 0.01 .. 5 m (0.17) */
  float dt_s;                   /**< update period, 1e-4 .. 0.1 s (0.005) */
  int8_t sign_left;             /**< +1, or -1 for reversed wiring */
  int8_t sign_right;            /**< +1, or -1 for reversed wiring */
  float max_wheel_speed_radps;  /**< |relative wheel rate| beyond which a delta is a glitch (60) */
  float vel_bandwidth_hz;       /**< tracking-loop natural frequency, 0.5 Hz .. 0.15/dt (10) */
  float vel_damping;            /**< tracking-loop damping ratio zeta, 0.3 .. 3 (0.8) */
  float accel_tau_s;            /**< low-pass time constant of dv/dt, 0 .. 1 s (0.05) */
} twip_odometry_cfg_t;

/** Defaults: Table 1 geometry, 1560 CPR, 200 Hz, 10 Hz / 0.8 loop. */
extern const twip_odometry_cfg_t twip_odometry_cfg_default;

/** Odometry state (caller-owned). */
typedef struct {
  twip_odometry_cfg_t cfg;
  float rad_per_count;          /**< 2 pi / counts_per_rev */
  float loop_alpha;             /**< alpha-beta gains of the tracking loop */
  float loop_beta;
  float max_counts_per_tick;    /**< glitch threshold for one tick */
  bool latched;                 /**< false until the first update */
  uint16_t last_cnt[2];         /**< last accepted raw counter values */
  uint8_t glitch_run[2];        /**< consecutive glitch ticks per wheel */
  int32_t counts[2];            /**< accumulated counts, forward positive */
  float loop_err_counts[2];     /**< tracking-loop phase minus measured, counts */
  float wheel_rate_cps[2];      /**< tracking-loop ABSOLUTE wheel rate, counts/s */
  float theta_prev_rad;         /**< tilt at the previous update */
  float theta_rate_radps;       /**< last tilt rate given */
  float v_mps;
  float w_radps;
  float dv_mps2;
  float x_m, y_m, delta_rad;
  float x_comp_m, y_comp_m;     /**< Kahan compensation of x, y */
  uint32_t glitch_count;        /**< glitch ticks, both wheels */
  uint32_t n_updates;           /**< successful updates including the latching one */
} twip_odometry_t;

/** Validate cfg; start unlatched at pose (0, 0, 0). */
twip_status_t twip_odometry_init(twip_odometry_t *ctx, const twip_odometry_cfg_t *cfg);

/**
 * One tick. NULL -> TWIP_ERR_NULL, uninitialised ctx -> TWIP_ERR_STATE,
 * NaN/inf theta or rate -> TWIP_ERR_NAN, |theta| > 2 pi or |rate| > 200 rad/s
 * -> TWIP_ERR_RANGE (state unchanged). Glitches are not errors (TWIP_OK).
 */
twip_status_t twip_odometry_update(twip_odometry_t *ctx, uint16_t cnt_left, uint16_t cnt_right,
                                   float theta_rad, float theta_rate_radps);
/** The same over n_ticks control periods since the last update (missed ticks,
 *  tick.h): the counts' change covers n_ticks x dt_s (the glitch allowance
 *  and the tracking loop's step scale with it); n_ticks = 1 is
 *  twip_odometry_update exactly. n_ticks outside 1..1000 -> TWIP_ERR_RANGE. */
twip_status_t twip_odometry_update_n(twip_odometry_t *ctx, uint16_t cnt_left, uint16_t cnt_right,
                                     float theta_rad, float theta_rate_radps, uint32_t n_ticks);

/** Overwrite the dead-reckoned pose (e.g. from a UWB fix). NaN -> TWIP_ERR_NAN,
 *  |x|,|y| > 1e5 m or |delta| > 100 rad -> TWIP_ERR_RANGE; delta is wrapped. */
twip_status_t twip_odometry_set_pose(twip_odometry_t *ctx, float x_m, float y_m, float delta_rad);

/** Getters (0 for a NULL ctx; the pointer forms return TWIP_ERR_NULL). */
float twip_odometry_v_mps(const twip_odometry_t *ctx);
float twip_odometry_w_radps(const twip_odometry_t *ctx);
float twip_odometry_dv_mps2(const twip_odometry_t *ctx);
uint32_t twip_odometry_glitch_count(const twip_odometry_t *ctx);
twip_status_t twip_odometry_get_pose(const twip_odometry_t *ctx, float *x_m, float *y_m,
                                     float *delta_rad);
/** Absolute wheel angles phi = counts * rad_per_count + theta (latest theta). */
twip_status_t twip_odometry_get_wheel_angles(const twip_odometry_t *ctx, float *left_rad,
                                             float *right_rad);
/** Absolute wheel rates phi_dot (the tracking loops' rate states). */
twip_status_t twip_odometry_get_wheel_rates(const twip_odometry_t *ctx, float *left_radps,
                                            float *right_radps);
twip_status_t twip_odometry_get_counts(const twip_odometry_t *ctx, int32_t *left, int32_t *right);

#endif /* TWIP_ODOMETRY_H */
