/**
 * @file control.c
 * @brief Dual-loop controller: inner P / S / 2S, outer D / B (see control.h
 *        for the laws).
 */
#include "twip/control.h"
#include "common_priv.h"

#include <math.h>

#define CTL_PI 3.14159265358979f
#define CTL_TWO_PI 6.28318530717959f
/* tilt beyond which the input gain b2 is evaluated at the limit (fallen) */
#define CTL_THETA_B_MAX 1.0f

/* Tuned with tools/tuning/tune_2sb.py (closed loop with hil_sim.plant, true
 * state, 1 kHz plant, 200 Hz controller). */
const twip_control_cfg_t twip_control_cfg_default = {
  .inner = TWIP_INNER_2S,
  .outer = TWIP_OUTER_B,
  .dt_s = 0.005f,
  .plant = TWIP_PLANT_PARAMS_TABLE1,
  .lambda1 = 0.0f,
  .lambda2 = 0.5f,
  .lambda3 = 10.0f,
  .lambda4 = 10.0f,
  .b_w_ey_gain = 0.0f,
  .c1 = 5.0f,
  .c2 = 3.0f,
  .c3 = 8.0f,
  .c4 = -6.0f,
  .sta_w = {
    .k1_init = 2.0f, .k1_min = 1.0f, .k1_max = 20.0f,
    .k2 = 10.0f, .k4 = 0.0f,
    .varpi = 5.0f, .gamma = 2.0f, .mu = 0.05f, .eps = 1.0f, .eta = 1.0f,
    .z_max = 50.0f,
  },
  .sta_v = {
    .k1_init = 2.0f, .k1_min = 1.0f, .k1_max = 20.0f,
    .k2 = 45.0f, .k4 = 0.0f, /* robust to the vehicle population: docs/model.md §2.6.1 */
    .varpi = 5.0f, .gamma = 2.0f, .mu = 0.05f, .eps = 1.0f, .eta = 1.0f,
    .z_max = 50.0f,
  },
  .tau_wheel_max_nm = 0.8f,
  .v_filter_hz = 5.0f,
  .w_filter_hz = 8.0f,
  .e_s_max_m = 2.0f,
  .e_psi_max_rad = 2.0f,
  .v_d_max_mps = 1.5f,
  .theta_cmd_max_rad = 0.25f,
  .w_d_max_radps = 5.0f,
  .outer_aw = 1u,
  /* inner S: grid search tools/tuning/tune_s.py (see control.h) */
  .s_k1_radps2 = 10.0f,
  .s_k2_radps2 = 21.0f,
  .s_phi1_radps = 0.5f,
  .s_phi2_radps = 0.5f,
  /* inner P: discrete LQR on the linearised model, mapped onto the PID cascade
   * (tools/tuning/lqr_p.py; the Ziegler-Nichols set of tools/tuning/ziegler_nichols.py
   * is the documented alternative, control.h) */
  .p_kp_nm_per_rad = 5.2238f,
  .p_ki_nm_per_rads = 0.0f,
  .p_kd_nms_per_rad = 0.33648f,
  .p_vkp_rad_per_mps = 0.16586f,
  .p_vki_rad_per_m = 0.0811927f,
  .p_wkp_nms_per_rad = 0.204368f,
  .p_wki_nm_per_rad = 0.996822f,
  .p_wkd_nms2_per_rad = 0.0f,
  .p_i_max_nm = 0.4f,
  /* outer D: tools/tuning/tune_outer.py (full SIL, paper profile) */
  .d_lambda2 = 0.5f,
  .d_lambda3 = 10.0f,
  .d_lambda4 = 10.0f,
};

/* ------------------------------------------------------------------ helpers */

static float sgnf(float x)
{
  return x > 0.0f ? 1.0f : (x < 0.0f ? -1.0f : 0.0f);
}

static bool all_finite(const float *v, int n)
{
  for (int i = 0; i < n; ++i) {
    if (!twip_finite(v[i])) {
      return false;
    }
  }
  return true;
}

static twip_status_t validate_plant(const twip_plant_params_t *p)
{
  const float v[10] = {p->m_kg, p->mw_kg, p->r_m, p->l_m, p->jw_kgm2,
                       p->jtheta_kgm2, p->jdelta_kgm2, p->d_m, p->g_mps2, p->jm_kgm2};
  if (!all_finite(v, 10)) {
    return TWIP_ERR_NAN;
  }
  if (p->jm_kgm2 < 0.0f || p->jm_kgm2 > 1.0f) {
    return TWIP_ERR_RANGE;
  }
  if (!(p->m_kg > 0.0f) || !(p->r_m > 0.0f) || !(p->l_m > 0.0f) || !(p->jtheta_kgm2 > 0.0f) ||
      !(p->jdelta_kgm2 > 0.0f) || !(p->d_m > 0.0f) || !(p->g_mps2 > 0.0f) ||
      p->mw_kg < 0.0f || p->jw_kgm2 < 0.0f) {
    return TWIP_ERR_RANGE;
  }
  if (p->m_kg > 1000.0f || p->r_m > 10.0f || p->l_m > 10.0f || p->d_m > 10.0f ||
      p->g_mps2 > 100.0f) {
    return TWIP_ERR_RANGE;
  }
  return TWIP_OK;
}

/* jc = 2 J_m / r: the rotors' constant forward-pitch coupling (section 1.8;
 * 0 without rotors: the paper's equations exactly) */
typedef struct {
  float P, Q, alpha, ml, ml2, m2l2, jc;
} consts_t;

static consts_t make_consts(const twip_plant_params_t *p)
{
  consts_t k;
  k.P = p->m_kg * p->l_m * p->l_m + p->jtheta_kgm2;
  k.Q = p->m_kg + 2.0f * p->mw_kg + 2.0f * p->jw_kgm2 / (p->r_m * p->r_m);
  k.alpha = p->d_m * p->d_m * (2.0f * p->mw_kg + p->jw_kgm2 / (p->r_m * p->r_m)) + p->jdelta_kgm2;
  k.ml = p->m_kg * p->l_m;
  k.ml2 = k.ml * p->l_m;
  k.m2l2 = k.ml * k.ml;
  k.jc = 0.0f;
  if (p->jm_kgm2 > 0.0f) {
    /* the two rotors turn at (v -+ D w) / r - theta_rate: kinetic energy
     * J_m [(v^2 + D^2 w^2) / r^2 - 2 v theta_rate / r + theta_rate^2] */
    const float j2 = 2.0f * p->jm_kgm2;
    k.P += j2;
    k.Q += j2 / (p->r_m * p->r_m);
    k.alpha += p->d_m * p->d_m * j2 / (p->r_m * p->r_m);
    k.jc = j2 / p->r_m;
  }
  return k;
}

