/**
 * @file estimator.h
 * @brief The state the controllers use (x, y, delta, v, omega, theta, theta_dot),
 *        fused from the attitude filter, wheel odometry, the gyro's yaw rate and
 *        UWB position fixes.
 *
 * Scheme (a complementary filter; the realistic-world issue replaces it by an
 * EKF with innovation gating per anchor):
 * - Prediction at the control rate: the heading integrates the gyro yaw rate
 *   (smoother than the encoder difference, and free of wheel slip), the
 *   position dead-reckons with the odometry speed at the midpoint heading.
 * - Correction on every valid UWB fix: the tag sits on the body at height
 *   tag_height_m above the axle, so the axle centre is the tag position minus
 *   the lever arm h*sin(theta) along the heading. The first fix snaps the
 *   position; later fixes blend in with gain uwb_gain (per fix). A fix whose
 *   innovation exceeds uwb_gate_m is rejected and counted; after
 *   uwb_reacquire_n consecutive rejections the estimator re-snaps (so a wrong
 *   dead-reckoned position cannot lock UWB out forever).
 * - The initial heading cannot be observed from a standing start: it is set by
 *   twip_estimator_set_heading() (the EST_YAW0 parameter: the heading the
 *   vehicle is placed at on its stand).
 */
#ifndef TWIP_ESTIMATOR_H
#define TWIP_ESTIMATOR_H

#include "twip/common.h"

typedef struct {
  float dt_s;              /**< control period (1e-3 .. 1e-2) */
  float uwb_gain;          /**< position blend per accepted fix (0 .. 1] */
  float uwb_gate_m;        /**< innovation above this is rejected (> 0) */
  uint16_t uwb_reacquire_n;/**< consecutive rejections before re-snapping (>= 1) */
  float tag_height_m;      /**< UWB tag height above the axle along body z (>= 0) */
} twip_estimator_cfg_t;

extern const twip_estimator_cfg_t twip_estimator_cfg_default;

typedef struct {
  twip_estimator_cfg_t cfg;
  twip_state_t s;          /**< current estimate */
  bool pos_valid;          /**< a UWB fix has initialised the position */
  uint32_t n_fix_accepted; /**< UWB fixes blended in (incl. snaps) */
  uint32_t n_fix_rejected; /**< UWB fixes refused by the innovation gate */
  uint16_t n_consecutive_rejected;
  float last_innovation_m; /**< norm of the last fix's innovation */
} twip_estimator_t;

twip_status_t twip_estimator_init(twip_estimator_t *est, const twip_estimator_cfg_t *cfg);

/** Set the heading (e.g. from the EST_YAW0 parameter). */
twip_status_t twip_estimator_set_heading(twip_estimator_t *est, float delta_rad);

/** Set the position (and forget whether UWB initialised it). */
twip_status_t twip_estimator_set_position(twip_estimator_t *est, float x_m, float y_m);

/**
 * Propagate one control period with the body measurements.
 * theta, theta_rate from the attitude filter; v from odometry; w (yaw rate)
 * from the gyro. Any non-finite input → TWIP_ERR_NAN, estimate unchanged.
 */
twip_status_t twip_estimator_predict(twip_estimator_t *est, float theta_rad,
                                     float theta_rate_radps, float v_mps, float w_radps);

/**
 * Correct with a UWB fix of the tag's horizontal position.
 * Returns TWIP_OK when accepted, TWIP_ERR_RANGE when gated out (counted),
 * TWIP_ERR_NAN for non-finite input (nothing changes).
 */
twip_status_t twip_estimator_uwb_fix(twip_estimator_t *est, float tag_x_m, float tag_y_m);

/** Copy of the current estimate. */
twip_status_t twip_estimator_get(const twip_estimator_t *est, twip_state_t *out);

#endif /* TWIP_ESTIMATOR_H */
