/**
 * @file trajectory.c
 * @brief Analytic reference trajectories (see trajectory.h).
 */
#include "twip/trajectory.h"

#include <math.h>

#define TRAJ_PI 3.14159265358979f
#define TRAJ_TWO_PI 6.28318530717959f

const twip_traj_cfg_t twip_traj_cfg_default = {
  .type = TWIP_TRAJ_CIRCLE,
  .circle_radius_m = 1.0f,
  .circle_speed_mps = 0.5f,
  .trifolium_rho_m = 5.0f,
  .trifolium_c_radps = 0.05f,
  .hexagon_radius_m = 2.0f,
  .hexagon_speed_mps = 0.5f,
};

static twip_status_t check_pos(float x, float max)
{
  if (!twip_isfinite(x)) {
    return TWIP_ERR_NAN;
  }
  if (!(x > 0.0f) || x > max) {
    return TWIP_ERR_RANGE;
  }
  return TWIP_OK;
}

static float traj_period(const twip_traj_cfg_t *c)
{
  switch (c->type) {
  case TWIP_TRAJ_CIRCLE:
    return TRAJ_TWO_PI * c->circle_radius_m / c->circle_speed_mps;
  case TWIP_TRAJ_TRIFOLIUM:
    return TRAJ_PI / c->trifolium_c_radps;
  case TWIP_TRAJ_HEXAGON:
  default:
    return 6.0f * c->hexagon_radius_m / c->hexagon_speed_mps;
  }
}

/* ---- user paths (TWIP_TRAJ_PATH) ------------------------------------------- */
#define PATH_SEG_MIN_S 0.05f
#define PATH_SEG_MAX_S 10.0f
#define PATH_POS_MAX_M 1000.0f
#define PATH_C1_MAX 10.0f
#define PATH_C2_MAX 100.0f
#define PATH_C3_MAX 1000.0f
#define PATH_C0_TOL_M 2.0e-3f
#define PATH_C1_TOL_MPS 2.0e-3f
#define PATH_SPEED_MIN_MPS 0.02f
#define PATH_SPEED_MAX_MPS 10.0f
#define PATH_SAMPLES_PER_SEG 16u

/* Value and first three derivatives of c0 + c1 t + c2 t^2 + c3 t^3 at t. */
static void cubic_eval(const float c[4], float t, float d[4])
{
  d[0] = c[0] + t * (c[1] + t * (c[2] + t * c[3]));
  d[1] = c[1] + t * (2.0f * c[2] + t * 3.0f * c[3]);
  d[2] = 2.0f * c[2] + t * 6.0f * c[3];
  d[3] = 6.0f * c[3];
}

/* Rounding allowance of a float32 sum of terms of magnitude up to mag. */
static float round_tol(float mag)
{
  return 1.0e-6f * mag;
}

static twip_status_t check_coeffs(const twip_path_seg_t *s)
{
  const float lim[4] = {PATH_POS_MAX_M, PATH_C1_MAX, PATH_C2_MAX, PATH_C3_MAX};
  for (int i = 0; i < 4; ++i) {
    if (!twip_isfinite(s->x[i]) || !twip_isfinite(s->y[i])) {
      return TWIP_ERR_NAN;
    }
  }
  for (int i = 0; i < 4; ++i) {
    if (fabsf(s->x[i]) > lim[i] || fabsf(s->y[i]) > lim[i]) {
      return TWIP_ERR_RANGE;
    }
  }
  return TWIP_OK;
}

/* C0 and C1 continuity from the end of segment a (tau = h) to the start of b. */
static twip_status_t check_joint(const twip_path_seg_t *a, const twip_path_seg_t *b, float h)
{
  const float h2 = h * h;
  const float *ca[2] = {a->x, a->y};
  const float *cb[2] = {b->x, b->y};
  for (int i = 0; i < 2; ++i) {
    const float *c = ca[i];
    float d[4];
    cubic_eval(c, h, d);
    const float pmag = fabsf(c[0]) + fabsf(c[1] * h) + fabsf(c[2] * h2) + fabsf(c[3] * h2 * h);
    const float vmag = fabsf(c[1]) + fabsf(2.0f * c[2] * h) + fabsf(3.0f * c[3] * h2);
    if (fabsf(d[0] - cb[i][0]) > PATH_C0_TOL_M + round_tol(pmag + fabsf(cb[i][0])) ||
        fabsf(d[1] - cb[i][1]) > PATH_C1_TOL_MPS + round_tol(vmag + fabsf(cb[i][1]))) {
      return TWIP_ERR_INVALID;
    }
  }
  return TWIP_OK;
}

