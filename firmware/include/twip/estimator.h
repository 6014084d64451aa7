/**
 * @file estimator.h
 * @brief The state the controllers use (x, y, delta, v, omega, theta, theta_dot):
 *        an extended Kalman filter on the pose [x, y, delta] that dead-reckons
 *        with wheel odometry and the gyro's yaw rate at the control rate and is
 *        corrected by every UWB range as it arrives (one scalar update per
 *        anchor), with per-anchor innovation gating.
 *
 * State: x, y (axle centre), delta (heading), and the two scale errors of
 * the dead reckoning, k_v (odometry speed: the wheels' mean radius against
 * the nominal one) and k_w (the gyro's yaw-rate sensitivity): the vehicle
 * moves at (1 + k_v) v and turns at (1 + k_w) w for the measured v and w.
 * v, omega, theta and theta_dot are passed through (v and omega corrected by
 * the scales) from odometry and the attitude filter: they are measured
 * directly at the control rate, and the UWB ranges carry no information on
 * them at 10 Hz. The scales are why the filter can trust its dead reckoning:
 * an MPU-6050's gyro sensitivity is only specified to +-3 % and a worn tyre
 * changes the wheel radius by 1 %, and on a circle a 1 % yaw-rate error turns
 * the heading 3.6 deg per lap; without k_w the filter has to keep its process
 * noise high enough to follow that drift, and then follows the range noise
 * too (docs/performance.md, "The estimator's scale states"). Both are
 * observable while the vehicle moves (through the position increments) and
 * keep their value at standstill (their random walk is tiny), clamped to
 * |k| <= scale_max. A gyro yaw-bias state was considered and left out: the
 * bias is calibrated at start-up while the vehicle is held still, and its
 * residual drifts the heading by < 0.6 deg/min, which the ranges correct.
 *
 * Prediction (every control tick, dt = cfg.dt_s), with v' = (1 + k_v) v,
 * w' = (1 + k_w) w and the midpoint heading d_m = delta + w' dt / 2:
 *     x += v' cos(d_m) dt,  y += v' sin(d_m) dt,  delta += w' dt
 * The state moves every tick; the covariance does not. Its transition is
 * accumulated, Phi = F_n ... F_1 with F = dstate'/dstate, which keeps the
 * structure I + (rows x, y: columns delta, k_v, k_w; row delta: column k_w):
 *     Phi_xd += -v' sin(d_m) dt      Phi_xv += v cos(d_m) dt
 *     Phi_xw += -v' sin(d_m) dt (Phi_dw + w dt / 2)   (and y with cos, sin)
 *     Phi_dw += w dt
 * together with the process noise of those ticks (q_v^2 dt u u^T + q_p^2 dt I2
 * on the position, u = (cos d_m, sin d_m): odometry speed noise is along the
 * track; q_w^2 dt on the heading; q_kv^2 dt and q_kw^2 dt on the scales), and
 * P = Phi P Phi^T + Q is formed only when it is needed: before a range
 * update, a snap or a new heading prior, and at least every cov_ticks ticks
 * (a UWB dropout). Between two ranges (25 ms at 4 x 10 Hz) this is the
 * product of the per-tick EKF steps, except that each tick's process noise
 * enters at the end of the interval instead of being carried through the
 * later ticks' F (a second-order term: a heading noise's effect on the
 * position within the interval). It keeps the typical control tick free of
 * the 5 x 5 matrix products. twip_estimator_get_cov returns the covariance
 * as of now. P is kept symmetric, its diagonal within [var_floor,
 * pos_var_max] / [var_floor, yaw_var_max] / [var_floor, scale_var_max]
 * (covariance floors and ceilings), so dead reckoning through a UWB dropout
 * grows the covariance without bound problems.
 *
 * Measurement (twip_estimator_uwb_range, anchor i at A_i): the tag sits on the
 * body at tag_height_m above the axle, so with a = tag_height_m sin(theta)
 *     tag = (x + a cos delta, y + a sin delta, axle_height_m + tag_height_m cos theta)
 *     h_i = |tag - A_i|,  H = [dx/h, dy/h, a (-dx sin delta + dy cos delta)/h]
 * (H is 0 on k_v and k_w: the ranges see the scales only through their
 * correlation with the pose). (dx, dy: horizontal components of tag - A_i). Innovation nu = r - h_i,
 * S = H P H^T + uwb_sigma_m^2, NIS = nu^2 / S. NIS > gate_nis (a chi^2 1-dof
 * threshold; 10.83 = 99.9 %) rejects the range as an outlier / NLOS range:
 * counted per anchor, nothing else changes. Otherwise K = P H^T / S,
 * state += K nu, P = P - (P H^T)(P H^T)^T / S (the upper triangle, mirrored),
 * then conditioned (symmetric, floored, correlations below 1).
 * NLOS quarantine: a biased anchor (NLOS, e.g. +0.5 m with sigma 0.1 m) is
 * mostly gated, but the few biased ranges whose noise brings them under the
 * gate would pull the estimate toward the bias, which lets more through. So a
 * gated range puts its anchor in quarantine: its next quarantine_n ranges must
 * pass the tighter quarantine_nis gate (default 2.7: |nu| < 1.6 sigma_S), and
 * any range gated meanwhile restarts the quarantine. A healthy anchor leaves
 * quarantine after quarantine_n ranges; an NLOS anchor stays out.
 *
 * Initialisation and re-acquisition: the position is unknown until the UWB
 * solver's least-squares fixes initialise it. A snap (twip_estimator_uwb_fix
 * with the tag's horizontal position) sets the axle position (tag minus lever
 * arm) with variance pos0_sigma_m^2. Ranges before that are refused
 * (TWIP_ERR_STATE). After reacquire_n consecutive gated ranges (counted across
 * all anchors; any accepted range resets the count) the filter is assumed
 * lost: the next snap re-sets the position the same way and raises the heading
 * variance to at least yaw0_sigma_rad^2 (so a wrong heading can be corrected
 * from motion again) — a wrong state cannot lock UWB out forever.
 *
 * Start-up confirmation and the fix check (twip_estimator_uwb_offer_fix, what
 * the firmware calls with every valid fix). One fix is not evidence enough:
 * with three anchors in 2-D (the usual first fix with staggered anchors: the
 * fourth has not reported yet) only one range is redundant, and with A0 and
 * A2 on the diagonal y = x a single gross outlier on A1 (about -2 m) moves the
 * fix to the start pose's mirror across y = x with an RMS residual of
 * 0.003-0.07 m, far under the solver's max_residual_m (docs/performance.md,
 * "Findings"). So the first offered fix snaps the position provisionally
 * (pos_init: ranges are used from then on) and each further fix is compared
 * with the running estimate: one within init_tol_m counts (n_confirm). One
 * further away becomes the candidate (cand_*, dead-reckoned like the
 * estimate); if the next fix agrees with the candidate instead, the position
 * re-snaps to the mean of the two with n_confirm = 2 (n_init_restarts), and
 * if it agrees with neither it becomes the candidate. A lone bad fix
 * therefore never moves the estimate. pos_valid (what TRACK needs) is set
 * once n_confirm reaches init_fixes. After that, fix_lost_n valid fixes in a row further
 * than fix_gate_m from the estimate mean the filter is lost (n_lost_by_fix)
 * even while some ranges are still accepted: a mirror state agrees with the
 * two anchors on the mirror axis and disagrees with the other two, so the
 * consecutive-gated count above never fills. The re-acquisition then snaps to
 * the next fix and confirms it the same way (pos_valid stays set: tracking
 * goes on). fix_lost_n = 0 turns the check off; init_fixes = 1 makes the
 * first fix valid at once (the behaviour before the confirmation).
 * twip_estimator_uwb_fix snaps and confirms at once (a vetted fix).
 *
 * Heading: twip_estimator_set_heading (the EST_YAW0 parameter: the heading the
 * vehicle is placed at) is the prior, with variance yaw0_sigma_rad^2; the
 * heading becomes observable from the ranges as soon as the vehicle moves
 * (the position increments along the heading).
 *
 * Units: q_v_mps in m/s/sqrt(Hz) (= m/sqrt(s)), q_w_radps in rad/s/sqrt(Hz),
 * q_p_m in m/sqrt(s).
 */