/* f/g terms of docs/model.md section 1.3. */
static void terms(const consts_t *k, const twip_plant_params_t *p, float th, float thd, float w,
                  twip_model_terms_t *o)
{
  const float s = sinf(th);
  const float c = cosf(th);
  const float s2 = 2.0f * s * c;
  const float iw = k->alpha + k->ml2 * s * s;
  const float w2 = w * w;
  const float thd2 = thd * thd;
  o->f1_radps2 = -k->ml2 * s2 * thd * w / iw;
  o->g1_radps2_per_nm = p->d_m / (p->r_m * iw);
  if (k->jc > 0.0f) {
    /* with the rotors the mass matrix's forward-pitch coupling m l c becomes
     * M = m l c - jc (section 1.8, c the cosine of the tilt); the same balances */
    const float M = k->ml * c - k->jc;
    const float inv_bm = 1.0f / (k->P * k->Q - M * M);
    const float grav = k->ml * p->g_mps2 * s + k->ml2 * s * c * w2; /* pitch-side terms */
    const float cent = k->ml * s * thd2;                            /* forward-side term */
    const float inv_bmr = inv_bm / p->r_m;
    o->f2_mps2 = (k->P * cent - M * grav) * inv_bm;
    o->f3_radps2 = (k->Q * grav - M * cent) * inv_bm;
    o->g2_mps2_per_nm = (k->P + M * p->r_m) * inv_bmr;
    o->g3_radps2_per_nm = -(k->Q * p->r_m + M) * inv_bmr;
    return;
  }
  const float beta = k->P * k->Q - k->m2l2 * c * c;
  const float inv2b = 0.5f / beta;
  o->f2_mps2 = (-k->m2l2 * p->g_mps2 * s2 - k->m2l2 * p->l_m * s2 * c * w2 +
                2.0f * k->P * k->ml * s * thd2) * inv2b;
  o->f3_radps2 = (-k->m2l2 * s2 * thd2 + k->Q * k->ml2 * s2 * w2 +
                  2.0f * k->Q * k->ml * p->g_mps2 * s) * inv2b;
  o->g2_mps2_per_nm = (k->P + k->ml * p->r_m * c) / (beta * p->r_m);
  o->g3_radps2_per_nm = -(k->Q * p->r_m + k->ml * c) / (beta * p->r_m);
}

/* Coefficients of the sliding-dynamics characteristic polynomial (control.h). */
static void charpoly(const consts_t *k, const twip_plant_params_t *p, float c2, float c3,
                     float c4, float *a2, float *a1, float *a0)
{
  twip_model_terms_t t0;
  terms(k, p, 0.0f, 0.0f, 0.0f, &t0);
  const float M0 = k->ml - k->jc; /* the coupling upright (section 1.8) */
  const float beta0 = k->jc > 0.0f ? k->P * k->Q - M0 * M0 : k->P * k->Q - k->m2l2;
  const float A2 = k->jc > 0.0f ? -M0 * k->ml * p->g_mps2 / beta0
                                : -k->m2l2 * p->g_mps2 / beta0; /* d f2 / d theta at 0 */
  const float A3 = k->Q * k->ml * p->g_mps2 / beta0; /* d f3 / d theta at 0 */
  const float b2 = t0.g3_radps2_per_nm - c4 * t0.g2_mps2_per_nm;
  const float G = t0.g2_mps2_per_nm / b2;
  /* state (e_s, v, theta) on s2 = 0, see control.h */
  const float m00 = 0.0f, m01 = -1.0f, m02 = 0.0f;
  const float m10 = G * c2 * c3 * c4;
  const float m11 = -G * (c3 * c4 - c2 * c4);
  const float m12 = A2 - G * (A3 - c4 * A2 - c3 * c3);
  const float m20 = -c2 * c4, m21 = c4, m22 = -c3;
  const float tr = m00 + m11 + m22;
  const float minors = (m00 * m11 - m01 * m10) + (m00 * m22 - m02 * m20) + (m11 * m22 - m12 * m21);
  const float det = m00 * (m11 * m22 - m12 * m21) - m01 * (m10 * m22 - m12 * m20) +
                    m02 * (m10 * m21 - m11 * m20);
  *a2 = -tr;
  *a1 = minors;
  *a0 = -det;
}

static twip_status_t validate_sta(const twip_sta_cfg_t *s)
{
  const float v[11] = {s->k1_init, s->k1_min, s->k1_max, s->k2, s->k4, s->varpi,
                       s->gamma, s->mu, s->eps, s->eta, s->z_max};
  if (!all_finite(v, 11)) {
    return TWIP_ERR_NAN;
  }
  for (int i = 0; i < 11; ++i) {
    if (v[i] < 0.0f || v[i] > 1.0e4f) {
      return TWIP_ERR_RANGE;
    }
  }
  if (s->k1_min > s->k1_max || s->k1_init < s->k1_min || s->k1_init > s->k1_max ||
      !(s->z_max > 0.0f)) {
    return TWIP_ERR_RANGE;
  }
  return TWIP_OK;
}