static twip_status_t check_speed(const twip_path_seg_t *s, float h)
{
  for (uint32_t j = 0; j <= PATH_SAMPLES_PER_SEG; ++j) {
    const float tau = h * (float)j / (float)PATH_SAMPLES_PER_SEG;
    float dx[4];
    float dy[4];
    cubic_eval(s->x, tau, dx);
    cubic_eval(s->y, tau, dy);
    const float v = sqrtf(dx[1] * dx[1] + dy[1] * dy[1]);
    if (!(v >= PATH_SPEED_MIN_MPS)) {
      return TWIP_ERR_DEGENERATE;
    }
    if (v > PATH_SPEED_MAX_MPS) {
      return TWIP_ERR_RANGE;
    }
  }
  return TWIP_OK;
}

static twip_status_t path_validate(const twip_path_t *p, uint32_t *bad)
{
  *bad = 0u;
  if (p->closed > 1u) {
    return TWIP_ERR_INVALID;
  }
  if (p->n_seg < 1u || p->n_seg > (uint32_t)TWIP_PATH_MAX_SEG) {
    return TWIP_ERR_RANGE;
  }
  *bad = p->n_seg;
  if (!twip_isfinite(p->seg_s)) {
    return TWIP_ERR_NAN;
  }
  if (p->seg_s < PATH_SEG_MIN_S || p->seg_s > PATH_SEG_MAX_S) {
    return TWIP_ERR_RANGE;
  }
  const float h = p->seg_s;
  for (uint32_t k = 0; k < p->n_seg; ++k) {
    *bad = k;
    twip_status_t st = check_coeffs(&p->seg[k]);
    if (st != TWIP_OK) {
      return st;
    }
  }
  for (uint32_t k = 0; k < p->n_seg; ++k) {
    const uint32_t next = k + 1u;
    if (next < p->n_seg || p->closed == 1u) {
      *bad = (next < p->n_seg) ? next : 0u;
      twip_status_t st = check_joint(&p->seg[k], &p->seg[next % p->n_seg], h);
      if (st != TWIP_OK) {
        return st;
      }
    }
  }
  for (uint32_t k = 0; k < p->n_seg; ++k) {
    *bad = k;
    twip_status_t st = check_speed(&p->seg[k], h);
    if (st != TWIP_OK) {
      return st;
    }
  }
  *bad = p->n_seg;
  return TWIP_OK;
}

twip_status_t twip_path_validate(const twip_path_t *path, uint32_t *bad_seg)
{
  if (path == NULL) {
    if (bad_seg != NULL) {
      *bad_seg = 0u;
    }
    return TWIP_ERR_NULL;
  }
  uint32_t bad = 0u;
  const twip_status_t st = path_validate(path, &bad);
  if (bad_seg != NULL) {
    *bad_seg = bad;
  }
  return st;
}

twip_status_t twip_traj_init(twip_traj_t *traj, const twip_traj_cfg_t *cfg)
{
  return twip_traj_init_path(traj, cfg, NULL);
}

