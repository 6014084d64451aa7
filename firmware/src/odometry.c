#include "twip/odometry.h"
#include "common_priv.h"

#include <math.h>

const twip_odometry_cfg_t twip_odometry_cfg_default = {
  .counts_per_rev = 1560u,
  .wheel_radius_m = 0.04f,
  .half_track_m = 0.17f,
  .dt_s = 0.005f,
  .sign_left = 1,
  .sign_right = 1,
  .max_wheel_speed_radps = 60.0f,
  .vel_bandwidth_hz = 10.0f,
  .vel_damping = 0.8f,
  .accel_tau_s = 0.05f,
};

static const float k_two_pi = 6.28318530717959f;
static const float k_max_theta_rad = 6.28318530717959f;
static const float k_max_theta_rate_radps = 200.0f;
static const float k_max_pos_m = 1e5f;
static const float k_max_heading_rad = 100.0f;

static bool in_range(float x, float lo, float hi)
{
  return x >= lo && x <= hi;
}

static twip_status_t check_cfg(const twip_odometry_cfg_t *c)
{
  const float f[7] = {c->wheel_radius_m, c->half_track_m, c->dt_s, c->max_wheel_speed_radps,
                      c->vel_bandwidth_hz, c->vel_damping, c->accel_tau_s};
  for (int i = 0; i < 7; ++i) {
    if (!twip_finite(f[i])) {
      return TWIP_ERR_NAN;
    }
  }
  if ((c->sign_left != 1 && c->sign_left != -1) || (c->sign_right != 1 && c->sign_right != -1)) {
    return TWIP_ERR_INVALID;
  }
  if (c->counts_per_rev < 1u || c->counts_per_rev > 65535u || !in_range(c->wheel_radius_m, 0.005f, 1.0f) ||
      !in_range(c->half_track_m, 0.01f, 5.0f) || !in_range(c->dt_s, 1e-4f, 0.1f) ||
      !in_range(c->vel_damping, 0.3f, 3.0f) || !in_range(c->accel_tau_s, 0.0f, 1.0f) ||
      !in_range(c->vel_bandwidth_hz, 0.5f, 0.15f / c->dt_s) || !(c->max_wheel_speed_radps > 0.0f)) {
    return TWIP_ERR_RANGE;
  }
  /* The allowance after the longest glitch run must stay inside int16. */
  float max_counts = c->max_wheel_speed_radps * c->dt_s * (float)c->counts_per_rev / k_two_pi;
  if (max_counts * (float)TWIP_ODOMETRY_GLITCH_RELATCH >= 32767.0f || max_counts < 1.0f) {
    return TWIP_ERR_RANGE;
  }
  return TWIP_OK;
}