/* Ranges of the S and P gains (control.h). */
static twip_status_t validate_sp(const twip_control_cfg_t *c)
{
  const float v[13] = {c->s_k1_radps2, c->s_k2_radps2, c->s_phi1_radps, c->s_phi2_radps,
                       c->p_kp_nm_per_rad, c->p_ki_nm_per_rads, c->p_kd_nms_per_rad,
                       c->p_vkp_rad_per_mps, c->p_vki_rad_per_m, c->p_wkp_nms_per_rad,
                       c->p_wki_nm_per_rad, c->p_wkd_nms2_per_rad, c->p_i_max_nm};
  if (!all_finite(v, 13)) {
    return TWIP_ERR_NAN;
  }
  if (!(c->s_k1_radps2 > 0.0f) || c->s_k1_radps2 > 1.0e4f || !(c->s_k2_radps2 > 0.0f) ||
      c->s_k2_radps2 > 1.0e4f || !(c->s_phi1_radps > 0.0f) || c->s_phi1_radps > 100.0f ||
      !(c->s_phi2_radps > 0.0f) || c->s_phi2_radps > 100.0f) {
    return TWIP_ERR_RANGE;
  }
  if (!(c->p_kp_nm_per_rad > 0.0f) || c->p_kp_nm_per_rad > 100.0f ||
      c->p_ki_nm_per_rads < 0.0f || c->p_ki_nm_per_rads > 1000.0f ||
      c->p_kd_nms_per_rad < 0.0f || c->p_kd_nms_per_rad > 100.0f ||
      c->p_vkp_rad_per_mps < 0.0f || c->p_vkp_rad_per_mps > 10.0f ||
      c->p_vki_rad_per_m < 0.0f || c->p_vki_rad_per_m > 100.0f ||
      c->p_wkp_nms_per_rad < 0.0f || c->p_wkp_nms_per_rad > 100.0f ||
      c->p_wki_nm_per_rad < 0.0f || c->p_wki_nm_per_rad > 1000.0f ||
      c->p_wkd_nms2_per_rad < 0.0f || c->p_wkd_nms2_per_rad > 10.0f ||
      !(c->p_i_max_nm > 0.0f) || c->p_i_max_nm > 100.0f) {
    return TWIP_ERR_RANGE;
  }
  return TWIP_OK;
}

static twip_status_t validate_cfg(const twip_control_cfg_t *c)
{
  const float v[21] = {c->dt_s, c->lambda1, c->lambda2, c->lambda3, c->lambda4, c->c1, c->c2,
                       c->c3, c->c4, c->tau_wheel_max_nm, c->v_filter_hz, c->w_filter_hz,
                       c->e_s_max_m, c->e_psi_max_rad, c->v_d_max_mps, c->w_d_max_radps,
                       c->b_w_ey_gain, c->theta_cmd_max_rad, c->d_lambda2, c->d_lambda3,
                       c->d_lambda4};
  if (!all_finite(v, 21)) {
    return TWIP_ERR_NAN;
  }
  twip_status_t st = validate_plant(&c->plant);
  if (st != TWIP_OK) {
    return st;
  }
  st = validate_sta(&c->sta_w);
  if (st != TWIP_OK) {
    return st;
  }
  st = validate_sta(&c->sta_v);
  if (st != TWIP_OK) {
    return st;
  }
  st = validate_sp(c);
  if (st != TWIP_OK) {
    return st;
  }
  if (!(c->dt_s > 0.0f) || c->dt_s > 0.1f) {
    return TWIP_ERR_RANGE;
  }
  if (c->lambda1 < 0.0f || c->lambda1 > 100.0f || !(c->lambda2 > 0.0f) || c->lambda2 > 100.0f ||
      !(c->lambda3 > 0.0f) || c->lambda3 > 1000.0f || !(c->lambda4 > 0.0f) ||
      c->lambda4 > 100.0f) {
    return TWIP_ERR_RANGE;
  }
  if (!(c->d_lambda2 > 0.0f) || c->d_lambda2 > 100.0f || !(c->d_lambda3 > 0.0f) ||
      c->d_lambda3 > 1000.0f || !(c->d_lambda4 > 0.0f) || c->d_lambda4 > 100.0f) {
    return TWIP_ERR_RANGE;
  }
  if (!(c->c1 > 0.0f) || c->c1 > 1000.0f || !(c->c2 > 0.0f) || c->c2 > 1000.0f ||
      !(c->c3 > 0.0f) || c->c3 > 1000.0f) {
    return TWIP_ERR_RANGE;
  }
  /* c4 > 0 is unstable (docs/model.md section 2.5); c4 = 0 decouples speed from s2 */
  if (!(c->c4 < 0.0f) || c->c4 < -1000.0f) {
    return TWIP_ERR_RANGE;
  }
  if (!(c->tau_wheel_max_nm > 0.0f) || c->tau_wheel_max_nm > 100.0f) {
    return TWIP_ERR_RANGE;
  }
  /* prefilter: w_f dt <= 0.5 keeps the explicit discretisation well damped */
  const float f_max = 0.5f / (CTL_TWO_PI * c->dt_s);
  if (!(c->v_filter_hz > 0.0f) || c->v_filter_hz > f_max || !(c->w_filter_hz > 0.0f) ||
      c->w_filter_hz > f_max) {
    return TWIP_ERR_RANGE;
  }
  if (!(c->e_s_max_m > 0.0f) || c->e_s_max_m > 1000.0f || !(c->e_psi_max_rad > 0.0f) ||
      c->e_psi_max_rad > 1000.0f) {
    return TWIP_ERR_RANGE;
  }
  if (!(c->theta_cmd_max_rad > 0.0f) || c->theta_cmd_max_rad > 1.0f) {
    return TWIP_ERR_RANGE;
  }
  if (c->b_w_ey_gain < 0.0f || c->b_w_ey_gain > 1.0f) {
    return TWIP_ERR_RANGE;
  }
  if (c->outer_aw > 1u) {
    return TWIP_ERR_RANGE;
  }
  if (!(c->v_d_max_mps > 0.0f) || c->v_d_max_mps > 10.0f || !(c->w_d_max_radps > 0.0f) ||
      c->w_d_max_radps > 50.0f) {
    return TWIP_ERR_RANGE;
  }
  if (c->inner != TWIP_INNER_P && c->inner != TWIP_INNER_S && c->inner != TWIP_INNER_2S) {
    return TWIP_ERR_INVALID;
  }
  if (c->outer != TWIP_OUTER_D && c->outer != TWIP_OUTER_B) {
    return TWIP_ERR_INVALID;
  }
  if (c->inner == TWIP_INNER_P) {
    return TWIP_OK; /* the surfaces are not used; P's gains were range-checked above */
  }
  /* b2 = g3 - c4 g2 = -[Q r + c4 P + m l cosf(theta) (1 + c4 r)] / (beta r) must keep
   * its sign (and stay away from 0) for |theta| <= CTL_THETA_B_MAX: require the
   * bracket at cosf(CTL_THETA_B_MAX) to be at least 10 % of its upright value. */
  const consts_t k = make_consts(&c->plant);
  const float n_side = k.Q * c->plant.r_m + c->c4 * k.P;
  const float n_up = n_side + (k.ml - k.jc) * (1.0f + c->c4 * c->plant.r_m);
  const float n_lim =
      n_side + (k.ml * cosf(CTL_THETA_B_MAX) - k.jc) * (1.0f + c->c4 * c->plant.r_m);
  if (!(n_up > 0.0f) || !(n_lim > 0.1f * n_up)) {
    return TWIP_ERR_RANGE;
  }
  /* linearised sliding dynamics must be Hurwitz (Routh: a2, a0 > 0, a2 a1 > a0) */
  float a2, a1, a0;
  charpoly(&k, &c->plant, c->c2, c->c3, c->c4, &a2, &a1, &a0);
  if (!(a2 > 0.0f) || !(a0 > 0.0f) || !(a2 * a1 > a0)) {
    return TWIP_ERR_RANGE;
  }
  return TWIP_OK;
}