twip_status_t twip_traj_init_path(twip_traj_t *traj, const twip_traj_cfg_t *cfg,
                                  const twip_path_t *path)
{
  if (traj == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  const float vals[6] = {cfg->circle_radius_m, cfg->circle_speed_mps, cfg->trifolium_rho_m,
                         cfg->trifolium_c_radps, cfg->hexagon_radius_m, cfg->hexagon_speed_mps};
  const float maxs[6] = {1000.0f, 10.0f, 1000.0f, 10.0f, 1000.0f, 10.0f};
  for (int i = 0; i < 6; ++i) {
    if (!twip_isfinite(vals[i])) {
      return TWIP_ERR_NAN;
    }
  }
  for (int i = 0; i < 6; ++i) {
    twip_status_t st = check_pos(vals[i], maxs[i]);
    if (st != TWIP_OK) {
      return st;
    }
  }
  if (cfg->type != TWIP_TRAJ_CIRCLE && cfg->type != TWIP_TRAJ_TRIFOLIUM &&
      cfg->type != TWIP_TRAJ_HEXAGON && cfg->type != TWIP_TRAJ_PATH) {
    return TWIP_ERR_INVALID;
  }
  float period = 0.0f;
  if (cfg->type == TWIP_TRAJ_PATH) {
    if (path == NULL) {
      return TWIP_ERR_STATE; /* no path loaded */
    }
    const twip_status_t pst = twip_path_validate(path, NULL);
    if (pst != TWIP_OK) {
      return pst;
    }
    period = (float)path->n_seg * path->seg_s;
  } else {
    path = NULL;
    period = traj_period(cfg);
  }
  if (!twip_isfinite(period) || !(period > 0.0f)) {
    return TWIP_ERR_RANGE;
  }
  traj->cfg = *cfg;
  traj->period_s = period;
  traj->initialised = 1;
  traj->path = path;
  return TWIP_OK;
}

static twip_status_t check_traj(const twip_traj_t *traj)
{
  if (traj == NULL) {
    return TWIP_ERR_NULL;
  }
  if (traj->initialised != 1) {
    return TWIP_ERR_STATE;
  }
  return TWIP_OK;
}

/** Reduce t to [0, period). fmodf is exact; guard the rounding edge. */
static float reduce_time(float t_s, float period_s)
{
  float tr = fmodf(t_s, period_s);
  if (tr < 0.0f) {
    tr += period_s;
  }
  if (tr >= period_s) {
    tr = 0.0f;
  }
  return tr;
}

static void eval_circle(const twip_traj_cfg_t *c, float period_s, float t_s, twip_ref_t *o)
{
  const float w = c->circle_speed_mps / c->circle_radius_m;
  const float tr = reduce_time(t_s, period_s);
  const float ph = w * tr;
  o->x_m = c->circle_radius_m * cosf(ph);
  o->y_m = c->circle_radius_m * sinf(ph);
  o->delta_rad = twip_wrap_pi(ph + 0.5f * TRAJ_PI);
  o->v_mps = c->circle_speed_mps;
  o->w_radps = w;
  o->dv_mps2 = 0.0f;
  o->dw_radps2 = 0.0f;
}

static void eval_trifolium(const twip_traj_cfg_t *cf, float period_s, float t_s, twip_ref_t *o)
{
  const float rho = cf->trifolium_rho_m;
  const float c = cf->trifolium_c_radps;
  const float tr = reduce_time(t_s, period_s);
  const float a = c * tr; /* curve parameter in [0, pi) */
  const float ca = cosf(a);
  const float sa = sinf(a);
  const float c3 = cosf(3.0f * a);
  const float s3 = sinf(3.0f * a);
  /* polar radius r(a) = rho cos 3a and its derivatives wrt a */
  const float r0 = rho * c3;
  const float r1 = -3.0f * rho * s3;
  const float r2 = -9.0f * rho * c3;
  const float r3 = 27.0f * rho * s3;
  /* derivatives of p(a) = r(a) (cos a, sin a) wrt a */
  const float xa1 = r1 * ca - r0 * sa;
  const float ya1 = r1 * sa + r0 * ca;
  const float xa2 = (r2 - r0) * ca - 2.0f * r1 * sa;
  const float ya2 = (r2 - r0) * sa + 2.0f * r1 * ca;
  const float xa3 = (r3 - 3.0f * r1) * ca - (3.0f * r2 - r0) * sa;
  const float ya3 = (r3 - 3.0f * r1) * sa + (3.0f * r2 - r0) * ca;
  /* time derivatives: d/dt = c d/da */
  const float c2 = c * c;
  const float xd = c * xa1, yd = c * ya1;
  const float xdd = c2 * xa2, ydd = c2 * ya2;
  const float xddd = c2 * c * xa3, yddd = c2 * c * ya3;
  /* |p'|^2 = c^2 (r'^2 + r^2) >= c^2 rho^2 > 0 */
  const float v2 = c2 * (r1 * r1 + r0 * r0);
  const float v = sqrtf(v2);
  const float cross = xd * ydd - yd * xdd;
  const float dot = xd * xdd + yd * ydd;
  o->x_m = r0 * ca;
  o->y_m = r0 * sa;
  o->delta_rad = twip_wrap_pi(atan2f(yd, xd));
  o->v_mps = v;
  o->w_radps = cross / v2;
  o->dv_mps2 = dot / v;
  o->dw_radps2 = (xd * yddd - yd * xddd) / v2 - 2.0f * cross * dot / (v2 * v2);
}

static void eval_hexagon(const twip_traj_cfg_t *c, float period_s, float t_s, twip_ref_t *o)
{
  const float R = c->hexagon_radius_m;
  const float v = c->hexagon_speed_mps;
  const float side_s = R / v; /* side length of a regular hexagon = R */
  const float tr = reduce_time(t_s, period_s);
  int k = (int)(tr / side_s);
  if (k < 0) {
    k = 0;
  }
  if (k > 5) {
    k = 5;
  }
  float ts = tr - (float)k * side_s; /* time along side k */
  if (ts < 0.0f) {
    ts = 0.0f;
  }
  const float ang0 = (float)k * (TRAJ_PI / 3.0f);
  const float hd = ang0 + 2.0f * TRAJ_PI / 3.0f;
  const float ch = cosf(hd);
  const float sh = sinf(hd);
  o->x_m = R * cosf(ang0) + v * ts * ch;
  o->y_m = R * sinf(ang0) + v * ts * sh;
  o->delta_rad = twip_wrap_pi(hd);
  o->v_mps = v;
  o->w_radps = 0.0f;
  o->dv_mps2 = 0.0f;
  o->dw_radps2 = 0.0f;
}

/* Path reference at t: closed paths repeat, open ones hold the final point. */
static void eval_path(const twip_path_t *p, float period_s, float t_s, twip_ref_t *o)
{
  const float h = p->seg_s;
  const bool hold = (p->closed == 0u) && (t_s >= period_s);
  uint32_t k = p->n_seg - 1u;
  float tau = h;
  if (!hold) {
    const float tr = (p->closed == 1u) ? reduce_time(t_s, period_s) : t_s;
    const float kf = floorf(tr / h);
    k = (kf <= 0.0f) ? 0u : (uint32_t)kf;
    if (k > p->n_seg - 1u) {
      k = p->n_seg - 1u;
    }
    tau = tr - (float)k * h;
    if (tau < 0.0f) {
      tau = 0.0f;
    }
    if (tau > h) {
      tau = h;
    }
  }
  const twip_path_seg_t *s = &p->seg[k];
  float dx[4];
  float dy[4];
  cubic_eval(s->x, tau, dx);
  cubic_eval(s->y, tau, dy);
  o->x_m = dx[0];
  o->y_m = dy[0];
  o->delta_rad = twip_wrap_pi(atan2f(dy[1], dx[1]));
  if (hold) {
    o->v_mps = 0.0f;
    o->w_radps = 0.0f;
    o->dv_mps2 = 0.0f;
    o->dw_radps2 = 0.0f;
    return;
  }
  /* validated: |p'| >= 0.02 m/s at the samples; guard between them */
  float v2 = dx[1] * dx[1] + dy[1] * dy[1];
  const float v2_min = 0.25f * PATH_SPEED_MIN_MPS * PATH_SPEED_MIN_MPS;
  if (v2 < v2_min) {
    v2 = v2_min;
  }
  const float v = sqrtf(v2);
  const float cross = dx[1] * dy[2] - dy[1] * dx[2];
  const float dot = dx[1] * dx[2] + dy[1] * dy[2];
  o->v_mps = v;
  o->w_radps = cross / v2;
  o->dv_mps2 = dot / v;
  o->dw_radps2 = (dx[1] * dy[3] - dy[1] * dx[3]) / v2 - 2.0f * cross * dot / (v2 * v2);
}

twip_status_t twip_traj_eval(const twip_traj_t *traj, float t_s, twip_ref_t *out)
{
  twip_status_t st = check_traj(traj);
  if (st != TWIP_OK) {
    return st;
  }
  if (out == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_isfinite(t_s)) {
    return TWIP_ERR_NAN;
  }
  if (t_s < 0.0f) {
    return TWIP_ERR_RANGE;
  }
  twip_ref_t r;
  switch (traj->cfg.type) {
  case TWIP_TRAJ_CIRCLE:
    eval_circle(&traj->cfg, traj->period_s, t_s, &r);
    break;
  case TWIP_TRAJ_TRIFOLIUM:
    eval_trifolium(&traj->cfg, traj->period_s, t_s, &r);
    break;
  case TWIP_TRAJ_HEXAGON:
    eval_hexagon(&traj->cfg, traj->period_s, t_s, &r);
    break;
  case TWIP_TRAJ_PATH:
    if (traj->path == NULL) {
      return TWIP_ERR_STATE;
    }
    eval_path(traj->path, traj->period_s, t_s, &r);
    break;
  default:
    return TWIP_ERR_INVALID;
  }
  *out = r;
  return TWIP_OK;
}

twip_status_t twip_traj_period(const twip_traj_t *traj, float *period_s)
{
  twip_status_t st = check_traj(traj);
  if (st != TWIP_OK) {
    return st;
  }
  if (period_s == NULL) {
    return TWIP_ERR_NULL;
  }
  *period_s = traj->period_s;
  return TWIP_OK;
}

twip_status_t twip_traj_run_time(const twip_traj_t *traj, twip_traj_run_t *run)
{
  twip_status_t st = check_traj(traj);
  if (st != TWIP_OK) {
    return st;
  }
  if (run == NULL) {
    return TWIP_ERR_NULL;
  }
  twip_traj_run_t r = {.run_s = 0.0f, .n_units = 1u, .unit_s = traj->period_s, .hold_s = 0.0f};
  switch (traj->cfg.type) {
  case TWIP_TRAJ_CIRCLE:
    r.unit_s = TWIP_TRAJ_CIRCLE_RUN_S;
    break;
  case TWIP_TRAJ_TRIFOLIUM:
    break;
  case TWIP_TRAJ_HEXAGON:
    r.n_units = TWIP_TRAJ_HEXAGON_RUN_LAPS;
    break;
  case TWIP_TRAJ_PATH:
    if (traj->path == NULL) {
      return TWIP_ERR_STATE;
    }
    r.n_units = traj->path->n_seg;
    r.unit_s = traj->path->seg_s;
    r.hold_s = traj->path->closed != 0u ? 0.0f : TWIP_TRAJ_OPEN_HOLD_S;
    break;
  default:
    return TWIP_ERR_INVALID;
  }
  r.run_s = (float)r.n_units * r.unit_s + r.hold_s;
  *run = r;
  return TWIP_OK;
}

twip_status_t twip_traj_start_pose(const twip_traj_t *traj, float *x_m, float *y_m,
                                   float *delta_rad)
{
  twip_status_t st = check_traj(traj);
  if (st != TWIP_OK) {
    return st;
  }
  if (x_m == NULL || y_m == NULL || delta_rad == NULL) {
    return TWIP_ERR_NULL;
  }
  if (traj->cfg.type == TWIP_TRAJ_PATH) {
    twip_ref_t r;
    if (traj->path == NULL) {
      return TWIP_ERR_STATE;
    }
    eval_path(traj->path, traj->period_s, 0.0f, &r);
    *x_m = r.x_m;
    *y_m = r.y_m;
    *delta_rad = r.delta_rad;
    return TWIP_OK;
  }
  switch (traj->cfg.type) {
  case TWIP_TRAJ_CIRCLE:
    *x_m = traj->cfg.circle_radius_m + 0.3f;
    *y_m = -0.3f;
    *delta_rad = 2.0f * TRAJ_PI / 3.0f;
    break;
  case TWIP_TRAJ_TRIFOLIUM:
    *x_m = traj->cfg.trifolium_rho_m + 0.3f;
    *y_m = -1.3f;
    *delta_rad = 0.6f * TRAJ_PI;
    break;
  case TWIP_TRAJ_HEXAGON:
  default:
    *x_m = traj->cfg.hexagon_radius_m + 0.3f;
    *y_m = 0.0f;
    *delta_rad = 2.0f * TRAJ_PI / 3.0f;
    break;
  }
  return TWIP_OK;
}