twip_status_t twip_odometry_init(twip_odometry_t *ctx, const twip_odometry_cfg_t *cfg)
{
  if (ctx == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  twip_status_t st = check_cfg(cfg);
  if (st != TWIP_OK) {
    return st;
  }
  ctx->cfg = *cfg;
  ctx->rad_per_count = k_two_pi / (float)cfg->counts_per_rev;
  ctx->max_counts_per_tick = cfg->max_wheel_speed_radps * cfg->dt_s / ctx->rad_per_count;

  /* Map the continuous poles of s^2 + 2 zeta wn s + wn^2 through z = e^(sT). */
  float wn_t = k_two_pi * cfg->vel_bandwidth_hz * cfg->dt_s;
  float zeta = cfg->vel_damping;
  float a = zeta * wn_t;
  float c;
  if (zeta < 1.0f) {
    c = expf(-a) * cosf(wn_t * sqrtf(1.0f - zeta * zeta));
  } else {
    c = expf(-a) * coshf(wn_t * sqrtf(zeta * zeta - 1.0f));
  }
  ctx->loop_alpha = 1.0f - expf(-2.0f * a);
  ctx->loop_beta = 2.0f - ctx->loop_alpha - 2.0f * c;

  ctx->latched = false;
  for (int w = 0; w < 2; ++w) {
    ctx->last_cnt[w] = 0u;
    ctx->glitch_run[w] = 0u;
    ctx->counts[w] = 0;
    ctx->loop_err_counts[w] = 0.0f;
    ctx->wheel_rate_cps[w] = 0.0f;
  }
  ctx->theta_prev_rad = 0.0f;
  ctx->theta_rate_radps = 0.0f;
  ctx->v_mps = 0.0f;
  ctx->w_radps = 0.0f;
  ctx->dv_mps2 = 0.0f;
  ctx->x_m = 0.0f;
  ctx->y_m = 0.0f;
  ctx->delta_rad = 0.0f;
  ctx->x_comp_m = 0.0f;
  ctx->y_comp_m = 0.0f;
  ctx->glitch_count = 0u;
  ctx->n_updates = 0u;
  return TWIP_OK;
}

/* Kahan summation step: *sum += inc with running compensation *comp. */
static void kahan_add(float *sum, float *comp, float inc)
{
  float y = inc - *comp;
  float t = *sum + y;
  *comp = (t - *sum) - y;
  *sum = t;
}

twip_status_t twip_odometry_update(twip_odometry_t *ctx, uint16_t cnt_left, uint16_t cnt_right,
                                   float theta_rad, float theta_rate_radps)
{
  return twip_odometry_update_n(ctx, cnt_left, cnt_right, theta_rad, theta_rate_radps, 1u);
}

twip_status_t twip_odometry_update_n(twip_odometry_t *ctx, uint16_t cnt_left, uint16_t cnt_right,
                                     float theta_rad, float theta_rate_radps, uint32_t n_ticks)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  if (n_ticks < 1u || n_ticks > 1000u) {
    return TWIP_ERR_RANGE;
  }
  if (!(ctx->rad_per_count > 0.0f) || !(ctx->max_counts_per_tick > 0.0f)) {
    return TWIP_ERR_STATE;
  }
  if (!twip_finite(theta_rad) || !twip_finite(theta_rate_radps)) {
    return TWIP_ERR_NAN;
  }
  if (fabsf(theta_rad) > k_max_theta_rad || fabsf(theta_rate_radps) > k_max_theta_rate_radps) {
    return TWIP_ERR_RANGE;
  }
  const uint16_t cnt[2] = {cnt_left, cnt_right};
  ctx->n_updates += 1u;
  if (!ctx->latched) {
    ctx->last_cnt[0] = cnt_left;
    ctx->last_cnt[1] = cnt_right;
    ctx->theta_prev_rad = theta_rad;
    ctx->theta_rate_radps = theta_rate_radps;
    ctx->latched = true;
    return TWIP_OK;
  }

  const float dt = ctx->cfg.dt_s * (float)n_ticks; /* the real elapsed time (tick.h) */
  const float r = ctx->cfg.wheel_radius_m;
  const float q = ctx->rad_per_count;
  const int8_t sign[2] = {ctx->cfg.sign_left, ctx->cfg.sign_right};
  int32_t accepted[2] = {0, 0};
  const float theta_rate_cps = 0.5f * (ctx->theta_rate_radps + theta_rate_radps) / q;

  for (int w = 0; w < 2; ++w) {
    uint16_t du = (uint16_t)(cnt[w] - ctx->last_cnt[w]);
    int32_t raw = (du >= 32768u) ? (int32_t)du - 65536 : (int32_t)du; /* int16 difference */
    int32_t d = (int32_t)sign[w] * raw;
    float allowance = ctx->max_counts_per_tick * (float)(ctx->glitch_run[w] + 1u) * (float)n_ticks;
    /* tracking loop: predict. The loop's rate is the ABSOLUTE wheel rate; the
     * relative angle the encoder sees moves by (rate - theta_rate) dt, with the
     * gyro's tilt rate integrated by the trapezoid rule. */
    ctx->loop_err_counts[w] += (ctx->wheel_rate_cps[w] - theta_rate_cps) * dt;
    if ((float)(d < 0 ? -d : d) > allowance) {
      ctx->glitch_count += 1u;
      ctx->glitch_run[w] = (uint8_t)(ctx->glitch_run[w] + 1u);
      if (ctx->glitch_run[w] >= (uint8_t)TWIP_ODOMETRY_GLITCH_RELATCH) {
        ctx->last_cnt[w] = cnt[w];
        ctx->glitch_run[w] = 0u;
        ctx->loop_err_counts[w] = 0.0f;
      }
      continue; /* velocity held, accumulators untouched */
    }
    ctx->glitch_run[w] = 0u;
    ctx->last_cnt[w] = cnt[w];
    accepted[w] = d;
    ctx->counts[w] = (int32_t)((uint32_t)ctx->counts[w] + (uint32_t)d);
    /* tracking loop: correct (residual = measured - predicted) */
    float e = ctx->loop_err_counts[w] - (float)d;
    float resid = -e;
    ctx->loop_err_counts[w] = e + ctx->loop_alpha * resid;
    ctx->wheel_rate_cps[w] += (ctx->loop_beta / dt) * resid;
  }

  /* rates and speeds */
  float rate_l = ctx->wheel_rate_cps[0] * q;
  float rate_r = ctx->wheel_rate_cps[1] * q;
  float v = 0.5f * r * (rate_l + rate_r);
  float w_yaw = r * (rate_r - rate_l) / (2.0f * ctx->cfg.half_track_m);
  float dv_raw = (v - ctx->v_mps) / dt;
  float g = dt / (ctx->cfg.accel_tau_s + dt);
  ctx->dv_mps2 += g * (dv_raw - ctx->dv_mps2);
  ctx->v_mps = v;
  ctx->w_radps = w_yaw;

  /* pose from the exact increments */
  float dtheta = twip_wrap_pi(theta_rad - ctx->theta_prev_rad);
  float dphi_l = (float)accepted[0] * q + dtheta;
  float dphi_r = (float)accepted[1] * q + dtheta;
  float ds = 0.5f * r * (dphi_l + dphi_r);
  float dd = r * (dphi_r - dphi_l) / (2.0f * ctx->cfg.half_track_m);
  float mid = ctx->delta_rad + 0.5f * dd;
  kahan_add(&ctx->x_m, &ctx->x_comp_m, ds * cosf(mid));
  kahan_add(&ctx->y_m, &ctx->y_comp_m, ds * sinf(mid));
  ctx->delta_rad = twip_wrap_pi(ctx->delta_rad + dd);

  ctx->theta_prev_rad = theta_rad;
  ctx->theta_rate_radps = theta_rate_radps;
  return TWIP_OK;
}