#ifndef TWIP_ESTIMATOR_H
#define TWIP_ESTIMATOR_H

#include "twip/common.h"

#define TWIP_EST_N_ANCHORS 4
#define TWIP_EST_N_STATES 5

/** TWIP_EST_N_ANCHORS again, visible to cffi. */
enum { TWIP_EST_NUM_ANCHORS = TWIP_EST_N_ANCHORS, TWIP_EST_NUM_STATES = TWIP_EST_N_STATES };

/** Index of each state in P. */
enum { TWIP_EST_X = 0, TWIP_EST_Y = 1, TWIP_EST_DELTA = 2, TWIP_EST_KV = 3, TWIP_EST_KW = 4 };

/** Outcome of the last range of an anchor (twip_est_anchor_diag_t.last_result). */
enum {
  TWIP_EST_RANGE_NONE = 0,     /**< no range processed yet */
  TWIP_EST_RANGE_ACCEPTED = 1, /**< used in a measurement update */
  TWIP_EST_RANGE_GATED = 2     /**< rejected by the innovation gate (outlier / NLOS) */
};

typedef struct {
  float dt_s;              /**< control period (1e-3 .. 1e-2) */
  float q_v_mps;           /**< odometry speed noise density, m/s/sqrt(Hz) [0, 10] */
  float q_w_radps;         /**< yaw-rate noise density, rad/s/sqrt(Hz) [0, 10] */
  float q_p_m;             /**< position random walk (slip), m/sqrt(s) [0, 10] */
  float uwb_sigma_m;       /**< UWB range noise standard deviation (0.001 .. 10] */
  float gate_nis;          /**< chi^2 (1 dof) gate on the normalised innovation squared (0.1 .. 1000] */
  uint16_t uwb_reacquire_n;/**< consecutive gated ranges before re-snapping (>= 1) */
  float tag_height_m;      /**< UWB tag height above the axle along body z [0, 2] */
  float axle_height_m;     /**< axle height above the floor (wheel radius) [0, 2] */
  float yaw0_sigma_rad;    /**< standard deviation of the heading prior (0.001 .. 4] */
  float pos0_sigma_m;      /**< standard deviation of a snapped position (0.001 .. 10] */
  uint16_t quarantine_n;   /**< after a gated range, this many of the anchor's next ranges
                                must pass quarantine_nis (0: off) [0, 1000] */
  float quarantine_nis;    /**< the tighter NIS gate of a quarantined anchor (0.1 .. gate_nis] */
  float anchor_m[TWIP_EST_N_ANCHORS][3]; /**< anchor positions (X, Y, Z), |coord| <= 1000 */
  uint16_t init_fixes;     /**< agreeing LS fixes (the snap's included) before pos_valid [1, 100] (3) */
  float init_tol_m;        /**< a fix confirms an unconfirmed estimate within this distance [0.01, 10] (0.5) */
  float fix_gate_m;        /**< a running filter disagrees with a fix beyond this distance [0.1, 100] (1.0) */
  uint16_t fix_lost_n;     /**< disagreeing fixes in a row before the filter is lost (0 off) [0, 1000] (5) */
  float kv0_sigma;         /**< standard deviation of the speed-scale prior k_v [0, 0.5] (0: the state is off) */
  float kw0_sigma;         /**< standard deviation of the yaw-rate-scale prior k_w [0, 0.5] (0: off) */
  float q_kv_rts;          /**< random walk of k_v, 1/sqrt(s) [0, 0.1] */
  float q_kw_rts;          /**< random walk of k_w, 1/sqrt(s) [0, 0.1] */
  float scale_max;         /**< |k_v|, |k_w| clamp [0.001, 0.5] */
  uint16_t cov_ticks;      /**< the covariance is propagated at least every this many ticks [1, 200] */
} twip_estimator_cfg_t;