static void reset_state(twip_control_t *ctx)
{
  ctx->e_s_m = 0.0f;
  ctx->e_psi_rad = 0.0f;
  ctx->z_w = 0.0f;
  ctx->z_v = 0.0f;
  ctx->k1_w = ctx->cfg.sta_w.k1_init;
  ctx->k1_v = ctx->cfg.sta_v.k1_init;
  ctx->v_f_mps = 0.0f;
  ctx->dv_f_mps2 = 0.0f;
  ctx->w_f_radps = 0.0f;
  ctx->dw_f_radps2 = 0.0f;
  ctx->have_prev = 0;
  ctx->sat_v_prev = 0;
  ctx->sat_w_prev = 0;
  ctx->p_i_theta_rads = 0.0f;
  ctx->p_w_prev_radps = 0.0f;
  ctx->rcv_tau_nm = 0.0f;
  ctx->rcv_speed = 0;
}

/* ------------------------------------------------------------------ public */

twip_status_t twip_control_init(twip_control_t *ctx, const twip_control_cfg_t *cfg)
{
  if (ctx == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  const twip_status_t st = validate_cfg(cfg);
  if (st != TWIP_OK) {
    return st;
  }
  const consts_t k = make_consts(&cfg->plant);
  ctx->cfg = *cfg;
  ctx->P_kgm2 = k.P;
  ctx->Q_kg = k.Q;
  ctx->alpha_kgm2 = k.alpha;
  ctx->ml_kgm = k.ml;
  ctx->ml2_kgm2 = k.ml2;
  ctx->m2l2_kg2m2 = k.m2l2;
  ctx->jc_kgm = k.jc;
  reset_state(ctx);
  ctx->wheel_lim_on = 0;
  for (int j = 0; j < 2; j++) {
    ctx->wheel_lo_nm[j] = -cfg->tau_wheel_max_nm;
    ctx->wheel_hi_nm[j] = cfg->tau_wheel_max_nm;
  }
  ctx->initialised = 1;
  return TWIP_OK;
}

twip_status_t twip_control_set_wheel_limits(twip_control_t *ctx, bool on, float lo_l_nm,
                                            float hi_l_nm, float lo_r_nm, float hi_r_nm)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  if (ctx->initialised != 1) {
    return TWIP_ERR_STATE;
  }
  if (!on) {
    ctx->wheel_lim_on = 0;
    return TWIP_OK;
  }
  if (!twip_finite(lo_l_nm) || !twip_finite(hi_l_nm) || !twip_finite(lo_r_nm) ||
      !twip_finite(hi_r_nm)) {
    return TWIP_ERR_NAN;
  }
  const float t = ctx->rcv_tau_nm > 0.0f ? ctx->rcv_tau_nm : ctx->cfg.tau_wheel_max_nm;
  if (lo_l_nm > hi_l_nm || lo_r_nm > hi_r_nm) {
    return TWIP_ERR_RANGE;
  }
  /* always within the configured +-tau_wheel_max_nm (recovery: its cap) */
  ctx->wheel_lo_nm[0] = twip_clampf(lo_l_nm, -t, t);
  ctx->wheel_hi_nm[0] = twip_clampf(hi_l_nm, -t, t);
  ctx->wheel_lo_nm[1] = twip_clampf(lo_r_nm, -t, t);
  ctx->wheel_hi_nm[1] = twip_clampf(hi_r_nm, -t, t);
  ctx->wheel_lim_on = 1;
  return TWIP_OK;
}

twip_status_t twip_control_set_recovery(twip_control_t *ctx, float tau_cap_nm, bool speed_loop)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  if (ctx->initialised != 1) {
    return TWIP_ERR_STATE;
  }
  if (!twip_finite(tau_cap_nm) || tau_cap_nm < 0.0f) {
    return TWIP_ERR_RANGE;
  }
  if (tau_cap_nm == 0.0f && ctx->rcv_tau_nm > 0.0f) {
    ctx->e_s_m = 0.0f;
  }
  ctx->rcv_tau_nm = tau_cap_nm;
  ctx->rcv_speed = speed_loop ? 1 : 0;
  return TWIP_OK;
}

twip_status_t twip_control_reset(twip_control_t *ctx)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  if (ctx->initialised != 1) {
    return TWIP_ERR_STATE;
  }
  reset_state(ctx);
  return TWIP_OK;
}

twip_status_t twip_control_model_terms(const twip_plant_params_t *plant, float theta_rad,
                                       float theta_rate_radps, float w_radps,
                                       twip_model_terms_t *out)
{
  if (plant == NULL || out == NULL) {
    return TWIP_ERR_NULL;
  }
  const float v[3] = {theta_rad, theta_rate_radps, w_radps};
  if (!all_finite(v, 3)) {
    return TWIP_ERR_NAN;
  }
  const twip_status_t st = validate_plant(plant);
  if (st != TWIP_OK) {
    return st;
  }
  const consts_t k = make_consts(plant);
  terms(&k, plant, theta_rad, theta_rate_radps, w_radps, out);
  return TWIP_OK;
}

twip_status_t twip_control_sliding_charpoly(const twip_plant_params_t *plant, float c2, float c3,
                                            float c4, float *a2, float *a1, float *a0)
{
  if (plant == NULL || a2 == NULL || a1 == NULL || a0 == NULL) {
    return TWIP_ERR_NULL;
  }
  const float v[3] = {c2, c3, c4};
  if (!all_finite(v, 3)) {
    return TWIP_ERR_NAN;
  }
  const twip_status_t st = validate_plant(plant);
  if (st != TWIP_OK) {
    return st;
  }
  const consts_t k = make_consts(plant);
  twip_model_terms_t t0;
  terms(&k, plant, 0.0f, 0.0f, 0.0f, &t0);
  if (fabsf(t0.g3_radps2_per_nm - c4 * t0.g2_mps2_per_nm) < 1e-6f) {
    return TWIP_ERR_RANGE; /* b2 = 0: no equivalent control */
  }
  charpoly(&k, plant, c2, c3, c4, a2, a1, a0);
  return TWIP_OK;
}

