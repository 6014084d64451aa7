#include "twip/attitude.h"
#include "common_priv.h"

#include <math.h>

const twip_attitude_cfg_t twip_attitude_cfg_default = {
  .dt_s = 0.005f,
  .tau_s = 0.4f,
  .accel_gate = 0.15f,
  .mount_height_m = 0.1f,
  .g_mps2 = 9.80665f,
  .trim_y_rad = 0.0f,
  .bias_tau_s = 0.0f,
};

static const float k_max_bias_radps = 1.0f;
static const float k_ref_deadband = 0.005f;   /* twip_attitude_set_accel_ref */
static const float k_max_fwd_accel_mps2 = 100.0f;
static const float k_max_trim_rad = 0.1745f;   /* 10 deg, as ArduPilot's AHRS_TRIM_Y */
static const float k_max_bias_est_radps = 0.05f; /* the online pitch-rate bias estimate's clamp */

static bool in_range(float x, float lo, float hi)
{
  return twip_finite(x) && x >= lo && x <= hi;
}

static twip_status_t check_cfg(const twip_attitude_cfg_t *cfg)
{
  const float v[7] = {cfg->dt_s, cfg->tau_s, cfg->accel_gate, cfg->mount_height_m, cfg->g_mps2,
                      cfg->trim_y_rad, cfg->bias_tau_s};
  for (int i = 0; i < 7; ++i) {
    if (!twip_finite(v[i])) {
      return TWIP_ERR_NAN;
    }
  }
  if (!in_range(cfg->dt_s, 1e-3f, 1e-2f) || !in_range(cfg->tau_s, 0.01f, 10.0f) ||
      !(cfg->accel_gate > 0.0f && cfg->accel_gate <= 1.0f) ||
      !in_range(cfg->mount_height_m, -1.0f, 1.0f) || !in_range(cfg->g_mps2, 9.0f, 10.5f) ||
      !in_range(cfg->trim_y_rad, -k_max_trim_rad, k_max_trim_rad) ||
      !(cfg->bias_tau_s == 0.0f || in_range(cfg->bias_tau_s, 1.0f, 1000.0f))) {
    return TWIP_ERR_RANGE;
  }
  return TWIP_OK;
}

static void set_trim(twip_attitude_t *ctx, float trim_rad)
{
  ctx->cfg.trim_y_rad = trim_rad;
  ctx->trim_cos = cosf(trim_rad);
  ctx->trim_sin = sinf(trim_rad);
}

static void clear_estimate(twip_attitude_t *ctx)
{
  ctx->theta_rad = 0.0f;
  ctx->theta_rate_radps = 0.0f;
  ctx->theta_accel_radps2 = 0.0f;
  ctx->yaw_rate_radps = 0.0f;
  ctx->theta_acc_rad = 0.0f;
  ctx->rate_bias_radps = 0.0f;
  ctx->initialised = false;
  ctx->accel_used = false;
  ctx->n_updates = 0u;
  ctx->n_gated = 0u;
}

