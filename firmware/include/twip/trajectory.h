/**
 * @file trajectory.h
 * @brief Reference trajectories of docs/model.md section 3 (circle, trifolium,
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
 * - Path (TWIP_TRAJ_PATH): a user's path loaded as a twip_path_t (below):
 *   piecewise-cubic x(t), y(t) on uniform knots. The firmware evaluates the
 *   cubics and their derivatives analytically: v_r = |p'|,
 *   delta_r = atan2(y', x'), omega_r = (x'y'' - y'x'')/v_r^2,
 *   dv_r = (x'x'' + y'y'')/v_r, domega_r = (x'y''' - y'x''')/v_r^2
 *   - 2 omega_r dv_r / v_r. Period = n_seg x seg_s. Beyond the end: a closed
 *   path repeats; an open one holds its final point with v_r = omega_r = 0
 *   (and zero derivatives) at its final heading. Start pose: the path's point
 *   at t = 0 with heading delta_r(0) (no offset).
 */
#ifndef TWIP_TRAJECTORY_H
#define TWIP_TRAJECTORY_H
#include "twip/common.h"

/** Trajectory shapes. */
typedef enum {
  TWIP_TRAJ_CIRCLE = 0,
  TWIP_TRAJ_TRIFOLIUM = 1,
  TWIP_TRAJ_HEXAGON = 2,
  TWIP_TRAJ_PATH = 3 /**< a loaded twip_path_t (twip_traj_init_path / twip_path_load) */
} twip_traj_type_t;

/** Most segments of a twip_path_t. */
#define TWIP_PATH_MAX_SEG 64
/** The macro, visible to Python (cffi sees the preprocessed header). */
enum { TWIP_PATH_SEG_CAPACITY = TWIP_PATH_MAX_SEG };

/** One cubic segment in local time tau in [0, seg_s):
 *  x(tau) = x[0] + x[1] tau + x[2] tau^2 + x[3] tau^3 (m, m/s, m/s^2, m/s^3),
 *  y likewise. */
typedef struct {
  float x[4];
  float y[4];
} twip_path_seg_t;

/**
 * A user's path: n_seg cubic segments of seg_s seconds each (uniform knots),
 * segment k covering t in [k seg_s, (k + 1) seg_s). Caller owned; 2060 bytes.
 * Validation (twip_path_validate), first failure wins:
 * - NULL path -> TWIP_ERR_NULL;
 * - closed not 0/1 -> TWIP_ERR_INVALID; n_seg outside 1..TWIP_PATH_MAX_SEG ->
 *   TWIP_ERR_RANGE;
 * - seg_s not finite -> TWIP_ERR_NAN; outside [0.05, 10] s -> TWIP_ERR_RANGE;
 * - per segment: a coefficient not finite -> TWIP_ERR_NAN; |x[0]|, |y[0]|
 *   > 1000 m, |x[1]| > 10, |x[2]| > 100, |x[3]| > 1000 (same for y) ->
 *   TWIP_ERR_RANGE;
 * - C0 / C1 continuity at every inner knot (and from the end back to the
 *   start when closed): position within 2 mm, velocity within 2 mm/s (plus
 *   float32 rounding of the terms) -> TWIP_ERR_INVALID;
 * - the speed |p'| sampled 17 times per segment (both ends included) below
 *   0.02 m/s (the heading would be undefined) -> TWIP_ERR_DEGENERATE; above
 *   10 m/s -> TWIP_ERR_RANGE.
 */
typedef struct {
  uint32_t n_seg;  /**< number of segments, 1..TWIP_PATH_MAX_SEG */
  float seg_s;     /**< duration of every segment h, [0.05, 10] s */
  uint8_t closed;  /**< 1: end = start (point and velocity); repeats after the end */
  twip_path_seg_t seg[TWIP_PATH_MAX_SEG];
} twip_path_t;

/** Validate a path completely (see twip_path_t). bad_seg (may be NULL) gets
 *  the index of the segment (or knot: the segment after it) that failed, or
 *  n_seg when the failure is not a segment's. */
twip_status_t twip_path_validate(const twip_path_t *path, uint32_t *bad_seg);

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
  /* The feasible reference (docs/model.md section 3.7): used when ref_mode is
   * TWIP_REF_FEASIBLE, validated always. */
  uint8_t ref_mode;          /**< twip_ref_mode_t; default TWIP_REF_RAW (the paper's; a vehicle sets FEASIBLE) */
  uint8_t hex_corner;        /**< twip_corner_t: what the hexagon does at a vertex; default TWIP_CORNER_ROUND */
  float ref_vmax_mps;        /**< |v_r| limit, (0, 10] m/s; default 0.7 */
  float ref_amax_mps2;       /**< |dv_r/dt| limit, (0, 20] m/s^2; default 0.5 */
  float ref_wmax_radps;      /**< |omega_r| limit, (0, 20] rad/s; default 1.5 */
  float ref_wdmax_radps2;    /**< |d omega_r/dt| limit, (0, 100] rad/s^2; default 3 */
  float ref_lean_max_rad;    /**< quasi-static lean atan(|dv_r/dt| / g) limit, (0, 1.2] rad; default 0.1 */
  float ref_alat_max_mps2;   /**< |v_r omega_r| (centripetal) limit, (0, 20] m/s^2; default 1.0 */
  float ref_start_s;         /**< the reference waits this long at its t = 0 point, at rest, before it
                                  moves, [0, 30] s; default 2 */
} twip_traj_cfg_t;