/* One super-twisting channel: returns w, and the proposed integrator/gain
 * derivatives (applied after the saturation check). */
static float sta_w_term(float s, float k1, const twip_sta_cfg_t *g, float z)
{
  return -k1 * sqrtf(fabsf(s)) * sgnf(s) - g->k2 * s + z;
}

static void sta_update(const twip_sta_cfg_t *g, float dt, float s, float b, float tau_cmd,
                       float tau_applied, bool sat, float *z, float *k1)
{
  const float k3 = 2.0f * g->eps * (*k1);
  const float zdot = -k3 * sgnf(s) - g->k4 * s;
  /* u = (w - phi)/b: a change dz moves tau by dz / b. Freeze z if that pushes
   * further into the active limit. */
  const float excess = tau_cmd - tau_applied;
  const bool freeze = sat && (excess * (zdot / b) > 0.0f);
  if (!freeze) {
    *z = twip_clampf(*z + dt * zdot, -g->z_max, g->z_max);
  }
  float rate;
  if (*k1 > g->k1_min) {
    rate = g->varpi * sqrtf(0.5f * g->gamma) * sgnf(fabsf(s) - g->mu);
  } else {
    rate = g->eta;
  }
  if (sat && rate > 0.0f) {
    rate = 0.0f; /* no gain growth while the actuator cannot deliver */
  }
  *k1 = twip_clampf(*k1 + dt * rate, g->k1_min, g->k1_max);
}

/* Critically damped second-order prefilter x'' = wf^2 (u - x) - 2 wf x'
 * (semi-implicit Euler). On the first tick after init/reset it starts from the
 * measured value x0 with x' = 0 (bumpless: the command is approached smoothly
 * from where the vehicle is). */
static void prefilter(float *x, float *dx, float u, float x0, float f_hz, float dt, bool first)
{
  if (first) {
    *x = x0;
    *dx = 0.0f;
    return;
  }
  const float wf = CTL_TWO_PI * f_hz;
  *dx += dt * (wf * wf * (u - *x) - 2.0f * wf * (*dx));
  *x += dt * (*dx);
}

/* Outer-loop anti-windup (control.h): a prefilter step taken while the
 * channel was saturated is undone when it moved the command further from the
 * measured value. Returns true when it held the command. */
static bool aw_hold(float *x, float *dx, float x_old, float meas, bool sat)
{
  if (sat && fabsf(*x - meas) > fabsf(x_old - meas)) {
    *x = x_old;
    *dx = 0.0f;
    return true;
  }
  return false;
}

/* Torque allocation with balance priority (control.h). */
typedef struct {
  float tau_v, tau_w, tau_l, tau_r;
  bool sat_v, sat_w;
} alloc_t;

/* Torque allocation with balance priority (control.h) within the per-wheel ranges
 * [lo, hi]: tau_v within [lo_l + lo_r, hi_l + hi_r] first, then tau_w within what
 * both wheels still allow at that tau_v. With lo = -hi = -tau_wheel_max_nm (the
 * default; the motor drive's ranges when given, twip_control_set_wheel_limits) this
 * is tau_v within +-2 tau_max, tau_w within +-(2 tau_max - |tau_v|), bit for bit:
 * 2 tau_max - |tau_v| and its negation are the same roundings as the two bounds
 * below (IEEE subtraction is sign-symmetric, addition commutative). */
static alloc_t allocate_lim(float tau_v_cmd, float tau_w_cmd, const float *lo, const float *hi)
{
  alloc_t a;
  a.tau_v = twip_clampf(tau_v_cmd, lo[0] + lo[1], hi[0] + hi[1]);
  /* tau_r = (tau_v + tau_w)/2 in [lo_r, hi_r], tau_l = (tau_v - tau_w)/2 in [lo_l, hi_l] */
  const float w_lo_r = 2.0f * lo[1] - a.tau_v;
  const float w_lo_l = a.tau_v - 2.0f * hi[0];
  const float w_hi_r = 2.0f * hi[1] - a.tau_v;
  const float w_hi_l = a.tau_v - 2.0f * lo[0];
  const float w_lo = w_lo_r > w_lo_l ? w_lo_r : w_lo_l;
  const float w_hi = w_hi_r < w_hi_l ? w_hi_r : w_hi_l;
  a.tau_w = w_lo <= w_hi ? twip_clampf(tau_w_cmd, w_lo, w_hi) : 0.5f * (w_lo + w_hi);
  a.tau_l = twip_clampf(0.5f * (a.tau_v - a.tau_w), lo[0], hi[0]);
  a.tau_r = twip_clampf(0.5f * (a.tau_v + a.tau_w), lo[1], hi[1]);
  a.sat_v = a.tau_v != tau_v_cmd;
  a.sat_w = a.tau_w != tau_w_cmd;
  return a;
}

/* The allocation in force: the motor drive's ranges when given for this
 * tick, else the symmetric +-tau_wheel_max_nm. */
static alloc_t allocate(const twip_control_t *n, float tau_v_cmd, float tau_w_cmd)
{
  const float t = n->rcv_tau_nm > 0.0f ? n->rcv_tau_nm : n->cfg.tau_wheel_max_nm;
  const float sym_lo[2] = {-t, -t};
  const float sym_hi[2] = {t, t};
  const bool on = n->wheel_lim_on != 0;
  return allocate_lim(tau_v_cmd, tau_w_cmd, on ? n->wheel_lo_nm : sym_lo,
                      on ? n->wheel_hi_nm : sym_hi);
}

/* Fill the outputs common to every inner loop and remember the saturation. */
static void put_alloc(twip_control_t *n, const alloc_t *a, twip_control_out_t *o)
{
  o->tau_l_nm = a->tau_l;
  o->tau_r_nm = a->tau_r;
  o->tau_v_nm = a->tau_l + a->tau_r;
  o->tau_w_nm = a->tau_r - a->tau_l;
  o->v_ref_mps = n->v_f_mps;
  o->w_ref_radps = n->w_f_radps;
  o->dv_d_mps2 = n->dv_f_mps2;
  o->dw_d_radps2 = n->dw_f_radps2;
  o->saturated = a->sat_v || a->sat_w;
  n->sat_v_prev = a->sat_v ? 1 : 0;
  n->sat_w_prev = a->sat_w ? 1 : 0;
}

