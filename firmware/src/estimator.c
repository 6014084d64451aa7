#include "twip/estimator.h"
#include "common_priv.h"

#include <math.h>

/* covariance floors and ceilings (see estimator.h) */
#define VAR_FLOOR 1.0e-9f
#define POS_VAR_MAX 1.0e4f
#define YAW_VAR_MAX 10.0f
#define SCALE_VAR_MAX 0.25f
#define N TWIP_EST_N_STATES

const twip_estimator_cfg_t twip_estimator_cfg_default = {
  .dt_s = 0.005f,
  .q_v_mps = 0.005f,
  .q_w_radps = 0.002f,
  .q_p_m = 0.002f,
  .uwb_sigma_m = 0.2f,
  .gate_nis = 2.7f,
  .uwb_reacquire_n = 40u,
  .tag_height_m = 0.15f,
  .axle_height_m = 0.04f,
  .yaw0_sigma_rad = 0.1f,
  .pos0_sigma_m = 0.15f,
  .quarantine_n = 10u,
  .quarantine_nis = 0.68f,
  .anchor_m = {{6.0f, 6.0f, 2.0f}, {-6.0f, 6.0f, 2.5f}, {-6.0f, -6.0f, 2.0f}, {6.0f, -6.0f, 2.5f}},
  .init_fixes = 3u,
  .init_tol_m = 0.5f,
  .fix_gate_m = 1.0f,
  .fix_lost_n = 5u,
  .kv0_sigma = 0.01f,
  .kw0_sigma = 0.015f,
  .q_kv_rts = 1.0e-4f,
  .q_kw_rts = 1.0e-3f,
  .scale_max = 0.1f,
  .cov_ticks = 20u,
};

static bool in_range(float v, float lo, float hi)
{
  return v >= lo && v <= hi;
}

static twip_status_t check_cfg(const twip_estimator_cfg_t *c)
{
  const float f[] = {c->dt_s,         c->q_v_mps,        c->q_w_radps,     c->q_p_m,
                     c->uwb_sigma_m,  c->gate_nis,       c->tag_height_m,  c->axle_height_m,
                     c->yaw0_sigma_rad, c->pos0_sigma_m, c->quarantine_nis, c->init_tol_m,
                     c->fix_gate_m,   c->kv0_sigma,      c->kw0_sigma,     c->q_kv_rts,
                     c->q_kw_rts,     c->scale_max};
  for (uint32_t i = 0; i < sizeof f / sizeof f[0]; i++) {
    if (!twip_finite(f[i])) {
      return TWIP_ERR_NAN;
    }
  }
  for (uint32_t i = 0; i < TWIP_EST_N_ANCHORS; i++) {
    for (uint32_t j = 0; j < 3u; j++) {
      if (!twip_finite(c->anchor_m[i][j])) {
        return TWIP_ERR_NAN;
      }
    }
  }
  if (!in_range(c->dt_s, 1e-3f, 1e-2f) || !in_range(c->q_v_mps, 0.0f, 10.0f) ||
      !in_range(c->q_w_radps, 0.0f, 10.0f) || !in_range(c->q_p_m, 0.0f, 10.0f) ||
      c->uwb_sigma_m < 0.001f || c->uwb_sigma_m > 10.0f || c->gate_nis < 0.1f ||
      c->gate_nis > 1000.0f || c->uwb_reacquire_n < 1u || !in_range(c->tag_height_m, 0.0f, 2.0f) ||
      !in_range(c->axle_height_m, 0.0f, 2.0f) || !in_range(c->yaw0_sigma_rad, 0.001f, 4.0f) ||
      !in_range(c->pos0_sigma_m, 0.001f, 10.0f) || c->quarantine_n > 1000u ||
      c->quarantine_nis < 0.1f || c->quarantine_nis > c->gate_nis || c->init_fixes < 1u ||
      c->init_fixes > 100u || !in_range(c->init_tol_m, 0.01f, 10.0f) ||
      !in_range(c->fix_gate_m, 0.1f, 100.0f) || c->fix_lost_n > 1000u ||
      !in_range(c->kv0_sigma, 0.0f, 0.5f) || !in_range(c->kw0_sigma, 0.0f, 0.5f) ||
      !in_range(c->q_kv_rts, 0.0f, 0.1f) || !in_range(c->q_kw_rts, 0.0f, 0.1f) ||
      !in_range(c->scale_max, 0.001f, 0.5f) || c->cov_ticks < 1u || c->cov_ticks > 200u) {
    return TWIP_ERR_RANGE;
  }
  for (uint32_t i = 0; i < TWIP_EST_N_ANCHORS; i++) {
    for (uint32_t j = 0; j < 3u; j++) {
      if (fabsf(c->anchor_m[i][j]) > 1000.0f) {
        return TWIP_ERR_RANGE;
      }
    }
  }
  return TWIP_OK;
}