/** Reference modes (REF_MODE). */
typedef enum {
  TWIP_REF_RAW = 0,      /**< the paper's references, exactly as sections 3.1-3.4 */
  TWIP_REF_FEASIBLE = 1  /**< shaped: speed, acceleration, yaw rate, yaw acceleration, lean and
                              lateral limits respected from rest at t = 0 (section 3.7) */
} twip_ref_mode_t;

/** What the feasible hexagon does at a vertex (REF_HEX_CORNER). */
typedef enum {
  TWIP_CORNER_STOP_TURN = 0, /**< stop on the vertex, turn in place, drive on */
  TWIP_CORNER_ROUND = 1      /**< slow to a corner speed and drive a blend curve (smooth yaw-rate
                                  profile, symmetric about the vertex bisector) */
} twip_corner_t;

/** Gravity the lean limit uses (m/s^2). */
#define TWIP_REF_G_MPS2 9.8f

/** A rate profile: from r0 up (or down) to rp, hold, then to r1, each change a
 *  smoothstep r0 + (rp - r0)(3x^2 - 2x^3) of 1.5 |rp - r0| / A seconds (peak
 *  rate of change A). Used for the speed along a side and the heading change
 *  at a vertex. Filled by the feasible reference's planner. */
typedef struct {
  float r0, rp, r1;  /**< start, plateau and end rate */
  float t1, tc, t2;  /**< durations of the rise, the plateau and the fall (s) */
  float q1, q2;      /**< distance covered at the end of the rise and of the plateau */
  float len;         /**< distance covered at the end */
  float dur;         /**< t1 + tc + t2 (s) */
} twip_ref_prof_t;

/** The feasible reference's plan (twip_traj_init, ref_mode FEASIBLE). */
typedef struct {
  /* smooth shapes (circle, trifolium, path): t -> tau(t), tau' = k S(t/T) */
  float k;           /**< time scale of the raw reference (<= 1) */
  float ramp_s;      /**< T: the start ramp (and an open path's stop ramp) (s) */
  float raw_period_s;/**< the raw reference's period (s) */
  float lead_s;      /**< the run's part beyond n_units x unit_s (s) */
  /* the hexagon: a first leg, then cycles of a vertex and a straight part
   * (stop-and-turn is the corner speed 0: the blend is the turn on the vertex) */
  twip_ref_prof_t side;  /**< speed along a straight part, vc -> side speed -> vc */
  twip_ref_prof_t first; /**< the first leg, from rest at vertex 0 to the first vertex */
  twip_ref_prof_t yaw;   /**< heading change at a vertex */
  float vc_mps;      /**< the corner speed (0: stop and turn) */
  float tan_m;       /**< distance from the vertex where the blend starts / ends (vc x ...) */
  float cyc_s;       /**< one vertex and one straight part (s) */
  float cpos[3][2];  /**< the blend's position at the ends of the yaw profile's three
                          parts, per unit speed, in the incoming side's frame (s) */
} twip_ref_plan_t;

/** Trajectory object (caller owned). Treat as opaque; fill by twip_traj_init. */
typedef struct {
  twip_traj_cfg_t cfg;
  float period_s;   /**< time of one lap / period (a path: its duration) */
  int initialised;  /**< 1 after a successful init */
  const twip_path_t *path; /**< TWIP_TRAJ_PATH: the path (must outlive traj, unchanged) */
  twip_ref_plan_t plan;    /**< ref_mode FEASIBLE: the shaped reference's plan */
} twip_traj_t;

/** Default: the paper's circle (R = 1 m, 0.5 m/s) with the other shapes'
 *  defaults of docs/model.md section 3 filled in. */
extern const twip_traj_cfg_t twip_traj_cfg_default;

/** Validate cfg and set up traj. Errors: NULL, NAN (non-finite field),
 *  RANGE (field out of range), INVALID (unknown type), STATE (type
 *  TWIP_TRAJ_PATH: it needs twip_traj_init_path). On error traj is left
 *  unchanged. */
twip_status_t twip_traj_init(twip_traj_t *traj, const twip_traj_cfg_t *cfg);

/** As twip_traj_init, with the path used when cfg->type is TWIP_TRAJ_PATH
 *  (ignored, may be NULL, otherwise). The path is validated here
 *  (twip_path_validate's status); NULL with TWIP_TRAJ_PATH -> TWIP_ERR_STATE.
 *  traj keeps a pointer to path: it must stay valid and unchanged. */