twip_status_t twip_odometry_set_pose(twip_odometry_t *ctx, float x_m, float y_m, float delta_rad)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_finite(x_m) || !twip_finite(y_m) || !twip_finite(delta_rad)) {
    return TWIP_ERR_NAN;
  }
  if (fabsf(x_m) > k_max_pos_m || fabsf(y_m) > k_max_pos_m || fabsf(delta_rad) > k_max_heading_rad) {
    return TWIP_ERR_RANGE;
  }
  ctx->x_m = x_m;
  ctx->y_m = y_m;
  ctx->x_comp_m = 0.0f;
  ctx->y_comp_m = 0.0f;
  ctx->delta_rad = twip_wrap_pi(delta_rad);
  return TWIP_OK;
}

float twip_odometry_v_mps(const twip_odometry_t *ctx)
{
  return (ctx == NULL) ? 0.0f : ctx->v_mps;
}

float twip_odometry_w_radps(const twip_odometry_t *ctx)
{
  return (ctx == NULL) ? 0.0f : ctx->w_radps;
}

float twip_odometry_dv_mps2(const twip_odometry_t *ctx)
{
  return (ctx == NULL) ? 0.0f : ctx->dv_mps2;
}

uint32_t twip_odometry_glitch_count(const twip_odometry_t *ctx)
{
  return (ctx == NULL) ? 0u : ctx->glitch_count;
}

twip_status_t twip_odometry_get_pose(const twip_odometry_t *ctx, float *x_m, float *y_m,
                                     float *delta_rad)
{
  if (ctx == NULL || x_m == NULL || y_m == NULL || delta_rad == NULL) {
    return TWIP_ERR_NULL;
  }
  *x_m = ctx->x_m;
  *y_m = ctx->y_m;
  *delta_rad = ctx->delta_rad;
  return TWIP_OK;
}

twip_status_t twip_odometry_get_wheel_angles(const twip_odometry_t *ctx, float *left_rad,
                                             float *right_rad)
{
  if (ctx == NULL || left_rad == NULL || right_rad == NULL) {
    return TWIP_ERR_NULL;
  }
  *left_rad = (float)ctx->counts[0] * ctx->rad_per_count + ctx->theta_prev_rad;
  *right_rad = (float)ctx->counts[1] * ctx->rad_per_count + ctx->theta_prev_rad;
  return TWIP_OK;
}

twip_status_t twip_odometry_get_wheel_rates(const twip_odometry_t *ctx, float *left_radps,
                                            float *right_radps)
{
  if (ctx == NULL || left_radps == NULL || right_radps == NULL) {
    return TWIP_ERR_NULL;
  }
  *left_radps = ctx->wheel_rate_cps[0] * ctx->rad_per_count;
  *right_radps = ctx->wheel_rate_cps[1] * ctx->rad_per_count;
  return TWIP_OK;
}

twip_status_t twip_odometry_get_counts(const twip_odometry_t *ctx, int32_t *left, int32_t *right)
{
  if (ctx == NULL || left == NULL || right == NULL) {
    return TWIP_ERR_NULL;
  }
  *left = ctx->counts[0];
  *right = ctx->counts[1];
  return TWIP_OK;
}
