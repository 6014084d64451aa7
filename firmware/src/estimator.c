#include "twip/estimator.h"
#include "common_priv.h"

#include <math.h>

/* covariance floors and ceilings (see estimator.h) */
#define VAR_FLOOR 1.0e-9f
#define POS_VAR_MAX 1.0e4f
#define YAW_VAR_MAX 10.0f

const twip_estimator_cfg_t twip_estimator_cfg_default = {
  .dt_s = 0.005f,
  .q_v_mps = 0.05f,
  .q_w_radps = 0.02f,
  .q_p_m = 0.02f,
  .uwb_sigma_m = 0.1f,
  .gate_nis = 10.83f,
  .uwb_reacquire_n = 40u,
  .tag_height_m = 0.15f,
  .axle_height_m = 0.04f,
  .yaw0_sigma_rad = 0.1f,
  .pos0_sigma_m = 0.15f,
  .quarantine_n = 10u,
  .quarantine_nis = 2.7f,
  .anchor_m = {{6.0f, 6.0f, 2.0f}, {-6.0f, 6.0f, 2.5f}, {-6.0f, -6.0f, 2.0f}, {6.0f, -6.0f, 2.5f}},
  .init_fixes = 3u,
  .init_tol_m = 0.5f,
  .fix_gate_m = 1.0f,
  .fix_lost_n = 5u,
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
                     c->fix_gate_m};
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
      !in_range(c->fix_gate_m, 0.1f, 100.0f) || c->fix_lost_n > 1000u) {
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
 * correlation above 1 (rounding) is pulled back so P stays positive. */
static void condition(float P[TWIP_EST_N_STATES][TWIP_EST_N_STATES])
{
  const float vmax[TWIP_EST_N_STATES] = {POS_VAR_MAX, POS_VAR_MAX, YAW_VAR_MAX};
  for (uint32_t i = 0; i < TWIP_EST_N_STATES; i++) {
    if (P[i][i] < VAR_FLOOR) {
      P[i][i] = VAR_FLOOR;
    }
    if (P[i][i] > vmax[i]) {
      const float k = sqrtf(vmax[i] / P[i][i]);
      for (uint32_t j = 0; j < TWIP_EST_N_STATES; j++) {
        P[i][j] *= k;
        P[j][i] *= k;
      }
      P[i][i] = vmax[i];
    }
  }
  for (uint32_t i = 0; i < TWIP_EST_N_STATES; i++) {
    for (uint32_t j = i + 1u; j < TWIP_EST_N_STATES; j++) {
      float p = 0.5f * (P[i][j] + P[j][i]);
      const float lim = 0.999f * sqrtf(P[i][i] * P[j][j]);
      if (p > lim) {
        p = lim;
      } else if (p < -lim) {
        p = -lim;
      }
      P[i][j] = p;
      P[j][i] = p;
    }
  }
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
  est->s.delta_rad = twip_wrap_pi(delta_rad);
  for (uint32_t i = 0; i < 2u; i++) {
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
  if (est == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_finite(theta_rad) || !twip_finite(theta_rate_radps) || !twip_finite(v_mps) ||
      !twip_finite(w_radps)) {
    return TWIP_ERR_NAN;
  }
  const float dt = est->cfg.dt_s;
  const float d_mid = est->s.delta_rad + 0.5f * w_radps * dt;
  const float c = cosf(d_mid);
  const float s = sinf(d_mid);
  est->s.x_m += v_mps * c * dt;
  est->s.y_m += v_mps * s * dt;
  if (est->cand_n > 0u) { /* a start-up candidate moves with the vehicle */
    est->cand_x_m += v_mps * c * dt;
    est->cand_y_m += v_mps * s * dt;
  }
  est->s.delta_rad = twip_wrap_pi(est->s.delta_rad + w_radps * dt);
  est->s.v_mps = v_mps;
  est->s.w_radps = w_radps;
  est->s.theta_rad = theta_rad;
  est->s.theta_rate_radps = theta_rate_radps;
  est->accepted_mask = 0u;
  est->gated_mask = 0u;

  /* P = F P F^T + Q with F = I + e * [f0, f1, 0] (e = column of delta) */
  float (*P)[TWIP_EST_N_STATES] = est->P;
  const float f0 = -v_mps * s * dt;
  const float f1 = v_mps * c * dt;
  /* A = F P: rows 0, 1 gain f * row 2 */
  float A[TWIP_EST_N_STATES][TWIP_EST_N_STATES];
  for (uint32_t j = 0; j < TWIP_EST_N_STATES; j++) {
    A[0][j] = P[0][j] + f0 * P[2][j];
    A[1][j] = P[1][j] + f1 * P[2][j];
    A[2][j] = P[2][j];
  }
  /* P' = A F^T: columns 0, 1 gain f * column 2 */
  for (uint32_t i = 0; i < TWIP_EST_N_STATES; i++) {
    P[i][0] = A[i][0] + f0 * A[i][2];
    P[i][1] = A[i][1] + f1 * A[i][2];
    P[i][2] = A[i][2];
  }
  const float qv = est->cfg.q_v_mps * est->cfg.q_v_mps * dt;
  const float qp = est->cfg.q_p_m * est->cfg.q_p_m * dt;
  P[0][0] += qv * c * c + qp;
  P[0][1] += qv * c * s;
  P[1][0] += qv * c * s;
  P[1][1] += qv * s * s + qp;
  P[2][2] += est->cfg.q_w_radps * est->cfg.q_w_radps * dt;
  condition(P);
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
  est->s.x_m = ax;
  est->s.y_m = ay;
  const float pv = est->cfg.pos0_sigma_m * est->cfg.pos0_sigma_m;
  const float yv_min = est->cfg.yaw0_sigma_rad * est->cfg.yaw0_sigma_rad;
  const float yv = (est->P[2][2] > yv_min) ? est->P[2][2] : yv_min;
  for (uint32_t i = 0; i < TWIP_EST_N_STATES; i++) {
    for (uint32_t j = 0; j < TWIP_EST_N_STATES; j++) {
      est->P[i][j] = 0.0f;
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
  const float H[TWIP_EST_N_STATES] = {dx / h, dy / h, a * (-dx * sd + dy * cd) / h};
  float (*P)[TWIP_EST_N_STATES] = est->P;
  float PH[TWIP_EST_N_STATES];
  for (uint32_t i = 0; i < TWIP_EST_N_STATES; i++) {
    PH[i] = P[i][0] * H[0] + P[i][1] * H[1] + P[i][2] * H[2];
  }
  const float R = c->uwb_sigma_m * c->uwb_sigma_m;
  const float S = H[0] * PH[0] + H[1] * PH[1] + H[2] * PH[2] + R;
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
  float K[TWIP_EST_N_STATES];
  for (uint32_t i = 0; i < TWIP_EST_N_STATES; i++) {
    K[i] = PH[i] / S;
  }
  est->s.x_m += K[0] * nu;
  est->s.y_m += K[1] * nu;
  est->s.delta_rad = twip_wrap_pi(est->s.delta_rad + K[2] * nu);
  /* Joseph form: P = (I - K H) P (I - K H)^T + K R K^T */
  float IKH[TWIP_EST_N_STATES][TWIP_EST_N_STATES];
  for (uint32_t i = 0; i < TWIP_EST_N_STATES; i++) {
    for (uint32_t j = 0; j < TWIP_EST_N_STATES; j++) {
      IKH[i][j] = ((i == j) ? 1.0f : 0.0f) - K[i] * H[j];
    }
  }
  float A[TWIP_EST_N_STATES][TWIP_EST_N_STATES];
  for (uint32_t i = 0; i < TWIP_EST_N_STATES; i++) {
    for (uint32_t j = 0; j < TWIP_EST_N_STATES; j++) {
      A[i][j] = IKH[i][0] * P[0][j] + IKH[i][1] * P[1][j] + IKH[i][2] * P[2][j];
    }
  }
  for (uint32_t i = 0; i < TWIP_EST_N_STATES; i++) {
    for (uint32_t j = 0; j < TWIP_EST_N_STATES; j++) {
      P[i][j] = A[i][0] * IKH[j][0] + A[i][1] * IKH[j][1] + A[i][2] * IKH[j][2] + K[i] * R * K[j];
    }
  }
  condition(P);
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