twip_status_t twip_traj_init_path(twip_traj_t *traj, const twip_traj_cfg_t *cfg,
                                  const twip_path_t *path);

/** Reference at time t_s >= 0 (t = 0 at release). Errors: NULL, STATE (traj
 *  not initialised), NAN (t not finite), RANGE (t < 0). On error *out is left
 *  unchanged. */
twip_status_t twip_traj_eval(const twip_traj_t *traj, float t_s, twip_ref_t *out);

/**
 * An equivalent, smaller trajectory time (the firmware's long-run clock,
 * tick.h): for a reference that repeats (every shape but an open path) the
 * whole laps beyond its lead-in (the feasible reference's wait, start ramp or
 * first leg) are removed, keeping at least margin_s + one lap ahead of the
 * lead-in, so twip_traj_eval(t') equals twip_traj_eval(t) up to float32
 * rounding of t, and t' + any shift within +-margin_s stays in the repeating
 * part; an open path's final hold is capped at 1 s + margin_s after its end.
 * t_s below that, not finite, or an unusable traj: t_s unchanged.
 */
float twip_traj_fold_s(const twip_traj_t *traj, float t_s, float margin_s);

/** Period (lap time) in seconds: circle 2 pi R / v, trifolium pi / c,
 *  hexagon 6 R / v, path n_seg x seg_s. Errors: NULL, STATE. */
twip_status_t twip_traj_period(const twip_traj_t *traj, float *period_s);

/** The circle's default run length after release, whatever R and v are:
 *  about as long as the paper's experiment (docs/model.md section 3.6). */
#define TWIP_TRAJ_CIRCLE_RUN_S 30.0f
/** Laps of the hexagon's default run (docs/model.md section 3.6). */
#define TWIP_TRAJ_HEXAGON_RUN_LAPS 2u
/** Final hold at the end of an open path's default run (docs/model.md section 3.6). */
#define TWIP_TRAJ_OPEN_HOLD_S 5.0f

/** The default length of a run after release (twip_traj_run_time), and the
 *  parts it is made of: run_s = n_units x unit_s + hold_s. A host that wants
 *  the length in double precision multiplies the parts itself: n_units x
 *  unit_s is then exact (unit_s is a float32, n_units at most 64), so e.g. a
 *  path of 6 segments of float32(40/6) s lasts exactly 6 x that long and not
 *  its float32 rounding. */
typedef struct {
  float run_s;      /**< n_units x unit_s + hold_s, evaluated in float32 (s) */
  uint32_t n_units; /**< how many units the run lasts (1 .. TWIP_PATH_MAX_SEG) */
  float unit_s;     /**< one unit (s): a fixed length, a lap, or a path's segment */
  float hold_s;     /**< final hold after the path's end (s); 0 but for an open path */
} twip_traj_run_t;

/**
 * Default length of a run after release for the configured trajectory (the
 * rig's run when no duration is given; docs/model.md section 3.6):
 * - circle: TWIP_TRAJ_CIRCLE_RUN_S (30 s, the length of the paper's
 *   experiment [paper]); 1 unit of 30 s;
 * - trifolium: one period pi / c (62.8 s at the defaults); 1 unit of the period;
 * - hexagon: TWIP_TRAJ_HEXAGON_RUN_LAPS = 2 laps, 2 x 6 R / v (48 s at the
 *   defaults); 2 units of a lap;
 * - path, closed: one lap, n_seg units of seg_s;
 * - path, open: the path, n_seg units of seg_s, plus TWIP_TRAJ_OPEN_HOLD_S of
 *   final hold.
 * The periods are twip_traj_period's (float32). Errors: NULL (traj or run),
 * STATE (traj not initialised; a path trajectory without its path), INVALID
 * (an unknown type in traj). *run is left unchanged on error.
 */
twip_status_t twip_traj_run_time(const twip_traj_t *traj, twip_traj_run_t *run);

/** Start pose of docs/model.md section 3 (the vehicle's pose at release), defined
 *  relative to the reference point at t = 0 so that it equals the paper's
 *  values for the default sizes:
 *  - circle: (R + 0.3, -0.3), delta = 2 pi / 3        -> (1.3, -0.3) [3p]
 *  - trifolium: (rho + 0.3, -1.3), delta = 0.6 pi     -> (5.3, -1.3) [3p]
 *  - hexagon: (R + 0.3, 0), 0.3 m radially outside the first vertex, with the
 *    first side's heading 2 pi / 3 (so the initial heading error is 0)
 *    [choice]                                          -> (2.3, 0)
 *  - path: its point at t = 0, heading delta_r(0)
 *  Errors: NULL, STATE. Outputs untouched on error. */
twip_status_t twip_traj_start_pose(const twip_traj_t *traj, float *x_m, float *y_m,
                                   float *delta_rad);

#endif /* TWIP_TRAJECTORY_H */
