#include "twip/uwb.h"
#include "common_priv.h"

#include <math.h>

const twip_uwb_cfg_t twip_uwb_cfg_default = {
  .anchor_m = {{6.0f, 6.0f, 2.0f}, {-6.0f, 6.0f, 2.5f}, {-6.0f, -6.0f, 2.0f}, {6.0f, -6.0f, 2.5f}},
  .height_mode = TWIP_UWB_HEIGHT_KNOWN,
  .tag_height_m = 0.25f,
  .coplanar_tol_m = 0.05f,
  .min_range_m = 0.1f,
  .max_range_m = 50.0f,
  .gn_iters = 3u,
  .max_residual_m = 0.5f,
  .max_age_ticks = 40u,
  .min_rel_det = 1e-5f,
};

#define UWB_ALL_MASK 15u
#define UWB_MAX_GN_ITERS 20u

static const float k_max_coord_m = 1000.0f;
static const float k_max_tag_height_m = 100.0f;
static const float k_min_dist_m = 1e-6f;

static bool in_range(float x, float lo, float hi)
{
  return x >= lo && x <= hi;
}

static twip_status_t check_cfg(const twip_uwb_cfg_t *c)
{
  for (int i = 0; i < TWIP_UWB_N_ANCHORS; ++i) {
    for (int k = 0; k < 3; ++k) {
      if (!twip_finite(c->anchor_m[i][k])) {
        return TWIP_ERR_NAN;
      }
    }
  }
  const float f[6] = {c->tag_height_m, c->coplanar_tol_m, c->min_range_m,
                      c->max_range_m, c->max_residual_m, c->min_rel_det};
  for (int i = 0; i < 6; ++i) {
    if (!twip_finite(f[i])) {
      return TWIP_ERR_NAN;
    }
  }
  if (c->height_mode != TWIP_UWB_HEIGHT_KNOWN && c->height_mode != TWIP_UWB_HEIGHT_AUTO &&
      c->height_mode != TWIP_UWB_HEIGHT_FREE) {
    return TWIP_ERR_INVALID;
  }
  for (int i = 0; i < TWIP_UWB_N_ANCHORS; ++i) {
    for (int k = 0; k < 3; ++k) {
      if (fabsf(c->anchor_m[i][k]) > k_max_coord_m) {
        return TWIP_ERR_RANGE;
      }
    }
  }
  if (fabsf(c->tag_height_m) > k_max_tag_height_m || !in_range(c->coplanar_tol_m, 0.0f, 10.0f) ||
      !in_range(c->min_range_m, 0.0f, 1000.0f) || !in_range(c->max_range_m, 0.0f, 1000.0f) ||
      c->gn_iters > UWB_MAX_GN_ITERS || !(c->max_residual_m > 0.0f) ||
      !(c->min_rel_det > 0.0f && c->min_rel_det <= 0.1f)) {
    return TWIP_ERR_RANGE;
  }
  if (!(c->min_range_m < c->max_range_m)) {
    return TWIP_ERR_INVALID;
  }
  return TWIP_OK;
}