/* Symmetrise P and keep its diagonal within the floors/ceilings; a
 * correlation above 0.999 (rounding) is pulled back so P stays positive. A
 * state that is off (prior sigma 0: its row and column are 0) stays off. */
static void condition(float P[N][N], const twip_estimator_cfg_t *c)
{
  const float vmax[N] = {POS_VAR_MAX, POS_VAR_MAX, YAW_VAR_MAX, SCALE_VAR_MAX, SCALE_VAR_MAX};
  const bool on[N] = {true, true, true, c->kv0_sigma > 0.0f, c->kw0_sigma > 0.0f};
  for (uint32_t i = 0; i < N; i++) {
    if (!on[i]) {
      continue;
    }
    if (P[i][i] < VAR_FLOOR) {
      P[i][i] = VAR_FLOOR;
    }
    if (P[i][i] > vmax[i]) {
      const float k = sqrtf(vmax[i] / P[i][i]);
      for (uint32_t j = 0; j < N; j++) {
        P[i][j] *= k;
        P[j][i] *= k;
      }
      P[i][i] = vmax[i];
    }
  }
  for (uint32_t i = 0; i < N; i++) {
    for (uint32_t j = i + 1u; j < N; j++) {
      float p = 0.5f * (P[i][j] + P[j][i]);
      const float l2 = 0.998001f * P[i][i] * P[j][j]; /* (0.999 sigma_i sigma_j)^2 */
      if (p * p > l2) {
        const float lim = sqrtf(l2);
        p = (p > 0.0f) ? lim : -lim;
      }
      P[i][j] = p;
      P[j][i] = p;
    }
  }
}

/* P = Phi P Phi^T + Q of the pending ticks (into out; P and out may alias). */
static void propagated(const twip_estimator_t *est, float out[N][N])
{
  const float *f = est->phi;
  /* Phi = I + rows 0, 1: columns 2, 3, 4 (xd xv xw / yd yv yw); row 2: column 4 (dw) */
  float A[N][N];
  for (uint32_t j = 0; j < N; j++) { /* A = Phi P */
    const float p2 = est->P[2][j];
    const float p3 = est->P[3][j];
    const float p4 = est->P[4][j];
    A[0][j] = est->P[0][j] + f[0] * p2 + f[1] * p3 + f[2] * p4;
    A[1][j] = est->P[1][j] + f[3] * p2 + f[4] * p3 + f[5] * p4;
    A[2][j] = p2 + f[6] * p4;
    A[3][j] = p3;
    A[4][j] = p4;
  }
  for (uint32_t i = 0; i < N; i++) { /* out = A Phi^T */
    const float a2 = A[i][2];
    const float a3 = A[i][3];
    const float a4 = A[i][4];
    out[i][0] = A[i][0] + f[0] * a2 + f[1] * a3 + f[2] * a4;
    out[i][1] = A[i][1] + f[3] * a2 + f[4] * a3 + f[5] * a4;
    out[i][2] = a2 + f[6] * a4;
    out[i][3] = a3;
    out[i][4] = a4;
  }
  const float *q = est->qacc;
  out[0][0] += q[0];
  out[0][1] += q[1];
  out[1][0] += q[1];
  out[1][1] += q[2];
  out[2][2] += q[3];
  out[3][3] += q[4];
  out[4][4] += q[5];
}

/* Bring P up to now (the pending ticks' transition and noise). */
static void flush(twip_estimator_t *est)
{
  if (est->n_pending == 0u) {
    return;
  }
  propagated(est, est->P);
  condition(est->P, &est->cfg);
  for (uint32_t i = 0; i < 7u; i++) {
    est->phi[i] = 0.0f;
  }
  for (uint32_t i = 0; i < 6u; i++) {
    est->qacc[i] = 0.0f;
  }
  est->n_pending = 0u;
}

