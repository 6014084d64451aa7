#include "twip/estimator.h"

#include <math.h>

const twip_estimator_cfg_t twip_estimator_cfg_default = {
  .dt_s = 0.005f,
  .uwb_gain = 0.3f,
  .uwb_gate_m = 0.5f,
  .uwb_reacquire_n = 20u,
  .tag_height_m = 0.15f,
};

static twip_status_t check_cfg(const twip_estimator_cfg_t *c)
{
  if (!twip_isfinite(c->dt_s) || !twip_isfinite(c->uwb_gain) || !twip_isfinite(c->uwb_gate_m) ||
      !twip_isfinite(c->tag_height_m)) {
    return TWIP_ERR_NAN;
  }
  if (c->dt_s < 1e-3f || c->dt_s > 1e-2f || c->uwb_gain <= 0.0f || c->uwb_gain > 1.0f ||
      c->uwb_gate_m <= 0.0f || c->uwb_reacquire_n < 1u || c->tag_height_m < 0.0f ||
      c->tag_height_m > 2.0f) {
    return TWIP_ERR_RANGE;
  }
  return TWIP_OK;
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
  return TWIP_OK;
}

twip_status_t twip_estimator_set_heading(twip_estimator_t *est, float delta_rad)
{
  if (est == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_isfinite(delta_rad)) {
    return TWIP_ERR_NAN;
  }
  est->s.delta_rad = twip_wrap_pi(delta_rad);
  return TWIP_OK;
}

twip_status_t twip_estimator_set_position(twip_estimator_t *est, float x_m, float y_m)
{
  if (est == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_isfinite(x_m) || !twip_isfinite(y_m)) {
    return TWIP_ERR_NAN;
  }
  est->s.x_m = x_m;
  est->s.y_m = y_m;
  est->pos_valid = false;
  return TWIP_OK;
}

twip_status_t twip_estimator_predict(twip_estimator_t *est, float theta_rad,
                                     float theta_rate_radps, float v_mps, float w_radps)
{
  if (est == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_isfinite(theta_rad) || !twip_isfinite(theta_rate_radps) || !twip_isfinite(v_mps) ||
      !twip_isfinite(w_radps)) {
    return TWIP_ERR_NAN;
  }
  const float dt = est->cfg.dt_s;
  const float d_mid = est->s.delta_rad + 0.5f * w_radps * dt;
  est->s.x_m += v_mps * cosf(d_mid) * dt;
  est->s.y_m += v_mps * sinf(d_mid) * dt;
  est->s.delta_rad = twip_wrap_pi(est->s.delta_rad + w_radps * dt);
  est->s.v_mps = v_mps;
  est->s.w_radps = w_radps;
  est->s.theta_rad = theta_rad;
  est->s.theta_rate_radps = theta_rate_radps;
  return TWIP_OK;
}

twip_status_t twip_estimator_uwb_fix(twip_estimator_t *est, float tag_x_m, float tag_y_m)
{
  if (est == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_isfinite(tag_x_m) || !twip_isfinite(tag_y_m)) {
    return TWIP_ERR_NAN;
  }
  /* lever arm: the tag leans forward with the body */
  const float arm = est->cfg.tag_height_m * sinf(est->s.theta_rad);
  const float mx = tag_x_m - arm * cosf(est->s.delta_rad);
  const float my = tag_y_m - arm * sinf(est->s.delta_rad);
  const float ix = mx - est->s.x_m;
  const float iy = my - est->s.y_m;
  const float innov = sqrtf(ix * ix + iy * iy);
  est->last_innovation_m = innov;
  if (!est->pos_valid || est->n_consecutive_rejected >= est->cfg.uwb_reacquire_n) {
    est->s.x_m = mx;
    est->s.y_m = my;
    est->pos_valid = true;
    est->n_consecutive_rejected = 0u;
    est->n_fix_accepted++;
    return TWIP_OK;
  }
  if (innov > est->cfg.uwb_gate_m) {
    est->n_fix_rejected++;
    est->n_consecutive_rejected++;
    return TWIP_ERR_RANGE;
  }
  est->s.x_m += est->cfg.uwb_gain * ix;
  est->s.y_m += est->cfg.uwb_gain * iy;
  est->n_consecutive_rejected = 0u;
  est->n_fix_accepted++;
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