twip_status_t twip_uwb_init(twip_uwb_t *ctx, const twip_uwb_cfg_t *cfg)
{
  if (ctx == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  twip_status_t st = check_cfg(cfg);
  if (st != TWIP_OK) {
    return st;
  }
  ctx->cfg = *cfg;
  for (int i = 0; i < TWIP_UWB_N_ANCHORS; ++i) {
    ctx->range_m[i] = 0.0f;
    ctx->range_tick[i] = 0u;
    ctx->n_accepted[i] = 0u;
    ctx->n_rejected[i] = 0u;
  }
  ctx->have_mask = 0u;
  ctx->fresh_mask = 0u;
  ctx->n_fixes = 0u;
  ctx->n_valid_fixes = 0u;
  twip_uwb_fix_t none = {{0.0f, 0.0f, 0.0f}, 0.0f, 0u, 0u, false, false, (int32_t)TWIP_ERR_STATE, 0u};
  ctx->last_fix = none;
  ctx->ready = true;
  return TWIP_OK;
}

static void cross3(const float a[3], const float b[3], float out[3])
{
  out[0] = a[1] * b[2] - a[2] * b[1];
  out[1] = a[2] * b[0] - a[0] * b[2];
  out[2] = a[0] * b[1] - a[1] * b[0];
}

static float dot3(const float a[3], const float b[3])
{
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static float norm3(const float a[3])
{
  return sqrtf(dot3(a, a));
}

/* Smallest height of the tetrahedron p[0..3] (0 when its faces are degenerate). */
static float tetra_min_height(const float p[4][3])
{
  float e1[3], e2[3], e3[3], cr[3];
  for (int k = 0; k < 3; ++k) {
    e1[k] = p[1][k] - p[0][k];
    e2[k] = p[2][k] - p[0][k];
    e3[k] = p[3][k] - p[0][k];
  }
  cross3(e2, e3, cr);
  float vol6 = fabsf(dot3(e1, cr));
  float best_area2 = 0.0f;
  for (int omit = 0; omit < 4; ++omit) {
    int idx[3];
    int n = 0;
    for (int i = 0; i < 4; ++i) {
      if (i != omit) {
        idx[n++] = i;
      }
    }
    float u[3], w[3], c[3];
    for (int k = 0; k < 3; ++k) {
      u[k] = p[idx[1]][k] - p[idx[0]][k];
      w[k] = p[idx[2]][k] - p[idx[0]][k];
    }
    cross3(u, w, c);
    float a2 = norm3(c);
    if (a2 > best_area2) {
      best_area2 = a2;
    }
  }
  if (!(best_area2 > 0.0f)) {
    return 0.0f;
  }
  return vol6 / best_area2;
}

/* Solve the n x n (n = 2 or 3) symmetric system m x = g by Cramer's rule after
 * the relative determinant test det(m)/(tr(m)/n)^n >= min_rel_det. */
static bool solve_normal(int n, float m[3][3], const float g[3], float min_rel_det, float x[3])
{
  if (n == 2) {
    float det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    float t = 0.5f * (m[0][0] + m[1][1]);
    if (!(t > 0.0f) || !(det / (t * t) >= min_rel_det)) {
      return false;
    }
    x[0] = (g[0] * m[1][1] - m[0][1] * g[1]) / det;
    x[1] = (m[0][0] * g[1] - g[0] * m[1][0]) / det;
    x[2] = 0.0f;
    return twip_finite(x[0]) && twip_finite(x[1]);
  }
  float c0[3] = {m[0][0], m[1][0], m[2][0]};
  float c1[3] = {m[0][1], m[1][1], m[2][1]};
  float c2[3] = {m[0][2], m[1][2], m[2][2]};
  float k12[3], k02[3], k01[3];
  cross3(c1, c2, k12);
  float det = dot3(c0, k12);
  float t = (m[0][0] + m[1][1] + m[2][2]) / 3.0f;
  if (!(t > 0.0f) || !(det / (t * t * t) >= min_rel_det)) {
    return false;
  }
  cross3(c0, c2, k02);
  cross3(c0, c1, k01);
  /* Cramer: x_i = det(M with column i replaced by g) / det */
  x[0] = dot3(g, k12) / det;
  x[1] = -dot3(g, k02) / det;
  x[2] = dot3(g, k01) / det;
  return twip_finite(x[0]) && twip_finite(x[1]) && twip_finite(x[2]);
}

static void fail_fix(twip_uwb_fix_t *fix, twip_status_t st)
{
  fix->valid = false;
  fix->status = (int32_t)st;
}

twip_status_t twip_uwb_solve(const twip_uwb_t *ctx, const float ranges_m[TWIP_UWB_N_ANCHORS],
                             uint8_t use_mask, twip_uwb_fix_t *fix)
{
  if (ctx == NULL || ranges_m == NULL || fix == NULL) {
    return TWIP_ERR_NULL;
  }
  const twip_uwb_cfg_t *cfg = &ctx->cfg;
  twip_uwb_fix_t out = {{0.0f, 0.0f, 0.0f}, 0.0f, 0u, 0u, false, false, (int32_t)TWIP_OK, 0u};
  out.used_mask = use_mask;
  if (!ctx->ready) {
    fail_fix(&out, TWIP_ERR_STATE);
    *fix = out;
    return TWIP_ERR_STATE;
  }
  if ((use_mask & ~UWB_ALL_MASK) != 0u) {
    fail_fix(&out, TWIP_ERR_INVALID);
    *fix = out;
    return TWIP_ERR_INVALID;
  }

  int idx[TWIP_UWB_N_ANCHORS];
  int n = 0;
  for (int i = 0; i < TWIP_UWB_N_ANCHORS; ++i) {
    if ((use_mask & (1u << (unsigned)i)) != 0u) {
      idx[n++] = i;
    }
  }
  out.n_used = (uint8_t)n;
  for (int k = 0; k < n; ++k) {
    if (!twip_finite(ranges_m[idx[k]])) {
      fail_fix(&out, TWIP_ERR_NAN);
      *fix = out;
      return TWIP_ERR_NAN;
    }
  }
  for (int k = 0; k < n; ++k) {
    float d = ranges_m[idx[k]];
    if (d < cfg->min_range_m || d > cfg->max_range_m) {
      fail_fix(&out, TWIP_ERR_RANGE);
      *fix = out;
      return TWIP_ERR_RANGE;
    }
  }
  if (n < 3) {
    fail_fix(&out, TWIP_ERR_DEGENERATE);
    *fix = out;
    return TWIP_ERR_DEGENERATE;
  }

  /* anchors relative to their centroid */
  float cen[3] = {0.0f, 0.0f, 0.0f};
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < 3; ++j) {
      cen[j] += cfg->anchor_m[idx[k]][j];
    }
  }
  for (int j = 0; j < 3; ++j) {
    cen[j] /= (float)n;
  }
  float a[TWIP_UWB_N_ANCHORS][3];
  float d[TWIP_UWB_N_ANCHORS];
  for (int k = 0; k < n; ++k) {
    for (int j = 0; j < 3; ++j) {
      a[k][j] = cfg->anchor_m[idx[k]][j] - cen[j];
    }
    d[k] = ranges_m[idx[k]];
  }

  /* 2-D or 3-D */
  bool coplanar = true;
  if (n == 4) {
    coplanar = tetra_min_height((const float(*)[3])a) <= cfg->coplanar_tol_m;
  }
  bool two_d;
  if (cfg->height_mode == TWIP_UWB_HEIGHT_KNOWN) {
    two_d = true;
  } else if (cfg->height_mode == TWIP_UWB_HEIGHT_AUTO) {
    two_d = coplanar;
  } else {
    if (coplanar) {
      fail_fix(&out, TWIP_ERR_DEGENERATE);
      *fix = out;
      return TWIP_ERR_DEGENERATE;
    }
    two_d = false;
  }
  out.mode_2d = two_d;
  const int dim = two_d ? 2 : 3;
  const float h = cfg->tag_height_m - cen[2];

  /* 1. linearised least squares, first used anchor as reference */
  float rho2[TWIP_UWB_N_ANCHORS];
  for (int k = 0; k < n; ++k) {
    float r2 = d[k] * d[k];
    if (two_d) {
      float dz = h - a[k][2];
      r2 -= dz * dz;
      if (r2 < 0.0f) {
        r2 = 0.0f;
      }
    }
    rho2[k] = r2;
  }
  float m[3][3] = {{0.0f, 0.0f, 0.0f}, {0.0f, 0.0f, 0.0f}, {0.0f, 0.0f, 0.0f}};
  float g[3] = {0.0f, 0.0f, 0.0f};
  float a0sq = 0.0f;
  for (int j = 0; j < dim; ++j) {
    a0sq += a[0][j] * a[0][j];
  }
  for (int k = 1; k < n; ++k) {
    float row[3] = {0.0f, 0.0f, 0.0f};
    float aksq = 0.0f;
    for (int j = 0; j < dim; ++j) {
      row[j] = 2.0f * (a[k][j] - a[0][j]);
      aksq += a[k][j] * a[k][j];
    }
    float rhs = rho2[0] - rho2[k] + aksq - a0sq;
    for (int i = 0; i < dim; ++i) {
      g[i] += row[i] * rhs;
      for (int j = 0; j < dim; ++j) {
        m[i][j] += row[i] * row[j];
      }
    }
  }
  float sol[3];
  if (!solve_normal(dim, m, g, cfg->min_rel_det, sol)) {
    fail_fix(&out, TWIP_ERR_DEGENERATE);
    *fix = out;
    return TWIP_ERR_DEGENERATE;
  }
  float p[3] = {sol[0], sol[1], two_d ? h : sol[2]};

  /* 2. Gauss-Newton refinement */
  float resid[TWIP_UWB_N_ANCHORS];
  float cost = 0.0f;
  bool cost_ok = true;
  for (int k = 0; k < n; ++k) {
    float diff[3] = {p[0] - a[k][0], p[1] - a[k][1], p[2] - a[k][2]};
    resid[k] = norm3(diff) - d[k];
    cost += resid[k] * resid[k];
  }
  for (unsigned it = 0u; it < (unsigned)cfg->gn_iters && cost_ok; ++it) {
    float jm[3][3] = {{0.0f, 0.0f, 0.0f}, {0.0f, 0.0f, 0.0f}, {0.0f, 0.0f, 0.0f}};
    float jg[3] = {0.0f, 0.0f, 0.0f};
    for (int k = 0; k < n && cost_ok; ++k) {
      float diff[3] = {p[0] - a[k][0], p[1] - a[k][1], p[2] - a[k][2]};
      float dist = norm3(diff);
      if (dist < k_min_dist_m) {
        cost_ok = false;
        break;
      }
      float f = dist - d[k];
      for (int i = 0; i < dim; ++i) {
        float ji = diff[i] / dist;
        jg[i] -= ji * f;
        for (int j = 0; j < dim; ++j) {
          jm[i][j] += ji * diff[j] / dist;
        }
      }
    }
    float step[3];
    if (!cost_ok || !solve_normal(dim, jm, jg, cfg->min_rel_det, step)) {
      break;
    }
    float pn[3] = {p[0] + step[0], p[1] + step[1], two_d ? h : p[2] + step[2]};
    float cn = 0.0f;
    float rn[TWIP_UWB_N_ANCHORS];
    for (int k = 0; k < n; ++k) {
      float diff[3] = {pn[0] - a[k][0], pn[1] - a[k][1], pn[2] - a[k][2]};
      rn[k] = norm3(diff) - d[k];
      cn += rn[k] * rn[k];
    }
    if (!(cn <= cost)) {
      break; /* undo a step that does not improve the fit */
    }
    for (int j = 0; j < 3; ++j) {
      p[j] = pn[j];
    }
    for (int k = 0; k < n; ++k) {
      resid[k] = rn[k];
    }
    cost = cn;
  }

  /* 3. result */
  out.residual_m = sqrtf(cost / (float)n);
  for (int j = 0; j < 3; ++j) {
    out.pos_m[j] = p[j] + cen[j];
  }
  if (two_d) {
    out.pos_m[2] = cfg->tag_height_m;
  }
  if (!twip_finite(out.residual_m) || !twip_finite(out.pos_m[0]) ||
      !twip_finite(out.pos_m[1]) || !twip_finite(out.pos_m[2])) {
    fail_fix(&out, TWIP_ERR_DEGENERATE);
    *fix = out;
    return TWIP_ERR_DEGENERATE;
  }
  if (out.residual_m > cfg->max_residual_m) {
    fail_fix(&out, TWIP_ERR_INVALID);
    *fix = out;
    return TWIP_ERR_INVALID;
  }
  out.valid = true;
  out.status = (int32_t)TWIP_OK;
  *fix = out;
  return TWIP_OK;
}

