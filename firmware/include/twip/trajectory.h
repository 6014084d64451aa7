/**
 * @file trajectory.h
 * @brief Reference trajectories of model.md section 3 (circle, trifolium,
 *        hexagon), evaluated analytically at a time t.
 *
 * Every evaluation returns position, heading (wrapped to (-pi, pi]), speed
 * v_r, yaw rate omega_r and their time derivatives, all in closed form (no
 * numeric differencing). The time is reduced modulo the trajectory's period
 * before any trigonometry so that float32 stays accurate for long runs (the
 * remaining error is the float32 resolution of t itself).
 *
 * - Circle: x = R cos(w t), y = R sin(w t), delta = w t + pi/2 with
 *   w = v / R (counter-clockwise); v_r, omega_r constant.
 * - Trifolium: x = rho cos(3ct) cos(ct), y = rho cos(3ct) sin(ct);
 *   v_r = |p'|, omega_r = (x'y'' - y'x'')/v_r^2, delta_r = atan2(y', x');
 *   period pi / c. The speed never vanishes (v_r >= rho c).
 * - Hexagon: regular, centre at the origin, circumradius R, first vertex
 *   (R, 0), driven counter-clockwise at constant speed. Side k runs from
 *   vertex k to vertex k+1 with heading 2pi/3 + k pi/3; v_r is constant,
 *   omega_r = 0 and both derivatives are 0 on the sides. The 60 degree
 *   heading jump at a vertex is not represented by an impulse in omega_r
 *   (the reference is right-continuous: at a vertex time the new side is
 *   returned).
 */
#ifndef TWIP_TRAJECTORY_H
#define TWIP_TRAJECTORY_H
#include "twip/common.h"

/** Trajectory shapes. */
typedef enum {
  TWIP_TRAJ_CIRCLE = 0,
  TWIP_TRAJ_TRIFOLIUM = 1,
  TWIP_TRAJ_HEXAGON = 2
} twip_traj_type_t;

/** Trajectory configuration. Only the fields of the selected type are used,
 *  but all are validated (finite, > 0, and at most the limits below). */
typedef struct {
  twip_traj_type_t type;
  float circle_radius_m;     /**< R, (0, 1000] m; default 1 */
  float circle_speed_mps;    /**< v_r, (0, 10] m/s; default 0.5 (omega_r = v/R) */
  float trifolium_rho_m;     /**< rho, (0, 1000] m; default 5 */
  float trifolium_c_radps;   /**< c, (0, 10] rad/s; default 0.05 */
  float hexagon_radius_m;    /**< circumradius = side length, (0, 1000] m; default 2 */
  float hexagon_speed_mps;   /**< v_r, (0, 10] m/s; default 0.5 */
} twip_traj_cfg_t;

/** Trajectory object (caller owned). Treat as opaque; fill by twip_traj_init. */
typedef struct {
  twip_traj_cfg_t cfg;
  float period_s;   /**< time of one lap / period */
  int initialised;  /**< 1 after a successful init */
} twip_traj_t;

/** Default: the paper's circle (R = 1 m, 0.5 m/s) with the other shapes'
 *  defaults of model.md section 3 filled in. */
extern const twip_traj_cfg_t twip_traj_cfg_default;

/** Validate cfg and set up traj. Errors: NULL, NAN (non-finite field),
 *  RANGE (field out of range), INVALID (unknown type). On error traj is
 *  left unchanged. */
twip_status_t twip_traj_init(twip_traj_t *traj, const twip_traj_cfg_t *cfg);

/** Reference at time t_s >= 0 (t = 0 at release). Errors: NULL, STATE (traj
 *  not initialised), NAN (t not finite), RANGE (t < 0). On error *out is left
 *  unchanged. */
twip_status_t twip_traj_eval(const twip_traj_t *traj, float t_s, twip_ref_t *out);

/** Period (lap time) in seconds: circle 2 pi R / v, trifolium pi / c,
 *  hexagon 6 R / v. Errors: NULL, STATE. */
twip_status_t twip_traj_period(const twip_traj_t *traj, float *period_s);

/** Start pose of model.md section 3 (the vehicle's pose at release), defined
 *  relative to the reference point at t = 0 so that it equals the paper's
 *  values for the default sizes:
 *  - circle: (R + 0.3, -0.3), delta = 2 pi / 3        -> (1.3, -0.3) [3p]
 *  - trifolium: (rho + 0.3, -1.3), delta = 0.6 pi     -> (5.3, -1.3) [3p]
 *  - hexagon: (R + 0.3, 0), 0.3 m radially outside the first vertex, with the
 *    first side's heading 2 pi / 3 (so the initial heading error is 0)
 *    [choice]                                          -> (2.3, 0)
 *  Errors: NULL, STATE. Outputs untouched on error. */
twip_status_t twip_traj_start_pose(const twip_traj_t *traj, float *x_m, float *y_m,
                                   float *delta_rad);

#endif /* TWIP_TRAJECTORY_H */