/* The s1/s2 surfaces of S and 2S and the known part of each channel's
 * s' = phi + b u (control.h). */
typedef struct {
  float e_w, e_v, s1, s2, us, b1, b2, phi1, phi2;
  bool us_clamped;
} surf_t;

static surf_t surfaces(const twip_control_t *n, const twip_state_t *est)
{
  const twip_control_cfg_t *c = &n->cfg;
  const consts_t k = {n->P_kgm2, n->Q_kg, n->alpha_kgm2, n->ml_kgm, n->ml2_kgm2, n->m2l2_kg2m2,
                      n->jc_kgm};
  surf_t sf;
  sf.e_w = n->w_f_radps - est->w_radps;
  sf.e_v = n->v_f_mps - est->v_mps;
  sf.s1 = c->c1 * n->e_psi_rad + sf.e_w;
  /* speed part of s2, limited to +-c3 theta_cmd_max: on s2 = 0 the vehicle
   * leans at most theta_cmd_max to correct a speed error */
  /* push recovery: e_s held (out of the speed part); balance only: the speed
   * part off as well, held like a clamped one */
  const bool rcv = n->rcv_tau_nm > 0.0f;
  const bool bal = rcv && n->rcv_speed == 0;
  const float us_raw = c->c4 * ((rcv ? 0.0f : c->c2 * n->e_s_m) + sf.e_v);
  const float us_lim = c->c3 * c->theta_cmd_max_rad;
  sf.us_clamped = bal || fabsf(us_raw) > us_lim;
  sf.us = bal ? 0.0f : twip_clampf(us_raw, -us_lim, us_lim);
  sf.s2 = sf.us + c->c3 * est->theta_rad + est->theta_rate_radps;
  twip_model_terms_t t;
  terms(&k, &c->plant, est->theta_rad, est->theta_rate_radps, est->w_radps, &t);
  /* input gains at a tilt clamped to +-CTL_THETA_B_MAX (beyond it the vehicle
   * has fallen; init guarantees b2 stays away from 0 on that range) */
  float g1 = t.g1_radps2_per_nm, g2 = t.g2_mps2_per_nm, g3 = t.g3_radps2_per_nm;
  if (fabsf(est->theta_rad) > CTL_THETA_B_MAX) {
    twip_model_terms_t tb;
    terms(&k, &c->plant, CTL_THETA_B_MAX, 0.0f, 0.0f, &tb);
    g2 = tb.g2_mps2_per_nm;
    g3 = tb.g3_radps2_per_nm;
  }
  sf.b1 = -g1;
  /* while the speed part is clamped its derivative is 0: s2' = c3 theta' + theta'' */
  const float c4e = sf.us_clamped ? 0.0f : c->c4;
  sf.b2 = g3 - c4e * g2;
  sf.phi1 = c->c1 * sf.e_w + n->dw_f_radps2 - t.f1_radps2;
  sf.phi2 = c4e * (c->c2 * sf.e_v + n->dv_f_mps2 - t.f2_mps2) +
            c->c3 * est->theta_rate_radps + t.f3_radps2;
  return sf;
}

/* Surface integrators e_s, e_psi with anti-windup (shared by S and 2S). */
static void surface_integrators(twip_control_t *n, const surf_t *sf, const alloc_t *a)
{
  const twip_control_cfg_t *c = &n->cfg;
  if (!a->sat_v && !sf->us_clamped && !(n->rcv_tau_nm > 0.0f)) {
    n->e_s_m = twip_clampf(n->e_s_m + c->dt_s * sf->e_v, -c->e_s_max_m, c->e_s_max_m);
  }
  if (!a->sat_w) {
    n->e_psi_rad = twip_clampf(n->e_psi_rad + c->dt_s * sf->e_w, -c->e_psi_max_rad, c->e_psi_max_rad);
  }
}

static void put_surfaces(const twip_control_t *n, const surf_t *sf, twip_control_out_t *o)
{
  o->s1_radps = sf->s1;
  o->s2_radps = sf->s2;
  o->theta_ref_rad = -sf->us / n->cfg.c3;
}

/* Torques of a sliding-mode law from its reaching terms w1, w2 (u = (w - phi)/b),
 * allocated and written to o with the surfaces; shared by S and 2S. */
static twip_status_t reach(twip_control_t *n, const surf_t *sf, float w1, float w2,
                           twip_control_out_t *o, float *tau_w_cmd, float *tau_v_cmd, alloc_t *a)
{
  *tau_w_cmd = (w1 - sf->phi1) / sf->b1;
  *tau_v_cmd = (w2 - sf->phi2) / sf->b2;
  if (!twip_finite(*tau_w_cmd) || !twip_finite(*tau_v_cmd)) {
    return TWIP_ERR_DEGENERATE;
  }
  *a = allocate(n, *tau_v_cmd, *tau_w_cmd);
  put_alloc(n, a, o);
  put_surfaces(n, sf, o);
  return TWIP_OK;
}

/* Inner 2S loop on a working copy n (derivative filter already updated). */
static twip_status_t inner_2s(twip_control_t *n, const twip_state_t *est,
                              twip_control_out_t *o)
{
  const twip_control_cfg_t *c = &n->cfg;
  const surf_t sf = surfaces(n, est);
  const float w1 = sta_w_term(sf.s1, n->k1_w, &c->sta_w, n->z_w);
  const float w2 = sta_w_term(sf.s2, n->k1_v, &c->sta_v, n->z_v);
  float tau_w_cmd, tau_v_cmd;
  alloc_t a;
  const twip_status_t st = reach(n, &sf, w1, w2, o, &tau_w_cmd, &tau_v_cmd, &a);
  if (st != TWIP_OK) {
    return st;
  }
  o->k1_w = n->k1_w;
  o->k1_v = n->k1_v;
  o->z_w = n->z_w;
  o->z_v = n->z_v;

  /* integrators and adaptation for the next tick */
  sta_update(&c->sta_w, c->dt_s, sf.s1, sf.b1, tau_w_cmd, a.tau_w, a.sat_w, &n->z_w, &n->k1_w);
  sta_update(&c->sta_v, c->dt_s, sf.s2, sf.b2, tau_v_cmd, a.tau_v, a.sat_v, &n->z_v, &n->k1_v);
  surface_integrators(n, &sf, &a);
  return TWIP_OK;
}