static unsigned popcount4(unsigned m)
{
  unsigned c = 0u;
  for (unsigned i = 0u; i < 4u; ++i) {
    c += (m >> i) & 1u;
  }
  return c;
}

int twip_uwb_update(twip_uwb_t *ctx, const float ranges_m[TWIP_UWB_N_ANCHORS], uint8_t new_mask,
                    uint32_t tick, twip_uwb_fix_t *fix_out)
{
  if (ctx == NULL || fix_out == NULL || (ranges_m == NULL && new_mask != 0u)) {
    return (int)TWIP_ERR_NULL;
  }
  if ((new_mask & ~UWB_ALL_MASK) != 0u) {
    return (int)TWIP_ERR_INVALID;
  }
  if (!ctx->ready) {
    return (int)TWIP_ERR_STATE;
  }
  for (int i = 0; i < TWIP_UWB_N_ANCHORS; ++i) {
    unsigned bit = 1u << (unsigned)i;
    if ((new_mask & bit) == 0u) {
      continue;
    }
    float r = ranges_m[i];
    if (!twip_finite(r) || r < ctx->cfg.min_range_m || r > ctx->cfg.max_range_m) {
      ctx->n_rejected[i] += 1u;
      continue;
    }
    ctx->range_m[i] = r;
    ctx->range_tick[i] = tick;
    ctx->have_mask = (uint8_t)(ctx->have_mask | bit);
    ctx->fresh_mask = (uint8_t)(ctx->fresh_mask | bit);
    ctx->n_accepted[i] += 1u;
  }
  /* staleness */
  unsigned stale = 0u;
  for (int i = 0; i < TWIP_UWB_N_ANCHORS; ++i) {
    unsigned bit = 1u << (unsigned)i;
    if ((ctx->have_mask & bit) == 0u || (uint32_t)(tick - ctx->range_tick[i]) > ctx->cfg.max_age_ticks) {
      stale |= bit;
    }
  }
  ctx->fresh_mask = (uint8_t)(ctx->fresh_mask & ~stale);
  unsigned fresh = ctx->fresh_mask;
  bool go = (fresh == UWB_ALL_MASK) ||
            (popcount4(fresh) >= 3u && ((fresh | stale) & UWB_ALL_MASK) == UWB_ALL_MASK);
  if (!go) {
    return 0;
  }
  twip_uwb_fix_t fix;
  (void)twip_uwb_solve(ctx, ctx->range_m, (uint8_t)fresh, &fix);
  fix.tick = tick;
  ctx->fresh_mask = 0u;
  ctx->n_fixes += 1u;
  if (fix.valid) {
    ctx->n_valid_fixes += 1u;
  }
  ctx->last_fix = fix;
  *fix_out = fix;
  return 1;
}

twip_status_t twip_uwb_set_tag_height(twip_uwb_t *ctx, float tag_height_m)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_finite(tag_height_m)) {
    return TWIP_ERR_NAN;
  }
  if (fabsf(tag_height_m) > k_max_tag_height_m) {
    return TWIP_ERR_RANGE;
  }
  ctx->cfg.tag_height_m = tag_height_m;
  return TWIP_OK;
}

twip_status_t twip_uwb_get_last_fix(const twip_uwb_t *ctx, twip_uwb_fix_t *fix)
{
  if (ctx == NULL || fix == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!ctx->ready || ctx->n_fixes == 0u) {
    return TWIP_ERR_STATE;
  }
  *fix = ctx->last_fix;
  return TWIP_OK;
}