twip_status_t twip_attitude_init(twip_attitude_t *ctx, const twip_attitude_cfg_t *cfg)
{
  if (ctx == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  twip_status_t st = check_cfg(cfg);
  if (st != TWIP_OK) {
    return st;
  }
  ctx->cfg = *cfg;
  ctx->k = cfg->tau_s / (cfg->tau_s + cfg->dt_s);
  for (int i = 0; i < 3; ++i) {
    ctx->gyro_bias_radps[i] = 0.0f;
  }
  ctx->accel_ref_mps2 = cfg->g_mps2;
  set_trim(ctx, cfg->trim_y_rad);
  for (int i = 0; i < 3; ++i) {
    ctx->accel_body_mps2[i] = 0.0f;
  }
  clear_estimate(ctx);
  return TWIP_OK;
}

/* Accelerometer tilt after removing the mount point's own acceleration. */
static float accel_tilt(const float f[3], float theta, float a_fwd, float h, float theta_rate,
                        float theta_ddot, float *norm_out)
{
  float c = cosf(theta);
  float s = sinf(theta);
  float fx = f[0] - a_fwd * c - h * theta_ddot;
  float fy = f[1];
  float fz = f[2] - a_fwd * s + h * theta_rate * theta_rate;
  *norm_out = sqrtf(fx * fx + fy * fy + fz * fz);
  return atan2f(-fx, fz);
}

twip_status_t twip_attitude_update(twip_attitude_t *ctx, const twip_imu_sample_t *s,
                                   float fwd_accel_mps2)
{
  return twip_attitude_update_n(ctx, s, fwd_accel_mps2, 1u);
}

twip_status_t twip_attitude_update_n(twip_attitude_t *ctx, const twip_imu_sample_t *s,
                                     float fwd_accel_mps2, uint32_t n_ticks)
{
  if (ctx == NULL || s == NULL) {
    return TWIP_ERR_NULL;
  }
  if (n_ticks < 1u || n_ticks > 1000u) {
    return TWIP_ERR_RANGE;
  }
  if (!(ctx->k > 0.0f && ctx->k < 1.0f)) {
    return TWIP_ERR_STATE;
  }
  for (int i = 0; i < 3; ++i) {
    if (!twip_finite(s->accel_mps2[i]) || !twip_finite(s->gyro_radps[i])) {
      return TWIP_ERR_NAN;
    }
  }
  if (!twip_finite(fwd_accel_mps2)) {
    return TWIP_ERR_NAN;
  }
  if (fabsf(fwd_accel_mps2) > k_max_fwd_accel_mps2) {
    return TWIP_ERR_RANGE;
  }

  /* the real time since the last sample: n_ticks periods (1: the fixed gain) */
  const float dt = ctx->cfg.dt_s * (float)n_ticks;
  const float k = (n_ticks == 1u) ? ctx->k : ctx->cfg.tau_s / (ctx->cfg.tau_s + dt);
  const float h = ctx->cfg.mount_height_m;
  float gyro[3];
  float acc[3];
  for (int i = 0; i < 3; ++i) {
    gyro[i] = s->gyro_radps[i] - ctx->gyro_bias_radps[i];
    acc[i] = s->accel_mps2[i];
  }
  if (ctx->cfg.trim_y_rad != 0.0f) {
    /* the level trim: sensor axes -> body axes, a rotation by -trim about y
     * (the sensor reads the tilt theta + trim; trim 0 leaves the sample as is) */
    const float c = ctx->trim_cos;
    const float sn = ctx->trim_sin;
    const float ax = acc[0];
    const float gx = gyro[0];
    acc[0] = ax * c + acc[2] * sn;
    acc[2] = acc[2] * c - ax * sn;
    gyro[0] = gx * c + gyro[2] * sn;
    gyro[2] = gyro[2] * c - gx * sn;
  }
  const float rate = gyro[1] - ctx->rate_bias_radps;
  float norm = 0.0f;
  float theta;
  float theta_acc;
  float theta_ddot;
  bool used;

  if (!ctx->initialised) {
    theta_ddot = 0.0f;
    theta = 0.0f;
    theta_acc = 0.0f;
    for (int pass = 0; pass < 3; ++pass) {
      theta_acc = accel_tilt(acc, theta, fwd_accel_mps2, h, rate, theta_ddot, &norm);
      theta = theta_acc;
    }
    used = true;
  } else {
    theta_ddot = (rate - ctx->theta_rate_radps) / dt;
    float theta_pred = ctx->theta_rad + 0.5f * (ctx->theta_rate_radps + rate) * dt; /* trapezoid */
    theta_acc = accel_tilt(acc, theta_pred, fwd_accel_mps2, h, rate, theta_ddot, &norm);
    used = fabsf(norm / ctx->accel_ref_mps2 - 1.0f) < ctx->cfg.accel_gate;
    if (used) {
      float innov = twip_wrap_pi(theta_acc - theta_pred);
      theta = theta_pred + (1.0f - k) * innov;
      if (ctx->cfg.bias_tau_s > 0.0f) {
        /* the integral path (ATT_BIAS_TAU): what the gyro's pitch rate keeps
         * adding that the accelerometer keeps taking back is a rate bias */
        float b = ctx->rate_bias_radps - (1.0f - k) * innov / ctx->cfg.bias_tau_s;
        b = (b > k_max_bias_est_radps) ? k_max_bias_est_radps : b;
        ctx->rate_bias_radps = (b < -k_max_bias_est_radps) ? -k_max_bias_est_radps : b;
      }
    } else {
      theta = theta_pred;
    }
  }
  theta = twip_wrap_pi(theta);

  ctx->theta_rad = theta;
  ctx->theta_rate_radps = rate;
  ctx->theta_accel_radps2 = theta_ddot;
  ctx->theta_acc_rad = theta_acc;
  for (int i = 0; i < 3; ++i) {
    ctx->accel_body_mps2[i] = acc[i];
  }
  ctx->yaw_rate_radps = gyro[2] * cosf(theta) - gyro[0] * sinf(theta);
  ctx->accel_used = used;
  ctx->initialised = true;
  ctx->n_updates += 1u;
  if (!used) {
    ctx->n_gated += 1u;
  }
  return TWIP_OK;
}

twip_status_t twip_attitude_set_accel_ref(twip_attitude_t *ctx, float ref_mps2)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_finite(ref_mps2)) {
    return TWIP_ERR_NAN;
  }
  if (!(ref_mps2 >= 0.5f * ctx->cfg.g_mps2 && ref_mps2 <= 1.5f * ctx->cfg.g_mps2)) {
    return TWIP_ERR_RANGE;
  }
  /* within local gravity's own spread of ATT_G (9.78 .. 9.83 m/s^2 over the
   * Earth, +-0.3 %; 0.5 % kept) the reading is gravity, not an error: keep g */
  ctx->accel_ref_mps2 = fabsf(ref_mps2 / ctx->cfg.g_mps2 - 1.0f) > k_ref_deadband
      ? ref_mps2 : ctx->cfg.g_mps2;
  return TWIP_OK;
}