/* Boundary-layer saturation sat(s / phi), phi > 0. */
static float sat_bl(float s, float phi)
{
  return twip_clampf(s / phi, -1.0f, 1.0f);
}

/* Inner S loop: same surfaces and equivalent control as 2S, reaching term
 * w = -K sat(s / phi), u = (w - phi)/b (control.h). */
static twip_status_t inner_s(twip_control_t *n, const twip_state_t *est, twip_control_out_t *o)
{
  const twip_control_cfg_t *c = &n->cfg;
  const surf_t sf = surfaces(n, est);
  const float w1 = -c->s_k1_radps2 * sat_bl(sf.s1, c->s_phi1_radps);
  const float w2 = -c->s_k2_radps2 * sat_bl(sf.s2, c->s_phi2_radps);
  float tau_w_cmd, tau_v_cmd;
  alloc_t a;
  const twip_status_t st = reach(n, &sf, w1, w2, o, &tau_w_cmd, &tau_v_cmd, &a);
  if (st != TWIP_OK) {
    return st;
  }
  surface_integrators(n, &sf, &a);
  return TWIP_OK;
}

/* Inner P loop (control.h): speed PI -> lean command theta_ref (clamped to
 * +-theta_cmd_max), tilt PID on theta - theta_ref with the derivative on the
 * measured theta_rate, yaw-rate PID with the derivative on the measured w. */
static twip_status_t inner_p(twip_control_t *n, const twip_state_t *est, bool first,
                             twip_control_out_t *o)
{
  const twip_control_cfg_t *c = &n->cfg;
  const float dt = c->dt_s;
  const float e_v = n->v_f_mps - est->v_mps;
  const float e_w = n->w_f_radps - est->w_radps;
  /* speed PI: lean command (positive lean accelerates forward) */
  const bool rcv = n->rcv_tau_nm > 0.0f; /* push recovery: e_s held (and out) */
  const bool bal = rcv && n->rcv_speed == 0; /* ... balance only: no lean command */
  const float th_raw = bal ? 0.0f
                           : c->p_vkp_rad_per_mps * e_v + (rcv ? 0.0f : c->p_vki_rad_per_m * n->e_s_m);
  const float th_ref = twip_clampf(th_raw, -c->theta_cmd_max_rad, c->theta_cmd_max_rad);
  const bool th_clamped = bal || th_ref != th_raw;
  /* tilt PID: positive error (leaning forward of the command) drives the
   * wheels forward, under the body */
  const float e_th = est->theta_rad - th_ref;
  const float tau_v_cmd = c->p_kp_nm_per_rad * e_th + c->p_ki_nm_per_rads * n->p_i_theta_rads +
                          c->p_kd_nms_per_rad * est->theta_rate_radps;
  /* yaw-rate PID (omega' = f1 + g1 tau_w, g1 > 0) */
  const float dw_meas = first ? 0.0f : (est->w_radps - n->p_w_prev_radps) / dt;
  const float tau_w_cmd = c->p_wkp_nms_per_rad * e_w + c->p_wki_nm_per_rad * n->e_psi_rad -
                          c->p_wkd_nms2_per_rad * dw_meas;
  if (!twip_finite(tau_w_cmd) || !twip_finite(tau_v_cmd)) {
    return TWIP_ERR_DEGENERATE;
  }
  const alloc_t a = allocate(n, tau_v_cmd, tau_w_cmd);
  put_alloc(n, &a, o);
  o->s1_radps = 0.0f;
  o->s2_radps = 0.0f;
  o->theta_ref_rad = th_ref;
  n->p_w_prev_radps = est->w_radps;

  /* integrators: clamped (I terms within +-p_i_max_nm, e_s within e_s_max_m)
   * and frozen when integrating would push further into an active limit */
  const float ex_v = tau_v_cmd - a.tau_v;
  const float ex_w = tau_w_cmd - a.tau_w;
  if (c->p_ki_nm_per_rads > 0.0f && !(a.sat_v && ex_v * e_th > 0.0f)) {
    const float lim = c->p_i_max_nm / c->p_ki_nm_per_rads;
    n->p_i_theta_rads = twip_clampf(n->p_i_theta_rads + dt * e_th, -lim, lim);
  }
  /* e_s raises theta_ref, which lowers tau_v: d tau_v / d e_s = -Kp VKI */
  if (!rcv && !(a.sat_v && ex_v * e_v < 0.0f) && !(th_clamped && th_raw * e_v > 0.0f)) {
    n->e_s_m = twip_clampf(n->e_s_m + dt * e_v, -c->e_s_max_m, c->e_s_max_m);
  }
  if (!(a.sat_w && ex_w * e_w > 0.0f)) {
    float lim = c->e_psi_max_rad;
    if (c->p_wki_nm_per_rad > 0.0f && c->p_i_max_nm / c->p_wki_nm_per_rad < lim) {
      lim = c->p_i_max_nm / c->p_wki_nm_per_rad;
    }
    n->e_psi_rad = twip_clampf(n->e_psi_rad + dt * e_w, -lim, lim);
  }
  return TWIP_OK;
}

static void zero_out(twip_control_out_t *out)
{
  const twip_control_out_t z = {0};
  *out = z;
}

static bool state_finite(const twip_state_t *e)
{
  const float v[7] = {e->x_m, e->y_m, e->delta_rad, e->v_mps, e->w_radps, e->theta_rad,
                      e->theta_rate_radps};
  return all_finite(v, 7);
}

/* Common end of both steps: run the inner loop on the updated copy n, fill
 * the outputs and commit n to ctx only on success (ctx unchanged otherwise). */
static twip_status_t finish_step(twip_control_t *n, const twip_state_t *est, float v_d, float w_d,
                                 float e_x, float e_y, float e_d, twip_control_t *ctx,
                                 twip_control_out_t *out)
{
  const bool first = n->have_prev == 0;
  n->have_prev = 1;
  twip_control_out_t o;
  const twip_control_out_t z = {0};
  o = z;
  twip_status_t st;
  if (n->cfg.inner == TWIP_INNER_P) {
    st = inner_p(n, est, first, &o);
  } else if (n->cfg.inner == TWIP_INNER_S) {
    st = inner_s(n, est, &o);
  } else {
    st = inner_2s(n, est, &o);
  }
  if (st != TWIP_OK) {
    zero_out(out);
    return st;
  }
  o.v_d_mps = v_d;
  o.w_d_radps = w_d;
  o.e_x_m = e_x;
  o.e_y_m = e_y;
  o.e_delta_rad = e_d;
  *ctx = *n;
  *out = o;
  return TWIP_OK;
}

