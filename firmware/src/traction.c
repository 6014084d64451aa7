/* Traction control (traction.h). */
#include "twip/traction.h"
#include "common_priv.h"

#include <math.h>

const twip_traction_cfg_t twip_traction_cfg_default = {
  .enable = 0u,
  .slip_on_mps = 0.5f,
  .slip_off_mps = 0.15f,
  .gain_min = 0.6f,
  .t_down_s = 0.04f,
  .t_up_s = 0.05f,
  .tau_s = 0.05f,
  .wheel_radius_m = 0.04f,
  .half_track_m = 0.17f,
  .mount_height_m = 0.1f,
  .dt_s = 0.005f,
};

twip_status_t twip_traction_init(twip_traction_t *ctx, const twip_traction_cfg_t *cfg)
{
  if (ctx == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  const float v[9] = {cfg->slip_on_mps, cfg->slip_off_mps, cfg->gain_min, cfg->t_down_s,
                      cfg->t_up_s, cfg->tau_s, cfg->wheel_radius_m, cfg->half_track_m, cfg->dt_s};
  for (int i = 0; i < 9; i++) {
    if (!twip_finite(v[i])) {
      return TWIP_ERR_NAN;
    }
  }
  if (cfg->enable > 1u || !(cfg->slip_on_mps > 0.0f) || !(cfg->slip_off_mps > 0.0f) ||
      !(cfg->slip_off_mps < cfg->slip_on_mps) || !(cfg->gain_min >= 0.0f && cfg->gain_min < 1.0f) ||
      !(cfg->t_down_s >= cfg->dt_s) || !(cfg->t_up_s >= cfg->dt_s) || !(cfg->tau_s >= cfg->dt_s) ||
      !(cfg->wheel_radius_m > 0.0f) || !(cfg->half_track_m > 0.0f) || !(cfg->dt_s > 0.0f) ||
      !twip_finite(cfg->mount_height_m)) {
    return TWIP_ERR_RANGE;
  }
  ctx->cfg = *cfg;
  ctx->n_events = 0u;
  ctx->n_slip_ticks = 0u;
  twip_traction_reset(ctx);
  return TWIP_OK;
}

void twip_traction_reset(twip_traction_t *ctx)
{
  if (ctx == NULL) {
    return;
  }
  ctx->active = false;
  ctx->v_g_mps = 0.0f;
  ctx->slip_time_s = 0.0f;
  for (int i = 0; i < 2; i++) {
    ctx->slip_mps[i] = 0.0f;
    ctx->gain[i] = 1.0f;
    ctx->slipping[i] = 0u;
  }
}

int twip_traction_update(twip_traction_t *ctx, const float accel_mps2[3], float theta_rad,
                         float theta_rate_radps, float theta_ddot_radps2, float yaw_rate_radps,
                         const float wheel_radps[2], float loop_alpha, float loop_beta,
                         float tau_nm[2])
{
  if (ctx == NULL || accel_mps2 == NULL || wheel_radps == NULL || tau_nm == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!twip_finite(loop_alpha) || !twip_finite(loop_beta)) {
    return TWIP_ERR_NAN;
  }
  const float in[8] = {accel_mps2[0], accel_mps2[2], theta_rad, theta_rate_radps,
                       theta_ddot_radps2, yaw_rate_radps, wheel_radps[0], wheel_radps[1]};
  for (int i = 0; i < 8; i++) {
    if (!twip_finite(in[i])) {
      return TWIP_ERR_NAN;
    }
  }
  const twip_traction_cfg_t *c = &ctx->cfg;
  if (c->enable == 0u) {
    return 0;
  }
  const float dt = c->dt_s;
  const float r = c->wheel_radius_m;
  const float v_enc = 0.5f * r * (wheel_radps[0] + wheel_radps[1]);
  if (!ctx->active) {
    ctx->v_g_mps = v_enc;
    ctx->loop_err_rad[0] = ctx->loop_err_rad[1] = 0.0f;
    ctx->loop_rate_radps[0] = wheel_radps[0];
    ctx->loop_rate_radps[1] = wheel_radps[1];
    ctx->active = true;
  }
  /* the axle's horizontal acceleration from the IMU (traction.h) */
  const float cs = cosf(theta_rad);
  const float sn = sinf(theta_rad);
  const float a = accel_mps2[0] * cs + accel_mps2[2] * sn -
                  c->mount_height_m * (theta_ddot_radps2 * cs - theta_rate_radps * theta_rate_radps * sn);
  ctx->v_g_mps += a * dt;
  const bool any = ctx->slipping[0] != 0u || ctx->slipping[1] != 0u;
  const bool both = ctx->slipping[0] != 0u && ctx->slipping[1] != 0u;
  ctx->slip_time_s = both ? ctx->slip_time_s + dt : 0.0f;
  if (!any) {
    ctx->v_g_mps += (dt / c->tau_s) * (v_enc - ctx->v_g_mps);
  } else if (!both) {
    /* one wheel slips: the other one's rim speed is the ground's (-+ D yaw) */
    const int j = ctx->slipping[0] != 0u ? 1 : 0;
    const float side = (j == 0) ? -1.0f : 1.0f;
    const float v_ref = r * wheel_radps[j] - side * c->half_track_m * yaw_rate_radps;
    ctx->v_g_mps += (dt / c->tau_s) * (v_ref - ctx->v_g_mps);
  } else if (ctx->slip_time_s > TWIP_TC_MAX_SLIP_S) {
    ctx->v_g_mps = v_enc;
    ctx->slip_time_s = 0.0f;
  }
  const float down = dt * (1.0f - c->gain_min) / c->t_down_s;
  const float up = dt * (1.0f - c->gain_min) / c->t_up_s;
  int slip_now = 0;
  for (int i = 0; i < 2; i++) {
    const float side = (i == 0) ? -1.0f : 1.0f;
    /* the wheel's rotation the IMU predicts, through the odometry's tracking
     * loop (the same alpha, beta): its lag is the encoders' rate's */
    const float dpsi = (ctx->v_g_mps + side * c->half_track_m * yaw_rate_radps) / r * dt;
    const float le = ctx->loop_err_rad[i] + ctx->loop_rate_radps[i] * dt - dpsi;
    ctx->loop_err_rad[i] = le - loop_alpha * le;
    ctx->loop_rate_radps[i] -= (loop_beta / dt) * le;
    const float e = r * (wheel_radps[i] - ctx->loop_rate_radps[i]);
    ctx->slip_mps[i] = e;
    if (ctx->slipping[i] == 0u && fabsf(e) > c->slip_on_mps) {
      ctx->slipping[i] = 1u;
      ctx->n_events++;
    } else if (ctx->slipping[i] != 0u && fabsf(e) < c->slip_off_mps) {
      ctx->slipping[i] = 0u;
    }
    if (ctx->slipping[i] != 0u) {
      slip_now = 1;
      const float g = ctx->gain[i] - down;
      ctx->gain[i] = g < c->gain_min ? c->gain_min : g;
    } else if (ctx->gain[i] < 1.0f) {
      const float g = ctx->gain[i] + up;
      ctx->gain[i] = g > 1.0f ? 1.0f : g;
    }
    if (ctx->gain[i] < 1.0f) {
      tau_nm[i] *= ctx->gain[i];
    }
  }
  if (slip_now != 0) {
    ctx->n_slip_ticks++;
  }
  return slip_now;
}