extern const twip_estimator_cfg_t twip_estimator_cfg_default;

/** Per-anchor diagnostics (what the runner logs as "rejected UWB ranges"). */
typedef struct {
  uint32_t n_accepted;       /**< ranges used in an update */
  uint32_t n_gated;          /**< ranges rejected by the innovation gate */
  uint32_t n_consecutive_gated; /**< gated in a row on this anchor */
  float last_range_m;        /**< last range processed (accepted or gated) */
  float last_innovation_m;   /**< its innovation r - h (before the update) */
  float last_nis;            /**< its normalised innovation squared */
  uint32_t quarantine_left;  /**< ranges still to pass the tighter quarantine gate */
  uint8_t last_result;       /**< TWIP_EST_RANGE_* */
} twip_est_anchor_diag_t;

typedef struct {
  twip_estimator_cfg_t cfg;
  twip_state_t s;          /**< current estimate */
  float kv;                /**< speed scale error k_v: the vehicle moves at (1 + k_v) v_odometry */
  float kw;                /**< yaw-rate scale error k_w: it turns at (1 + k_w) w_gyro */
  float P[TWIP_EST_N_STATES][TWIP_EST_N_STATES]; /**< covariance of (x, y, delta, k_v, k_w) as of
                                the last propagation (twip_estimator_get_cov: as of now) */
  float phi[7];            /**< accumulated transition since then: xd, xv, xw, yd, yv, yw, dw */
  float qacc[6];           /**< accumulated process noise: xx, xy, yy, dd, kv, kw */
  uint16_t n_pending;      /**< ticks accumulated in phi / qacc */
  bool pos_valid;          /**< the position is confirmed (init_fixes agreeing UWB fixes) */
  bool pos_init;           /**< a UWB fix has initialised the estimate (ranges are used) */
  bool reacquire_pending;  /**< lost: the next LS fix re-snaps the position */
  uint32_t n_fix_snaps;    /**< LS fixes used to (re)initialise the position */
  uint32_t n_reacquired;   /**< of which re-acquisitions after consecutive gating */
  uint32_t n_consecutive_gated; /**< gated ranges in a row, across anchors */
  uint32_t n_range_accepted;    /**< totals over the anchors */
  uint32_t n_range_gated;
  uint8_t accepted_mask;   /**< bit i: a range of anchor i was accepted since the last predict
                                (in the firmware: this tick) */
  uint8_t gated_mask;      /**< bit i: a range of anchor i was gated since the last predict */
  twip_est_anchor_diag_t anchor[TWIP_EST_N_ANCHORS];
  uint32_t n_confirm;      /**< fixes agreeing with the estimate since the last snap (incl. it) */
  float cand_x_m;          /**< unconfirmed estimate: the last disagreeing fix (axle), */
  float cand_y_m;          /**< dead-reckoned like the estimate */
  uint32_t cand_n;         /**< 1 while that candidate exists, else 0 */
  uint32_t n_init_restarts;   /**< unconfirmed estimates replaced by two agreeing fixes */
  uint32_t n_fix_disagree;    /**< valid fixes in a row beyond fix_gate_m of the running estimate */
  uint32_t n_lost_by_fix;     /**< times the fix check declared the filter lost */
  float last_fix_dist_m;   /**< distance of the last offered fix from the estimate (axle) */
} twip_estimator_t;

