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

twip_status_t twip_traj_init(twip_traj_t *traj, const twip_traj_cfg_t *cfg)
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
      cfg->type != TWIP_TRAJ_HEXAGON) {
    return TWIP_ERR_INVALID;
  }
  const float period = traj_period(cfg);
  if (!twip_isfinite(period) || !(period > 0.0f)) {
    return TWIP_ERR_RANGE;
  }
  traj->cfg = *cfg;
  traj->period_s = period;
  traj->initialised = 1;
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