twip_status_t twip_control_step_track(twip_control_t *ctx, const twip_state_t *est,
                                      const twip_ref_t *ref, twip_control_out_t *out)
{
  if (ctx == NULL || est == NULL || ref == NULL || out == NULL) {
    return TWIP_ERR_NULL;
  }
  if (ctx->initialised != 1) {
    zero_out(out);
    return TWIP_ERR_STATE;
  }
  const float rv[7] = {ref->x_m, ref->y_m, ref->delta_rad, ref->v_mps, ref->w_radps,
                       ref->dv_mps2, ref->dw_radps2};
  if (!state_finite(est) || !all_finite(rv, 7)) {
    zero_out(out);
    return TWIP_ERR_NAN;
  }
  twip_control_t n = *ctx;
  const twip_control_cfg_t *c = &n.cfg;
  const bool first = n.have_prev == 0;

  /* Kanayama errors (docs/model.md section 2.1) */
  const float cd = cosf(est->delta_rad);
  const float sd = sinf(est->delta_rad);
  const float dx = ref->x_m - est->x_m;
  const float dy = ref->y_m - est->y_m;
  const float e_x = dx * cd + dy * sd;
  const float e_y = -dx * sd + dy * cd;
  const float e_d = twip_wrap_pi(ref->delta_rad - est->delta_rad);
  const float v_r = ref->v_mps;

  /* yaw law (the same form for D and B, each with its own gains) */
  const bool is_d = c->outer == TWIP_OUTER_D;
  const float l3 = is_d ? c->d_lambda3 : c->lambda3;
  const float l4 = is_d ? c->d_lambda4 : c->lambda4;
  const float w_d = twip_clampf(ref->w_radps + 2.0f * l3 * v_r * e_y * cosf(0.5f * e_d) +
                               l4 * sinf(0.5f * e_d),
                           -c->w_d_max_radps, c->w_d_max_radps);
  const float w_f_old = n.w_f_radps;
  prefilter(&n.w_f_radps, &n.dw_f_radps2, w_d, est->w_radps, c->w_filter_hz, c->dt_s, first);
  if (aw_hold(&n.w_f_radps, &n.dw_f_radps2, w_f_old, est->w_radps,
              !first && c->outer_aw != 0u && n.sat_w_prev != 0)) {
    n.n_aw_hold_w++;
  }

  float v_d;
  if (is_d) {
    /* D speed law (docs/model.md section 2.2): the Lyapunov law, its own lambda2 */
    v_d = twip_clampf(v_r * cosf(e_d) + c->d_lambda2 * e_x, -c->v_d_max_mps, c->v_d_max_mps);
  } else {
    /* B speed law (docs/model.md section 2.3, control.h): the virtual error
     * z = e_x - l1 tanh(w_r) e_y with z' = -l2 z. The coupling is scheduled on
     * the reference's yaw rate w_r, whose derivative dw_r the reference gives
     * exactly, and the yaw rate of the error kinematics is taken as w_r too (the
     * inner loop tracks it): no measured yaw rate and no prefilter derivative,
     * which spike at the release and carry the gyro's and UWB's noise. */
    const float w = ref->w_radps;
    const float th = tanhf(w);
    const float l1 = c->lambda1, l2 = c->lambda2;
    v_d = twip_clampf(v_r * cosf(e_d) + l2 * e_x + c->b_w_ey_gain * w * e_y + l1 * th * w * e_x -
                     l1 * th * (v_r * sinf(e_d) + l2 * e_y) -
                     l1 * (1.0f - th * th) * ref->dw_radps2 * e_y,
                 -c->v_d_max_mps, c->v_d_max_mps);
  }
  const float v_f_old = n.v_f_mps;
  prefilter(&n.v_f_mps, &n.dv_f_mps2, v_d, est->v_mps, c->v_filter_hz, c->dt_s, first);
  if (aw_hold(&n.v_f_mps, &n.dv_f_mps2, v_f_old, est->v_mps,
              !first && c->outer_aw != 0u && n.sat_v_prev != 0)) {
    n.n_aw_hold_v++;
  }
  return finish_step(&n, est, v_d, w_d, e_x, e_y, e_d, ctx, out);
}

twip_status_t twip_control_step_hold(twip_control_t *ctx, const twip_state_t *est,
                                     float v_d_mps, float w_d_radps, twip_control_out_t *out)
{
  if (ctx == NULL || est == NULL || out == NULL) {
    return TWIP_ERR_NULL;
  }
  if (ctx->initialised != 1) {
    zero_out(out);
    return TWIP_ERR_STATE;
  }
  if (!state_finite(est) || !twip_finite(v_d_mps) || !twip_finite(w_d_radps)) {
    zero_out(out);
    return TWIP_ERR_NAN;
  }
  if (fabsf(v_d_mps) > 10.0f || fabsf(w_d_radps) > 50.0f) {
    zero_out(out);
    return TWIP_ERR_RANGE;
  }
  twip_control_t n = *ctx;
  const bool first = n.have_prev == 0;
  const bool aw = !first && n.cfg.outer_aw != 0u;
  const float w_f_old = n.w_f_radps;
  const float v_f_old = n.v_f_mps;
  prefilter(&n.w_f_radps, &n.dw_f_radps2,
            twip_clampf(w_d_radps, -n.cfg.w_d_max_radps, n.cfg.w_d_max_radps), est->w_radps,
            n.cfg.w_filter_hz, n.cfg.dt_s, first);
  if (aw_hold(&n.w_f_radps, &n.dw_f_radps2, w_f_old, est->w_radps, aw && n.sat_w_prev != 0)) {
    n.n_aw_hold_w++;
  }
  prefilter(&n.v_f_mps, &n.dv_f_mps2, twip_clampf(v_d_mps, -n.cfg.v_d_max_mps, n.cfg.v_d_max_mps),
            est->v_mps, n.cfg.v_filter_hz, n.cfg.dt_s, first);
  if (aw_hold(&n.v_f_mps, &n.dv_f_mps2, v_f_old, est->v_mps, aw && n.sat_v_prev != 0)) {
    n.n_aw_hold_v++;
  }
  return finish_step(&n, est, v_d_mps, w_d_radps, 0.0f, 0.0f, 0.0f, ctx, out);
}