/** Validate cfg (NULL, NaN, ranges) and start: pose 0, position not valid,
 *  P = diag(pos_var_max, pos_var_max, yaw0_sigma^2). ctx unchanged on error. */
twip_status_t twip_estimator_init(twip_estimator_t *est, const twip_estimator_cfg_t *cfg);

/** Set the heading prior (e.g. EST_YAW0): delta = delta_rad, its variance
 *  yaw0_sigma_rad^2, its cross-covariances 0. */
twip_status_t twip_estimator_set_heading(twip_estimator_t *est, float delta_rad);

/** Set the position (and forget whether UWB initialised it: the next LS fix snaps). */
twip_status_t twip_estimator_set_position(twip_estimator_t *est, float x_m, float y_m);

/**
 * Propagate one control period with the body measurements.
 * theta, theta_rate from the attitude filter; v from odometry; w (yaw rate)
 * from the gyro. Any non-finite input → TWIP_ERR_NAN, estimate unchanged.
 */
twip_status_t twip_estimator_predict(twip_estimator_t *est, float theta_rad,
                                     float theta_rate_radps, float v_mps, float w_radps);
/** The same over n_ticks control periods (missed ticks, tick.h): the pose,
 *  Phi and Q integrate n_ticks x dt_s; n_ticks = 1 is twip_estimator_predict
 *  exactly. n_ticks outside 1..1000 -> TWIP_ERR_RANGE. */
