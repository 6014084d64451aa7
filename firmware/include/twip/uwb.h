/**
 * @file uwb.h
 * @brief UWB tag position from the ranges to four fixed anchors.
 *
 * Solver (twip_uwb_solve, pure):
 *  1. The used anchors (use_mask bits 0..3) are shifted to their centroid
 *     (float32 precision). The first used anchor's squared-range equation is
 *     subtracted from the others (docs/model.md section 6):
 *        2 (a_i - a_0)^T p = d_0^2 - d_i^2 + |a_i|^2 - |a_0|^2
 *     and the normal equations (A^T A) p = A^T b are solved (Cramer).
 *     In 2-D the tag height h is known and d_i^2 is replaced by the horizontal
 *     range d_i^2 - (h - z_i)^2 (clamped at 0), unknowns (x, y).
 *  2. gn_iters Gauss-Newton steps on sum (|p - a_i| - d_i)^2 (2-D: x, y with
 *     z = h fixed; 3-D: x, y, z). A step that increases the cost is undone
 *     and ends the iteration.
 *  3. residual_m = RMS of |p - a_i| - d_i over the used anchors;
 *     valid = residual_m <= max_residual_m. Inside the anchor square a 2 m
 *     error on one of four ranges gives 0.6-0.9 m (2-D, default limit 0.5 m
 *     flags it); far outside the square the geometry absorbs more of it.
 *     With three anchors in 2-D there is one redundant range, in 3-D with
 *     four also one, so the residual test is weaker there.
 * Degenerate: fewer than 3 used anchors (2-D) or 4 (3-D), or a normal matrix
 * whose relative determinant det(M)/(tr(M)/n)^n is below min_rel_det
 * (collinear or coincident anchors in 2-D, coplanar or ill-spread anchors in
 * 3-D; the same test guards each Gauss-Newton step)
 * -> TWIP_ERR_DEGENERATE, valid = false.
 *
 * Height modes:
 *  - KNOWN (default): always 2-D with the known tag height. A ground vehicle
 *    knows its tag height (the estimator passes it as it changes with tilt,
 *    twip_uwb_set_tag_height), and with anchors only 0.5 m apart in height
 *    (2.0/2.5 m) z is barely observable: the default layout's 3-D normal
 *    matrix has an eigenvalue ratio of ~1/1300, the range equations have a
 *    second (mirror) minimum above the anchors, and near the anchors' height
 *    the z gradient vanishes. Measured inside the square with sigma = 0.1 m
 *    range noise (tests/firmware/test_uwb.py): KNOWN xy RMS error 0.106 m; FREE xy
 *    0.112 m but z RMS 1.4 m with 28 % of fixes more than 0.5 m off in z.
 *  - AUTO: 2-D when the used anchors are coplanar within coplanar_tol_m
 *    (the smallest height of the tetrahedron they span; any 3 anchors are
 *    coplanar), else 3-D.
 *  - FREE: always 3-D; coplanar used anchors -> TWIP_ERR_DEGENERATE.
 *
 * Solve status: TWIP_OK iff valid. NaN/inf range -> TWIP_ERR_NAN, a range
 * outside [min_range_m, max_range_m] -> TWIP_ERR_RANGE, use_mask with bits
 * above 3 -> TWIP_ERR_INVALID, geometry -> TWIP_ERR_DEGENERATE, residual
 * above max_residual_m -> TWIP_ERR_INVALID (inconsistent ranges; pos_m and
 * residual_m still hold the least-squares answer). The fix is always written
 * (status copied into fix->status) unless a pointer is NULL.
 *
 * Freshness rule of twip_uwb_update (ticks are the caller's, e.g. control
 * ticks; unsigned wrap-safe):
 *  - each range in new_mask is validated; NaN/inf or out-of-range values are
 *    rejected and counted per anchor (n_rejected), the others are stored with
 *    their tick and marked fresh;
 *  - a range older than max_age_ticks is stale (and loses its fresh mark);
 *  - a solve happens when all 4 anchors are fresh, or when >= 3 are fresh and
 *    every other anchor is stale or has never reported; only the fresh
 *    ranges are used;
 *  - after a solve (valid or not) every fresh mark is cleared, so each range
 *    is used in at most one fix.
 */
#ifndef TWIP_UWB_H
#define TWIP_UWB_H
#include "twip/common.h"

#define TWIP_UWB_N_ANCHORS 4

/** TWIP_UWB_N_ANCHORS again, visible to cffi. */
enum { TWIP_UWB_NUM_ANCHORS = TWIP_UWB_N_ANCHORS };

/** How the tag height is obtained. */
typedef enum {
  TWIP_UWB_HEIGHT_KNOWN = 0, /**< always 2-D with tag_height_m */
  TWIP_UWB_HEIGHT_AUTO = 1,  /**< 2-D if the used anchors are coplanar, else 3-D */
  TWIP_UWB_HEIGHT_FREE = 2   /**< always 3-D; coplanar anchors are degenerate */
} twip_uwb_height_mode_t;

