/**
 * @file trajectory.c
 * @brief Analytic reference trajectories (see trajectory.h).
 */
#include "twip/trajectory.h"
#include "common_priv.h"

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
  .ref_mode = (uint8_t)TWIP_REF_RAW,
  .hex_corner = (uint8_t)TWIP_CORNER_ROUND,
  .ref_vmax_mps = 0.7f,
  .ref_amax_mps2 = 0.5f,
  .ref_wmax_radps = 1.5f,
  .ref_wdmax_radps2 = 3.0f,
  .ref_lean_max_rad = 0.1f,
  .ref_alat_max_mps2 = 1.0f,
  .ref_start_s = 1.5f,
};

static twip_status_t check_pos(float x, float max)
{
  if (!twip_finite(x)) {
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
    if (!twip_finite(s->x[i]) || !twip_finite(s->y[i])) {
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
  if (!twip_finite(p->seg_s)) {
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

static twip_status_t plan_feasible(const twip_traj_cfg_t *c, const twip_path_t *path,
                                   float raw_period_s, twip_ref_plan_t *pl, float *period_s);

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
    if (!twip_finite(vals[i])) {
      return TWIP_ERR_NAN;
    }
  }
  for (int i = 0; i < 6; ++i) {
    twip_status_t st = check_pos(vals[i], maxs[i]);
    if (st != TWIP_OK) {
      return st;
    }
  }
  const float lims[6] = {cfg->ref_vmax_mps, cfg->ref_amax_mps2, cfg->ref_wmax_radps,
                         cfg->ref_wdmax_radps2, cfg->ref_lean_max_rad, cfg->ref_alat_max_mps2};
  const float lmax[6] = {10.0f, 20.0f, 20.0f, 100.0f, 1.2f, 20.0f};
  for (int i = 0; i < 6; ++i) {
    twip_status_t st = check_pos(lims[i], lmax[i]);
    if (st != TWIP_OK) {
      return st;
    }
  }
  if (!twip_finite(cfg->ref_start_s)) {
    return TWIP_ERR_NAN;
  }
  if (cfg->ref_mode > (uint8_t)TWIP_REF_FEASIBLE || cfg->hex_corner > (uint8_t)TWIP_CORNER_ROUND ||
      cfg->ref_start_s < 0.0f || cfg->ref_start_s > 30.0f) {
    return TWIP_ERR_RANGE;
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
  if (!twip_finite(period) || !(period > 0.0f)) {
    return TWIP_ERR_RANGE;
  }
  twip_ref_plan_t plan = {0};
  plan.k = 1.0f;
  plan.raw_period_s = period;
  if (cfg->ref_mode == (uint8_t)TWIP_REF_FEASIBLE) {
    const twip_status_t sst = plan_feasible(cfg, path, period, &plan, &period);
    if (sst != TWIP_OK) {
      return sst;
    }
  }
  traj->cfg = *cfg;
  traj->period_s = period;
  traj->initialised = 1;
  traj->path = path;
  traj->plan = plan;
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

/* The raw reference of sections 3.1-3.4 (type and path checked by the caller). */
static void eval_raw(const twip_traj_cfg_t *c, const twip_path_t *path, float period_s, float t_s,
                     twip_ref_t *r)
{
  switch (c->type) {
  case TWIP_TRAJ_CIRCLE:
    eval_circle(c, period_s, t_s, r);
    break;
  case TWIP_TRAJ_TRIFOLIUM:
    eval_trifolium(c, period_s, t_s, r);
    break;
  case TWIP_TRAJ_PATH:
    eval_path(path, period_s, t_s, r);
    break;
  case TWIP_TRAJ_HEXAGON:
  default:
    eval_hexagon(c, period_s, t_s, r);
    break;
  }
}

/* ---- the feasible reference (docs/model.md section 3.7) ---------------------- */
/* Samples of a smooth raw reference per period (trifolium) or per segment
 * (path) when its peaks are measured, and the allowance on those peaks for a
 * peak falling between two samples. */
#define REF_SAMPLES 512u
#define REF_SAMPLES_PER_SEG 16u
#define REF_PEAK_MARGIN 1.02f
/* Shortest start ramp (s). */
#define REF_RAMP_MIN_S 0.05f

/* (local: newlib's fminf/fmaxf/tanf would add members to the image's libm) */
static float minf(float a, float b)
{
  return (a < b) ? a : b;
}

static float maxf(float a, float b)
{
  return (a > b) ? a : b;
}

/* smoothstep S(x) = 3x^2 - 2x^3 on [0, 1], its integral and its slope */
static float sstep(float x)
{
  return x * x * (3.0f - 2.0f * x);
}

static float sstep_int(float x)
{
  return x * x * x * (1.0f - 0.5f * x);
}

static float sstep_slope(float x)
{
  return 6.0f * x * (1.0f - x);
}

/* Plan a rate profile covering distance len from rate r0 to r1, its plateau
 * at most rmax, every change at peak rate of change a (twip_ref_prof_t).
 * A change of |dr| lasts 1.5 |dr| / a and covers (r_from + r_to) / 2 of its
 * duration, so a rise and a fall to a plateau rp cover 0.75 (2 rp^2 - r0^2 -
 * r1^2) / a: when that exceeds len at rmax, rp solves it with no plateau.
 * TWIP_ERR_RANGE when len is too short to go from r0 to r1 at all. */
static twip_status_t prof_plan(twip_ref_prof_t *p, float len, float r0, float r1, float rmax,
                               float a)
{
  const float ramps_max = 0.75f * (2.0f * rmax * rmax - r0 * r0 - r1 * r1) / a;
  float rp = rmax;
  if (ramps_max > len) {
    const float rp2 = 0.5f * (len * a / 0.75f + r0 * r0 + r1 * r1);
    rp = sqrtf(rp2);
    if (!(rp >= maxf(r0, r1) * (1.0f - 1.0e-5f))) {
      return TWIP_ERR_RANGE;
    }
    rp = maxf(rp, maxf(r0, r1));
  }
  p->r0 = r0;
  p->rp = rp;
  p->r1 = r1;
  p->t1 = 1.5f * fabsf(rp - r0) / a;
  p->t2 = 1.5f * fabsf(rp - r1) / a;
  p->q1 = 0.5f * (r0 + rp) * p->t1;
  const float d2 = 0.5f * (rp + r1) * p->t2;
  const float rest = len - p->q1 - d2;
  p->tc = (rp > 0.0f && rest > 0.0f) ? rest / rp : 0.0f;
  p->q2 = p->q1 + rp * p->tc;
  p->len = p->q2 + d2;
  p->dur = p->t1 + p->tc + p->t2;
  return TWIP_OK;
}

/* The profile at time tau in [0, dur] (clamped): distance q, rate r and its rate of change a. */
static void prof_eval(const twip_ref_prof_t *p, float tau, float *q, float *r, float *a)
{
  if (tau <= 0.0f) {
    *q = 0.0f;
    *r = p->r0;
    *a = 0.0f;
  } else if (tau < p->t1) {
    const float x = tau / p->t1;
    const float d = p->rp - p->r0;
    *q = p->r0 * tau + d * p->t1 * sstep_int(x);
    *r = p->r0 + d * sstep(x);
    *a = d * sstep_slope(x) / p->t1;
  } else if (tau < p->t1 + p->tc) {
    *q = p->q1 + p->rp * (tau - p->t1);
    *r = p->rp;
    *a = 0.0f;
  } else if (tau < p->dur) {
    const float u = tau - p->t1 - p->tc;
    const float x = u / p->t2;
    const float d = p->r1 - p->rp;
    *q = p->q2 + p->rp * u + d * p->t2 * sstep_int(x);
    *r = p->rp + d * sstep(x);
    *a = d * sstep_slope(x) / p->t2;
  } else {
    *q = p->len;
    *r = p->r1;
    *a = 0.0f;
  }
}

/* 5-point Gauss-Legendre on [0, 1]: nodes and weights */
static const float k_gl_x[5] = {0.0469100770f, 0.2307653449f, 0.5f, 0.7692346551f, 0.9530899230f};
static const float k_gl_w[5] = {0.1184634425f, 0.2393143352f, 0.2844444444f, 0.2393143352f,
                                0.1184634425f};

/* Integral of (cos phi, sin phi) over [t0, t1] of the yaw profile's time
 * (phi its heading change): the blend's displacement per unit speed. Each
 * call stays inside one part of the profile, where phi is a polynomial of
 * degree at most 4 and the heading change is at most pi/3. */
static void blend_int(const twip_ref_prof_t *yaw, float t0, float t1, float *dx, float *dy)
{
  const float h = t1 - t0;
  float sx = 0.0f;
  float sy = 0.0f;
  for (int i = 0; i < 5; ++i) {
    float phi;
    float w;
    float a;
    prof_eval(yaw, t0 + h * k_gl_x[i], &phi, &w, &a);
    sx += k_gl_w[i] * cosf(phi);
    sy += k_gl_w[i] * sinf(phi);
  }
  *dx = h * sx;
  *dy = h * sy;
}

/* The blend's displacement per unit speed at yaw time tau, incoming frame. */
static void blend_pos(const twip_ref_plan_t *pl, float tau, float *dx, float *dy)
{
  const twip_ref_prof_t *y = &pl->yaw;
  const float ends[3] = {y->t1, y->t1 + y->tc, y->dur};
  float t0 = 0.0f;
  float bx = 0.0f;
  float by = 0.0f;
  for (int i = 0; i < 3; ++i) {
    if (tau < ends[i] || i == 2) {
      break;
    }
    t0 = ends[i];
    bx = pl->cpos[i][0];
    by = pl->cpos[i][1];
  }
  if (tau > y->dur) {
    tau = y->dur;
  }
  float ix = 0.0f;
  float iy = 0.0f;
  if (tau > t0) {
    blend_int(y, t0, tau, &ix, &iy);
  }
  *dx = bx + ix;
  *dy = by + iy;
}

/* Peak rate of change of the speed: REF_AMAX and the lean limit, atan(a / g)
 * <= REF_LEAN_MAX. */
static float accel_limit(const twip_traj_cfg_t *c)
{
  const float lean = c->ref_lean_max_rad;
  return minf(c->ref_amax_mps2, TWIP_REF_G_MPS2 * sinf(lean) / cosf(lean));
}

#define HEX_DTURN (TRAJ_PI / 3.0f)

/* Both strategies are one cycle: a vertex (the yaw profile driven at the corner
 * speed vc, starting tan_m before the vertex on the incoming side), then the
 * straight part of the next side (a speed profile from vc up to the side
 * speed and back). Stop-and-turn is the case vc = 0 (tan_m = 0: the turn in
 * place on the vertex, each side from rest to rest); round has vc > 0. A
 * first leg from rest at vertex 0 leads into the first vertex. */
static twip_status_t plan_hexagon(const twip_traj_cfg_t *c, twip_ref_plan_t *pl, float *lap_s)
{
  const float R = c->hexagon_radius_m;
  const float a = accel_limit(c);
  const float vs = minf(c->hexagon_speed_mps, c->ref_vmax_mps);
  twip_status_t st = prof_plan(&pl->yaw, HEX_DTURN, 0.0f, 0.0f, c->ref_wmax_radps,
                               c->ref_wdmax_radps2);
  if (st != TWIP_OK) {
    return st;
  }
  /* the blend at unit speed: its position at the ends of the yaw profile's parts */
  const float ends[3] = {pl->yaw.t1, pl->yaw.t1 + pl->yaw.tc, pl->yaw.dur};
  float t0 = 0.0f;
  float bx = 0.0f;
  float by = 0.0f;
  for (int i = 0; i < 3; ++i) {
    float ix = 0.0f;
    float iy = 0.0f;
    if (ends[i] > t0) {
      blend_int(&pl->yaw, t0, ends[i], &ix, &iy);
    }
    bx += ix;
    by += iy;
    pl->cpos[i][0] = bx;
    pl->cpos[i][1] = by;
    t0 = ends[i];
  }
  /* symmetric about the bisector: exit - entry = tangent of (u_in + u_out), |u_in + u_out| = 2 cosine of pi/6 */
  const float tan_per_v = sqrtf(bx * bx + by * by) / (2.0f * cosf(0.5f * HEX_DTURN));
  float vc = 0.0f;
  if (c->hex_corner == (uint8_t)TWIP_CORNER_ROUND) {
    vc = minf(vs, c->ref_alat_max_mps2 / pl->yaw.rp);
  }
  for (int it = 0; it < 200; ++it) {
    const float tan_m = vc * tan_per_v;
    if (R - 2.0f * tan_m >= 0.0f &&
        prof_plan(&pl->first, R - tan_m, 0.0f, vc, vs, a) == TWIP_OK &&
        prof_plan(&pl->side, R - 2.0f * tan_m, vc, vc, vs, a) == TWIP_OK) {
      pl->vc_mps = vc;
      pl->tan_m = tan_m;
      pl->cyc_s = pl->yaw.dur + pl->side.dur;
      pl->lead_s = pl->first.dur;
      *lap_s = 6.0f * pl->cyc_s;
      return TWIP_OK;
    }
    vc *= 0.95f;
  }
  return TWIP_ERR_RANGE;
}

/* Peaks of a smooth raw reference over one period: |v|, |w|, |v w|, |dv|, |dw|. */
static void raw_peaks(const twip_traj_cfg_t *c, const twip_path_t *path, float period_s,
                      float pk[5])
{
  uint32_t n = REF_SAMPLES;
  if (c->type == TWIP_TRAJ_PATH) {
    n = path->n_seg * REF_SAMPLES_PER_SEG;
  }
  for (int i = 0; i < 5; ++i) {
    pk[i] = 0.0f;
  }
  for (uint32_t j = 0; j < n; ++j) {
    twip_ref_t r;
    eval_raw(c, path, period_s, period_s * (float)j / (float)n, &r);
    const float v[5] = {fabsf(r.v_mps), fabsf(r.w_radps), fabsf(r.v_mps * r.w_radps),
                        fabsf(r.dv_mps2), fabsf(r.dw_radps2)};
    for (int i = 0; i < 5; ++i) {
      pk[i] = maxf(pk[i], v[i]);
    }
  }
  for (int i = 0; i < 5; ++i) {
    pk[i] *= REF_PEAK_MARGIN;
  }
}

/* The start ramp for scale k: during it |dv| <= pk_dv k^2 + pk_v 1.5 k / T <= a, likewise dw. */
static float ramp_for(float k, const float pk[5], float a, float wd)
{
  float T = REF_RAMP_MIN_S;
  const float ra = a - pk[3] * k * k;
  const float rw = wd - pk[4] * k * k;
  if (pk[0] > 0.0f) {
    T = maxf(T, 1.5f * k * pk[0] / ra);
  }
  if (pk[1] > 0.0f) {
    T = maxf(T, 1.5f * k * pk[1] / rw);
  }
  return T;
}

static twip_status_t plan_smooth(const twip_traj_cfg_t *c, const twip_path_t *path,
                                 float raw_period_s, twip_ref_plan_t *pl, float *period_s)
{
  float pk[5];
  raw_peaks(c, path, raw_period_s, pk);
  const float a = accel_limit(c);
  const float wd = c->ref_wdmax_radps2;
  /* the scale: the limits on |v|, |w| (~k), |v w| (~k^2), and half the
   * acceleration limits for |dv|, |dw| (~k^2; the other half is the ramp's) */
  float k = 1.0f;
  if (pk[0] > 0.0f) {
    k = minf(k, c->ref_vmax_mps / pk[0]);
  }
  if (pk[1] > 0.0f) {
    k = minf(k, c->ref_wmax_radps / pk[1]);
  }
  if (pk[2] > 0.0f) {
    k = minf(k, sqrtf(c->ref_alat_max_mps2 / pk[2]));
  }
  if (pk[3] > 0.0f) {
    k = minf(k, sqrtf(0.5f * a / pk[3]));
  }
  if (pk[4] > 0.0f) {
    k = minf(k, sqrtf(0.5f * wd / pk[4]));
  }
  float T = ramp_for(k, pk, a, wd);
  const bool open = (c->type == TWIP_TRAJ_PATH) && path->closed == 0u;
  /* an open path stops with the same ramp: the two must not overlap */
  for (int it = 0; open && it < 200 && raw_period_s / k < T; ++it) {
    k *= 0.9f;
    T = ramp_for(k, pk, a, wd);
  }
  if (!(k > 0.0f) || !twip_finite(T) || (open && raw_period_s / k < T)) {
    return TWIP_ERR_RANGE;
  }
  pl->k = k;
  pl->ramp_s = T;
  pl->lead_s = open ? T : 0.5f * T;
  *period_s = raw_period_s / k;
  return TWIP_OK;
}

static twip_status_t plan_feasible(const twip_traj_cfg_t *c, const twip_path_t *path,
                                   float raw_period_s, twip_ref_plan_t *pl, float *period_s)
{
  const twip_status_t st = (c->type == TWIP_TRAJ_HEXAGON)
                               ? plan_hexagon(c, pl, period_s)
                               : plan_smooth(c, path, raw_period_s, pl, period_s);
  if (st == TWIP_OK) {
    pl->lead_s += c->ref_start_s; /* the wait at the start */
  }
  return st;
}

/* The feasible hexagon at t: the first leg, then cycles of a vertex and a
 * straight part (plan_hexagon). */
static void eval_hexagon_feasible(const twip_traj_cfg_t *c, const twip_ref_plan_t *pl,
                                  float lap_s, float t_s, twip_ref_t *o)
{
  const float R = c->hexagon_radius_m;
  int k = -1; /* the vertex k + 1 ... */
  float tau = t_s;
  if (t_s >= pl->first.dur) {
    const float u = reduce_time(t_s - pl->first.dur, lap_s);
    k = (int)(u / pl->cyc_s);
    if (k < 0) {
      k = 0;
    }
    if (k > 5) {
      k = 5;
    }
    tau = u - (float)k * pl->cyc_s;
    if (tau < 0.0f) {
      tau = 0.0f;
    }
  }
  /* side k + 1 runs from vertex k + 1 with heading h1 (k = -1: side 0, the first leg) */
  const float ang1 = (float)(k + 1) * (TRAJ_PI / 3.0f);
  const float h1 = ang1 + 2.0f * TRAJ_PI / 3.0f;
  const float v1x = R * cosf(ang1);
  const float v1y = R * sinf(ang1);
  float q;
  float r;
  float a;
  if (k >= 0 && tau < pl->yaw.dur) {
    /* the vertex k + 1: from side k (heading h0 = h1 - pi/3) to side k + 1 */
    const float h0 = h1 - TRAJ_PI / 3.0f;
    const float ch = cosf(h0);
    const float sh = sinf(h0);
    float bx;
    float by;
    blend_pos(pl, tau, &bx, &by);
    prof_eval(&pl->yaw, tau, &q, &r, &a);
    const float vc = pl->vc_mps;
    o->x_m = v1x - pl->tan_m * ch + vc * (bx * ch - by * sh);
    o->y_m = v1y - pl->tan_m * sh + vc * (bx * sh + by * ch);
    o->delta_rad = twip_wrap_pi(h0 + q);
    o->v_mps = vc;
    o->w_radps = r;
    o->dv_mps2 = 0.0f;
    o->dw_radps2 = a;
    return;
  }
  /* the straight part of side k + 1 (the first leg: from vertex 0, no blend before it) */
  float d0 = 0.0f;
  if (k >= 0) {
    prof_eval(&pl->side, tau - pl->yaw.dur, &q, &r, &a);
    d0 = pl->tan_m;
  } else {
    prof_eval(&pl->first, tau, &q, &r, &a);
  }
  o->x_m = v1x + (d0 + q) * cosf(h1);
  o->y_m = v1y + (d0 + q) * sinf(h1);
  o->delta_rad = twip_wrap_pi(h1);
  o->v_mps = r;
  o->w_radps = 0.0f;
  o->dv_mps2 = a;
  o->dw_radps2 = 0.0f;
}

/* A smooth raw reference through the time map tau(t): rate tau' = k S(t / T)
 * over the start ramp, then k; an open path's rate falls back to 0 the same
 * way over its last T. v = v_raw tau', w = w_raw tau', dv = dv_raw tau'^2 +
 * v_raw tau'', dw = dw_raw tau'^2 + w_raw tau''. */
static void eval_warped(const twip_traj_t *traj, float t_s, twip_ref_t *o)
{
  const twip_ref_plan_t *pl = &traj->plan;
  const float k = pl->k;
  const float T = pl->ramp_s;
  const float P = pl->raw_period_s;
  const bool open = traj->cfg.type == TWIP_TRAJ_PATH && traj->path->closed == 0u;
  float tau;
  float d1;
  float d2 = 0.0f;
  if (t_s < T) {
    const float x = t_s / T;
    tau = k * T * sstep_int(x);
    d1 = k * sstep(x);
    d2 = k * sstep_slope(x) / T;
  } else if (!open || t_s < P / k) {
    tau = k * (t_s - 0.5f * T);
    d1 = k;
  } else if (t_s < P / k + T) {
    const float x = (t_s - P / k) / T;
    tau = P - 0.5f * k * T + k * T * (x - sstep_int(x));
    d1 = k * (1.0f - sstep(x));
    d2 = -k * sstep_slope(x) / T;
  } else {
    tau = P; /* the raw path's hold */
    d1 = 0.0f;
  }
  if (open && tau >= P) {
    tau = P;
  }
  twip_ref_t r;
  eval_raw(&traj->cfg, traj->path, P, tau, &r);
  o->x_m = r.x_m;
  o->y_m = r.y_m;
  o->delta_rad = r.delta_rad;
  o->v_mps = r.v_mps * d1;
  o->w_radps = r.w_radps * d1;
  o->dv_mps2 = r.dv_mps2 * d1 * d1 + r.v_mps * d2;
  o->dw_radps2 = r.dw_radps2 * d1 * d1 + r.w_radps * d2;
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
  if (!twip_finite(t_s)) {
    return TWIP_ERR_NAN;
  }
  if (t_s < 0.0f) {
    return TWIP_ERR_RANGE;
  }
  if (traj->cfg.type == TWIP_TRAJ_PATH && traj->path == NULL) {
    return TWIP_ERR_STATE;
  }
  if (traj->cfg.type != TWIP_TRAJ_CIRCLE && traj->cfg.type != TWIP_TRAJ_TRIFOLIUM &&
      traj->cfg.type != TWIP_TRAJ_HEXAGON && traj->cfg.type != TWIP_TRAJ_PATH) {
    return TWIP_ERR_INVALID;
  }
  twip_ref_t r;
  if (traj->cfg.ref_mode != (uint8_t)TWIP_REF_FEASIBLE) {
    eval_raw(&traj->cfg, traj->path, traj->period_s, t_s, &r);
  } else {
    /* the wait at the start: the t = 0 point, at rest */
    const float tm = (t_s > traj->cfg.ref_start_s) ? t_s - traj->cfg.ref_start_s : 0.0f;
    if (traj->cfg.type == TWIP_TRAJ_HEXAGON) {
      eval_hexagon_feasible(&traj->cfg, &traj->plan, traj->period_s, tm, &r);
    } else {
      eval_warped(traj, tm, &r);
    }
  }
  *out = r;
  return TWIP_OK;
}

float twip_traj_fold_s(const twip_traj_t *traj, float t_s, float margin_s)
{
  if (check_traj(traj) != TWIP_OK || !twip_finite(t_s) || !twip_finite(margin_s) ||
      (traj->cfg.type == TWIP_TRAJ_PATH && traj->path == NULL) ||
      !(traj->period_s > 0.0f) || !twip_finite(traj->period_s)) {
    return t_s;
  }
  const bool feasible = traj->cfg.ref_mode == (uint8_t)TWIP_REF_FEASIBLE;
  const float m = fabsf(margin_s);
  /* where the repeating part starts (or an open path's hold) */
  float lead = 0.0f;
  if (feasible) {
    lead = traj->cfg.ref_start_s +
           ((traj->cfg.type == TWIP_TRAJ_HEXAGON) ? traj->plan.first.dur : traj->plan.ramp_s);
  }
  if (traj->cfg.type == TWIP_TRAJ_PATH && traj->path->closed == 0u) {
    const float hold = feasible ? traj->cfg.ref_start_s + traj->period_s + traj->plan.ramp_s
                                : traj->period_s;
    const float cap = hold + 1.0f + m;
    return (t_s > cap) ? cap : t_s;
  }
  const float P = traj->period_s;
  const float keep = lead + m + P; /* the folded time stays at or after this */
  if (!(t_s > keep + P)) {
    return t_s;
  }
  return keep + fmodf(t_s - keep, P);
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
  const bool feasible = traj->cfg.ref_mode == (uint8_t)TWIP_REF_FEASIBLE;
  switch (traj->cfg.type) {
  case TWIP_TRAJ_CIRCLE:
    r.unit_s = TWIP_TRAJ_CIRCLE_RUN_S;
    break;
  case TWIP_TRAJ_TRIFOLIUM:
    r.hold_s = feasible ? traj->plan.lead_s : 0.0f;
    break;
  case TWIP_TRAJ_HEXAGON:
    r.n_units = TWIP_TRAJ_HEXAGON_RUN_LAPS;
    r.hold_s = feasible ? traj->plan.lead_s : 0.0f;
    break;
  case TWIP_TRAJ_PATH:
    if (traj->path == NULL) {
      return TWIP_ERR_STATE;
    }
    r.n_units = traj->path->n_seg;
    r.unit_s = feasible ? traj->path->seg_s / traj->plan.k : traj->path->seg_s;
    r.hold_s = traj->path->closed != 0u ? 0.0f : TWIP_TRAJ_OPEN_HOLD_S;
    if (feasible) {
      r.hold_s += traj->plan.lead_s;
    }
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
    eval_path(traj->path, traj->plan.raw_period_s, 0.0f, &r);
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