twip_status_t twip_estimator_predict_n(twip_estimator_t *est, float theta_rad,
                                       float theta_rate_radps, float v_mps, float w_radps,
                                       uint32_t n_ticks);

/**
 * Offer a least-squares UWB fix of the tag's horizontal position (from uwb.c).
 * Snaps and confirms at once (pos_valid; no confirmation by later fixes: the
 * caller has vetted the fix; the firmware uses twip_estimator_uwb_offer_fix).
 * Used only to initialise / re-acquire: returns TWIP_OK when it snapped the
 * position, TWIP_ERR_STATE when the filter is running on ranges (pos_init, no
 * re-acquisition pending) and does not need it (nothing changes), TWIP_ERR_NAN for non-finite input, TWIP_ERR_RANGE
 * for |coord| > 1000 m.
 */
twip_status_t twip_estimator_uwb_fix(twip_estimator_t *est, float tag_x_m, float tag_y_m);

/**
 * Offer a valid least-squares UWB fix (tag horizontal position) under the
 * start-up confirmation and the fix check (see the file comment). Returns 1
 * when it snapped the position (first fix, re-snap of an unconfirmed
 * estimate to two agreeing fixes, re-acquisition), 0 when it was only compared with the estimate
 * (confirming it, kept as the candidate, or counted by the fix check), or a
 * negative twip_status_t
 * with nothing changed:
 * TWIP_ERR_NULL, TWIP_ERR_NAN (non-finite), TWIP_ERR_RANGE (|coord| > 1000 m).
 */
int twip_estimator_uwb_offer_fix(twip_estimator_t *est, float tag_x_m, float tag_y_m);

/**
 * One UWB range to anchor `anchor` (0..3): scalar EKF update with gating.
 * Returns 1 accepted, 0 gated (counted in the anchor's diagnostics), or a
 * negative twip_status_t with nothing changed: TWIP_ERR_NULL,
 * TWIP_ERR_INVALID (anchor >= 4), TWIP_ERR_NAN, TWIP_ERR_RANGE (range < 0 or
 * > 1000 m), TWIP_ERR_STATE (position not initialised yet),
 * TWIP_ERR_DEGENERATE (tag on the anchor's vertical, or numerics).
 */
int twip_estimator_uwb_range(twip_estimator_t *est, uint8_t anchor, float range_m);

/** The covariance of (x, y, delta, k_v, k_w) as of now (the pending ticks
 *  included; nothing changes in est). */
twip_status_t twip_estimator_get_cov(const twip_estimator_t *est,
                                     float out[TWIP_EST_N_STATES][TWIP_EST_N_STATES]);

/** The scale estimates k_v (speed) and k_w (yaw rate); either pointer may be NULL. */
twip_status_t twip_estimator_get_scales(const twip_estimator_t *est, float *kv, float *kw);

/** Copy of the current estimate. */
twip_status_t twip_estimator_get(const twip_estimator_t *est, twip_state_t *out);

/** Copy of one anchor's diagnostics (TWIP_ERR_INVALID for anchor >= 4). */
twip_status_t twip_estimator_get_anchor(const twip_estimator_t *est, uint8_t anchor,
                                        twip_est_anchor_diag_t *out);

#endif /* TWIP_ESTIMATOR_H */