twip_status_t twip_attitude_set_gyro_bias(twip_attitude_t *ctx, const float bias_radps[3])
{
  if (ctx == NULL || bias_radps == NULL) {
    return TWIP_ERR_NULL;
  }
  for (int i = 0; i < 3; ++i) {
    if (!twip_finite(bias_radps[i])) {
      return TWIP_ERR_NAN;
    }
  }
  for (int i = 0; i < 3; ++i) {
    if (fabsf(bias_radps[i]) > k_max_bias_radps) {
      return TWIP_ERR_RANGE;
    }
  }
  for (int i = 0; i < 3; ++i) {
    ctx->gyro_bias_radps[i] = bias_radps[i];
  }
  return TWIP_OK;
}

twip_status_t twip_attitude_set_trim(twip_attitude_t *ctx, float trim_y_rad)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_finite(trim_y_rad)) {
    return TWIP_ERR_NAN;
  }
  if (!(fabsf(trim_y_rad) <= k_max_trim_rad)) {
    return TWIP_ERR_RANGE;
  }
  set_trim(ctx, trim_y_rad);
  return TWIP_OK;
}

twip_status_t twip_attitude_level_trim(const float accel_mean_mps2[3], float stand_tilt_rad,
                                       float *trim_y_rad)
{
  if (accel_mean_mps2 == NULL || trim_y_rad == NULL) {
    return TWIP_ERR_NULL;
  }
  for (int i = 0; i < 3; ++i) {
    if (!twip_finite(accel_mean_mps2[i])) {
      return TWIP_ERR_NAN;
    }
  }
  if (!twip_finite(stand_tilt_rad)) {
    return TWIP_ERR_NAN;
  }
  if (!(accel_mean_mps2[2] > 0.0f)) {
    return TWIP_ERR_RANGE;      /* upside down, or no gravity: no level reading */
  }
  const float trim = twip_wrap_pi(atan2f(-accel_mean_mps2[0], accel_mean_mps2[2]) - stand_tilt_rad);
  if (!(fabsf(trim) <= k_max_trim_rad)) {
    return TWIP_ERR_RANGE;
  }
  *trim_y_rad = trim;
  return TWIP_OK;
}

twip_status_t twip_attitude_reset(twip_attitude_t *ctx)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  clear_estimate(ctx);
  return TWIP_OK;
}

float twip_attitude_theta_rad(const twip_attitude_t *ctx)
{
  return (ctx == NULL) ? 0.0f : ctx->theta_rad;
}

float twip_attitude_theta_rate_radps(const twip_attitude_t *ctx)
{
  return (ctx == NULL) ? 0.0f : ctx->theta_rate_radps;
}

float twip_attitude_yaw_rate_radps(const twip_attitude_t *ctx)
{
  return (ctx == NULL) ? 0.0f : ctx->yaw_rate_radps;
}

uint32_t twip_attitude_n_gated(const twip_attitude_t *ctx)
{
  return (ctx == NULL) ? 0u : ctx->n_gated;
}