twip_status_t twip_estimator_init(twip_estimator_t *est, const twip_estimator_cfg_t *cfg)
{
  if (est == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  twip_status_t st = check_cfg(cfg);
  if (st != TWIP_OK) {
    return st;
  }
  const twip_estimator_t zero = {0};
  *est = zero;
  est->cfg = *cfg;
  est->P[0][0] = POS_VAR_MAX;
  est->P[1][1] = POS_VAR_MAX;
  est->P[2][2] = cfg->yaw0_sigma_rad * cfg->yaw0_sigma_rad;
  est->P[3][3] = cfg->kv0_sigma * cfg->kv0_sigma;
  est->P[4][4] = cfg->kw0_sigma * cfg->kw0_sigma;
  return TWIP_OK;
}

twip_status_t twip_estimator_set_heading(twip_estimator_t *est, float delta_rad)
{
  if (est == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_finite(delta_rad)) {
    return TWIP_ERR_NAN;
  }
  flush(est);
  est->s.delta_rad = twip_wrap_pi(delta_rad);
  for (uint32_t i = 0; i < N; i++) {
    est->P[i][2] = 0.0f;
    est->P[2][i] = 0.0f;
  }
  est->P[2][2] = est->cfg.yaw0_sigma_rad * est->cfg.yaw0_sigma_rad;
  return TWIP_OK;
}

twip_status_t twip_estimator_set_position(twip_estimator_t *est, float x_m, float y_m)
{
  if (est == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_finite(x_m) || !twip_finite(y_m)) {
    return TWIP_ERR_NAN;
  }
  est->s.x_m = x_m;
  est->s.y_m = y_m;
  est->pos_valid = false;
  est->pos_init = false;
  est->n_confirm = 0u;
  est->cand_n = 0u;
  est->n_fix_disagree = 0u;
  return TWIP_OK;
}

twip_status_t twip_estimator_predict(twip_estimator_t *est, float theta_rad,
                                     float theta_rate_radps, float v_mps, float w_radps)
{
  return twip_estimator_predict_n(est, theta_rad, theta_rate_radps, v_mps, w_radps, 1u);
}

twip_status_t twip_estimator_predict_n(twip_estimator_t *est, float theta_rad,
                                       float theta_rate_radps, float v_mps, float w_radps,
                                       uint32_t n_ticks)
{
  if (est == NULL) {
    return TWIP_ERR_NULL;
  }
  if (n_ticks < 1u || n_ticks > 1000u) {
    return TWIP_ERR_RANGE;
  }
  if (!twip_finite(theta_rad) || !twip_finite(theta_rate_radps) || !twip_finite(v_mps) ||
      !twip_finite(w_radps)) {
    return TWIP_ERR_NAN;
  }
  const twip_estimator_cfg_t *cf = &est->cfg;
  const float dt = cf->dt_s * (float)n_ticks; /* the real elapsed time (tick.h) */
  const float vc = (1.0f + est->kv) * v_mps; /* corrected by the scale states */
  const float hw = w_radps * dt;
  const float wc = (1.0f + est->kw) * w_radps;
  const float d_mid = est->s.delta_rad + 0.5f * wc * dt;
  const float c = cosf(d_mid);
  const float s = sinf(d_mid);
  est->s.x_m += vc * c * dt;
  est->s.y_m += vc * s * dt;
  if (est->cand_n > 0u) { /* a start-up candidate moves with the vehicle */
    est->cand_x_m += vc * c * dt;
    est->cand_y_m += vc * s * dt;
  }
  est->s.delta_rad = twip_wrap_pi(est->s.delta_rad + wc * dt);
  est->s.v_mps = vc;
  est->s.w_radps = wc;
  est->s.theta_rad = theta_rad;
  est->s.theta_rate_radps = theta_rate_radps;
  est->accepted_mask = 0u;
  est->gated_mask = 0u;

  /* Phi <- F Phi (the header's recursion; phi[6] = Phi_dw before this tick) */
  float *f = est->phi;
  const float f0 = -vc * s * dt;
  const float f1 = vc * c * dt;
  const float kw_arm = f[6] + 0.5f * hw;
  f[0] += f0;
  f[1] += v_mps * c * dt;
  f[2] += f0 * kw_arm;
  f[3] += f1;
  f[4] += v_mps * s * dt;
  f[5] += f1 * kw_arm;
  f[6] += hw;
  float *q = est->qacc;
  const float qv = cf->q_v_mps * cf->q_v_mps * dt;
  const float qp = cf->q_p_m * cf->q_p_m * dt;
  q[0] += qv * c * c + qp;
  q[1] += qv * c * s;
  q[2] += qv * s * s + qp;
  q[3] += cf->q_w_radps * cf->q_w_radps * dt;
  if (cf->kv0_sigma > 0.0f) {
    q[4] += cf->q_kv_rts * cf->q_kv_rts * dt;
  }
  if (cf->kw0_sigma > 0.0f) {
    q[5] += cf->q_kw_rts * cf->q_kw_rts * dt;
  }
  est->n_pending++;
  if (est->n_pending >= cf->cov_ticks) {
    flush(est);
  }
  return TWIP_OK;
}

/* The axle position under a tag at (tag_x, tag_y): the tag leans forward with the body. */
static void tag_to_axle(const twip_estimator_t *est, float tag_x_m, float tag_y_m, float *ax,
                        float *ay)
{
  const float arm = est->cfg.tag_height_m * sinf(est->s.theta_rad);
  *ax = tag_x_m - arm * cosf(est->s.delta_rad);
  *ay = tag_y_m - arm * sinf(est->s.delta_rad);
}

static twip_status_t check_fix_input(float tag_x_m, float tag_y_m)
{
  if (!twip_finite(tag_x_m) || !twip_finite(tag_y_m)) {
    return TWIP_ERR_NAN;
  }
  if (fabsf(tag_x_m) > 1000.0f || fabsf(tag_y_m) > 1000.0f) {
    return TWIP_ERR_RANGE;
  }
  return TWIP_OK;
}

/* n agreeing start-up fixes so far; the position is valid from init_fixes on. */
static void set_confirmed(twip_estimator_t *est, uint32_t n)
{
  est->n_confirm = n;
  if (n >= (uint32_t)est->cfg.init_fixes) {
    est->pos_valid = true;
  }
}

/* (Re)initialise the position at the axle position (ax, ay). */
static void snap_axle(twip_estimator_t *est, float ax, float ay)
{
  flush(est);
  est->s.x_m = ax;
  est->s.y_m = ay;
  const float pv = est->cfg.pos0_sigma_m * est->cfg.pos0_sigma_m;
  const float yv_min = est->cfg.yaw0_sigma_rad * est->cfg.yaw0_sigma_rad;
  const float yv = (est->P[2][2] > yv_min) ? est->P[2][2] : yv_min;
  /* the position and heading forget their correlations; the scales keep
   * their variances and their correlation with each other */
  for (uint32_t i = 0; i < N; i++) {
    for (uint32_t j = 0; j < N; j++) {
      if (i < 3u || j < 3u) {
        est->P[i][j] = (i == j) ? est->P[i][j] : 0.0f;
      }
    }
  }
  est->P[0][0] = pv;
  est->P[1][1] = pv;
  /* first snap keeps the heading prior; a re-acquisition re-opens it */
  est->P[2][2] = est->reacquire_pending ? yv : est->P[2][2];
  if (est->P[2][2] < VAR_FLOOR) {
    est->P[2][2] = VAR_FLOOR;
  }
  if (est->reacquire_pending) {
    est->n_reacquired++;
  }
  est->pos_init = true;
  est->reacquire_pending = false;
  est->n_consecutive_gated = 0u;
  est->n_fix_snaps++;
  est->cand_n = 0u;
  est->n_fix_disagree = 0u;
  set_confirmed(est, 1u);
}

twip_status_t twip_estimator_uwb_fix(twip_estimator_t *est, float tag_x_m, float tag_y_m)
{
  if (est == NULL) {
    return TWIP_ERR_NULL;
  }
  const twip_status_t st = check_fix_input(tag_x_m, tag_y_m);
  if (st != TWIP_OK) {
    return st;
  }
  if (est->pos_init && !est->reacquire_pending) {
    return TWIP_ERR_STATE;
  }
  float ax;
  float ay;
  tag_to_axle(est, tag_x_m, tag_y_m, &ax, &ay);
  snap_axle(est, ax, ay);
  est->n_confirm = est->cfg.init_fixes; /* vetted by the caller */
  est->pos_valid = true;
  return TWIP_OK;
}

int twip_estimator_uwb_offer_fix(twip_estimator_t *est, float tag_x_m, float tag_y_m)
{
  if (est == NULL) {
    return (int)TWIP_ERR_NULL;
  }
  const twip_status_t st = check_fix_input(tag_x_m, tag_y_m);
  if (st != TWIP_OK) {
    return (int)st;
  }
  const twip_estimator_cfg_t *c = &est->cfg;
  float ax;
  float ay;
  tag_to_axle(est, tag_x_m, tag_y_m, &ax, &ay);
  if (!est->pos_init || est->reacquire_pending) {
    est->last_fix_dist_m = 0.0f;
    snap_axle(est, ax, ay); /* first fix, or re-acquisition */
    return 1;
  }
  const float ex = ax - est->s.x_m;
  const float ey = ay - est->s.y_m;
  const float e = sqrtf(ex * ex + ey * ey);
  est->last_fix_dist_m = e;
  if (est->n_confirm < (uint32_t)c->init_fixes) {
    /* not confirmed yet: the fix agrees with the estimate, or with the
     * candidate of the last disagreeing fix (two fixes against one: re-snap to
     * their mean), or becomes the candidate */
    if (e <= c->init_tol_m) {
      est->cand_n = 0u;
      set_confirmed(est, est->n_confirm + 1u);
      return 0;
    }
    if (est->cand_n > 0u) {
      const float cx = ax - est->cand_x_m;
      const float cy = ay - est->cand_y_m;
      if (sqrtf(cx * cx + cy * cy) <= c->init_tol_m) {
        est->n_init_restarts++;
        snap_axle(est, 0.5f * (ax + est->cand_x_m), 0.5f * (ay + est->cand_y_m));
        set_confirmed(est, 2u);
        return 1;
      }
    }
    est->cand_x_m = ax;
    est->cand_y_m = ay;
    est->cand_n = 1u;
    return 0;
  }
  /* the fix check: a running filter far from the fixes is lost */
  if (!(e <= c->fix_gate_m)) {
    est->n_fix_disagree++;
    if (c->fix_lost_n > 0u && est->n_fix_disagree >= (uint32_t)c->fix_lost_n) {
      est->reacquire_pending = true;
      est->n_lost_by_fix++;
      est->n_fix_disagree = 0u;
    }
  } else {
    est->n_fix_disagree = 0u;
  }
  return 0;
}

int twip_estimator_uwb_range(twip_estimator_t *est, uint8_t anchor, float range_m)
{
  if (est == NULL) {
    return (int)TWIP_ERR_NULL;
  }
  if (anchor >= TWIP_EST_N_ANCHORS) {
    return (int)TWIP_ERR_INVALID;
  }
  if (!twip_finite(range_m)) {
    return (int)TWIP_ERR_NAN;
  }
  if (range_m < 0.0f || range_m > 1000.0f) {
    return (int)TWIP_ERR_RANGE;
  }
  if (!est->pos_init) {
    return (int)TWIP_ERR_STATE;
  }
  const twip_estimator_cfg_t *c = &est->cfg;
  const float sd = sinf(est->s.delta_rad);
  const float cd = cosf(est->s.delta_rad);
  const float a = c->tag_height_m * sinf(est->s.theta_rad);
  const float dx = est->s.x_m + a * cd - c->anchor_m[anchor][0];
  const float dy = est->s.y_m + a * sd - c->anchor_m[anchor][1];
  const float dz = c->axle_height_m + c->tag_height_m * cosf(est->s.theta_rad) - c->anchor_m[anchor][2];
  const float h = sqrtf(dx * dx + dy * dy + dz * dz);
  const float hxy = sqrtf(dx * dx + dy * dy);
  if (!(h > 1e-3f) || !(hxy > 1e-3f * h)) {
    return (int)TWIP_ERR_DEGENERATE; /* no horizontal information */
  }
  flush(est);
  const float H0 = dx / h;
  const float H1 = dy / h;
  const float H2 = a * (-dx * sd + dy * cd) / h;
  float (*P)[N] = est->P;
  float PH[N];
  for (uint32_t i = 0; i < N; i++) {
    PH[i] = P[i][0] * H0 + P[i][1] * H1 + P[i][2] * H2;
  }
  const float R = c->uwb_sigma_m * c->uwb_sigma_m;
  const float S = H0 * PH[0] + H1 * PH[1] + H2 * PH[2] + R;
  const float nu = range_m - h;
  const float nis = nu * nu / S;
  if (!twip_finite(S) || !(S > 0.0f) || !twip_finite(nis)) {
    return (int)TWIP_ERR_DEGENERATE;
  }
  twip_est_anchor_diag_t *d = &est->anchor[anchor];
  d->last_range_m = range_m;
  d->last_innovation_m = nu;
  d->last_nis = nis;
  const float gate = (d->quarantine_left > 0u) ? c->quarantine_nis : c->gate_nis;
  if (nis > gate) {
    d->quarantine_left = c->quarantine_n;
    d->n_gated++;
    d->n_consecutive_gated++;
    d->last_result = TWIP_EST_RANGE_GATED;
    est->n_range_gated++;
    est->gated_mask = (uint8_t)(est->gated_mask | (1u << anchor));
    est->n_consecutive_gated++;
    if (est->n_consecutive_gated >= c->uwb_reacquire_n) {
      est->reacquire_pending = true;
    }
    return 0;
  }
  const float inv_s = 1.0f / S;
  est->s.x_m += PH[0] * inv_s * nu;
  est->s.y_m += PH[1] * inv_s * nu;
  est->s.delta_rad = twip_wrap_pi(est->s.delta_rad + PH[2] * inv_s * nu);
  est->kv = twip_clampf(est->kv + PH[3] * inv_s * nu, -c->scale_max, c->scale_max);
  est->kw = twip_clampf(est->kw + PH[4] * inv_s * nu, -c->scale_max, c->scale_max);
  /* P -= (P H^T)(P H^T)^T / S, upper triangle mirrored */
  for (uint32_t i = 0; i < N; i++) {
    const float ki = PH[i] * inv_s;
    for (uint32_t j = i; j < N; j++) {
      P[i][j] -= ki * PH[j];
      P[j][i] = P[i][j];
    }
  }
  condition(P, c);
  d->n_accepted++;
  if (d->quarantine_left > 0u) {
    d->quarantine_left--;
  }
  d->n_consecutive_gated = 0u;
  d->last_result = TWIP_EST_RANGE_ACCEPTED;
  est->n_range_accepted++;
  est->accepted_mask = (uint8_t)(est->accepted_mask | (1u << anchor));
  est->n_consecutive_gated = 0u;
  return 1;
}

twip_status_t twip_estimator_get_cov(const twip_estimator_t *est, float out[N][N])
{
  if (est == NULL || out == NULL) {
    return TWIP_ERR_NULL;
  }
  propagated(est, out);
  return TWIP_OK;
}

twip_status_t twip_estimator_get_scales(const twip_estimator_t *est, float *kv, float *kw)
{
  if (est == NULL) {
    return TWIP_ERR_NULL;
  }
  if (kv != NULL) {
    *kv = est->kv;
  }
  if (kw != NULL) {
    *kw = est->kw;
  }
  return TWIP_OK;
}

twip_status_t twip_estimator_get(const twip_estimator_t *est, twip_state_t *out)
{
  if (est == NULL || out == NULL) {
    return TWIP_ERR_NULL;
  }
  *out = est->s;
  return TWIP_OK;
}

twip_status_t twip_estimator_get_anchor(const twip_estimator_t *est, uint8_t anchor,
                                        twip_est_anchor_diag_t *out)
{
  if (est == NULL || out == NULL) {
    return TWIP_ERR_NULL;
  }
  if (anchor >= TWIP_EST_N_ANCHORS) {
    return TWIP_ERR_INVALID;
  }
  *out = est->anchor[anchor];
  return TWIP_OK;
}