/** Configuration. */
typedef struct {
  float anchor_m[TWIP_UWB_N_ANCHORS][3]; /**< anchor positions (X, Y, Z), |coord| <= 1000 */
  twip_uwb_height_mode_t height_mode;    /**< default KNOWN */
  float tag_height_m;                    /**< tag Z for 2-D solves, |h| <= 100 (default 0.25) */
  float coplanar_tol_m;                  /**< AUTO/FREE coplanarity tolerance, 0 .. 10 (0.05) */
  float min_range_m;                     /**< shortest accepted range, >= 0 (0.1) */
  float max_range_m;                     /**< longest accepted range, <= 1000 (50) */
  uint8_t gn_iters;                      /**< Gauss-Newton steps, 0 .. 20 (3) */
  float max_residual_m;                  /**< RMS residual limit of a valid fix, > 0 (0.5) */
  uint32_t max_age_ticks;                /**< staleness limit of a stored range (40) */
  float min_rel_det;                     /**< conditioning limit, (0, 0.1] (1e-5) */
} twip_uwb_cfg_t;

/** Defaults: anchors at the (+-6, +-6) m corners, heights 2.0/2.5 alternating
 *  (A0 (6,6,2.0), A1 (-6,6,2.5), A2 (-6,-6,2.0), A3 (6,-6,2.5)), KNOWN mode. */
extern const twip_uwb_cfg_t twip_uwb_cfg_default;

/** One position fix. */
typedef struct {
  float pos_m[3];     /**< tag position (Z = tag_height_m in 2-D) */
  float residual_m;   /**< RMS range residual */
  uint8_t n_used;     /**< anchors used */
  uint8_t used_mask;  /**< which anchors */
  bool valid;         /**< solved and residual within the limit */
  bool mode_2d;       /**< solved in 2-D with the known height */
  int32_t status;     /**< twip_status_t of the solve */
  uint32_t tick;      /**< tick of the update that made it (0 from twip_uwb_solve) */
} twip_uwb_fix_t;

/** Stateful solver (caller-owned). */
typedef struct {
  twip_uwb_cfg_t cfg;
  bool ready;                                  /**< set by a successful init */
  float range_m[TWIP_UWB_N_ANCHORS];           /**< last accepted ranges */
  uint32_t range_tick[TWIP_UWB_N_ANCHORS];     /**< tick of each stored range */
  uint8_t have_mask;                           /**< anchors with a stored range */
  uint8_t fresh_mask;                          /**< stored since the last solve */
  uint32_t n_accepted[TWIP_UWB_N_ANCHORS];
  uint32_t n_rejected[TWIP_UWB_N_ANCHORS];     /**< NaN or out-of-range ranges */
  uint32_t n_fixes;                            /**< solves attempted */
  uint32_t n_valid_fixes;
  twip_uwb_fix_t last_fix;
} twip_uwb_t;

/** Validate cfg (finite, ranges, enum) and start with no ranges stored.
 *  Geometry is checked per solve (it depends on the anchors used). */
twip_status_t twip_uwb_init(twip_uwb_t *ctx, const twip_uwb_cfg_t *cfg);

/** Pure solve with ctx's configuration; see the file comment. */
twip_status_t twip_uwb_solve(const twip_uwb_t *ctx, const float ranges_m[TWIP_UWB_N_ANCHORS],
                             uint8_t use_mask, twip_uwb_fix_t *fix);

/**
 * Feed new ranges (bits of new_mask say which entries of ranges_m are new;
 * ranges_m may be NULL when new_mask is 0). Returns 1 when a solve was made
 * and *fix_out written (check fix_out->valid), 0 when still waiting, or a
 * negative twip_status_t for a refused call (NULL -> TWIP_ERR_NULL,
 * new_mask > 15 -> TWIP_ERR_INVALID, uninitialised -> TWIP_ERR_STATE; ctx
 * unchanged). Rejected ranges are not errors.
 */
int twip_uwb_update(twip_uwb_t *ctx, const float ranges_m[TWIP_UWB_N_ANCHORS], uint8_t new_mask,
                    uint32_t tick, twip_uwb_fix_t *fix_out);

/** Set the tag height used by 2-D solves. NaN -> TWIP_ERR_NAN, |h| > 100 -> TWIP_ERR_RANGE. */
twip_status_t twip_uwb_set_tag_height(twip_uwb_t *ctx, float tag_height_m);

/** Copy the last fix made by twip_uwb_update (TWIP_ERR_STATE if none yet). */
twip_status_t twip_uwb_get_last_fix(const twip_uwb_t *ctx, twip_uwb_fix_t *fix);

#endif /* TWIP_UWB_H */
