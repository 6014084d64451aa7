/**
 * @file recovery.c
 * @brief Push recovery's detection and phases (recovery.h).
 */
#include "twip/recovery.h"
#include "common_priv.h"

#include <math.h>

/* Defaults: docs/firmware.md, "Push recovery" (the unpushed populations never
 * reach them after the release transient; a 1 N s push at the CoM already sets
 * the body pitching at about 3 rad/s). */
const twip_recovery_cfg_t twip_recovery_cfg_default = {
  .tilt_on_rad = 0.35f,
  .rate_on_radps = 2.5f,
  .tilt_off_rad = 0.08f,
  .rate_off_radps = 1.0f,
  .catch_max_s = 1.5f,
  .tau_max_nm = 1.25f,
  .rejoin_max_s = 3.0f,
  .enable = 0u,
  .speed_loop = 0u,
};

static bool pos_finite(float x)
{
  return twip_finite(x) && x > 0.0f;
}

static uint32_t ticks_of(float t_s, float dt_s)
{
  return (uint32_t)(t_s / dt_s + 0.5f);
}

twip_status_t twip_recovery_init(twip_recovery_t *ctx, const twip_recovery_cfg_t *cfg,
                                 float dt_s)
{
  if (ctx == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  if (cfg->enable > 1u || cfg->speed_loop > 1u || !pos_finite(cfg->tilt_on_rad) || !pos_finite(cfg->rate_on_radps) ||
      !pos_finite(cfg->tilt_off_rad) || !pos_finite(cfg->rate_off_radps) ||
      cfg->tilt_off_rad >= cfg->tilt_on_rad || cfg->rate_off_radps >= cfg->rate_on_radps ||
      !pos_finite(cfg->catch_max_s) || !pos_finite(cfg->tau_max_nm) ||
      !pos_finite(cfg->rejoin_max_s) || !pos_finite(dt_s) || dt_s > 0.1f) {
    return TWIP_ERR_RANGE;
  }
  ctx->cfg = *cfg;
  ctx->catch_max_ticks = ticks_of(cfg->catch_max_s, dt_s);
  ctx->rejoin_max_ticks = ticks_of(cfg->rejoin_max_s, dt_s);
  ctx->n_events = 0u;
  ctx->n_timeouts = 0u;
  ctx->n_catch_ticks = 0u;
  ctx->dt_s = dt_s;
  twip_recovery_reset(ctx);
  return TWIP_OK;
}

void twip_recovery_reset(twip_recovery_t *ctx)
{
  if (ctx == NULL) {
    return;
  }
  ctx->phase = (uint8_t)TWIP_RCV_NORMAL;
  ctx->phase_ticks = 0u;
  ctx->shift_s = 0.0f;
  ctx->ev_shift0_s = 0.0f;
  ctx->ev_ticks = 0u;
}

static void enter(twip_recovery_t *ctx, twip_rcv_phase_t p)
{
  if (p == TWIP_RCV_CATCH) {
    ctx->n_events++;
    if (ctx->phase == (uint8_t)TWIP_RCV_NORMAL) { /* a new recovery: its shift starts here */
      ctx->ev_shift0_s = ctx->shift_s;
      ctx->ev_ticks = 0u;
    }
  }
  ctx->phase = (uint8_t)p;
  ctx->phase_ticks = 0u;
}

uint8_t twip_recovery_update(twip_recovery_t *ctx, float theta_rad, float theta_rate_radps,
                             float v_err_mps)
{
  if (ctx == NULL) {
    return (uint8_t)TWIP_RCV_NORMAL;
  }
  const twip_recovery_cfg_t *c = &ctx->cfg;
  if (c->enable == 0u) {
    twip_recovery_reset(ctx);
    return ctx->phase;
  }
  /* a NaN compares false: fabsf(NaN) <= x is false, so it is a disturbance */
  const bool calm_on = fabsf(theta_rad) <= c->tilt_on_rad && fabsf(theta_rate_radps) <= c->rate_on_radps;
  const bool calm_off = fabsf(theta_rad) < c->tilt_off_rad && fabsf(theta_rate_radps) < c->rate_off_radps;
  ctx->phase_ticks++;
  if (ctx->phase != (uint8_t)TWIP_RCV_NORMAL && ctx->ev_ticks < UINT32_MAX) {
    ctx->ev_ticks++;
  }
  switch ((twip_rcv_phase_t)ctx->phase) {
  case TWIP_RCV_NORMAL:
    if (!calm_on) {
      enter(ctx, TWIP_RCV_CATCH);
    }
    break;
  case TWIP_RCV_CATCH:
    if (calm_off) {
      enter(ctx, TWIP_RCV_REJOIN);
    } else if (ctx->phase_ticks >= ctx->catch_max_ticks) {
      ctx->n_timeouts++;
      enter(ctx, TWIP_RCV_REJOIN);
    }
    break;
  case TWIP_RCV_REJOIN:
    if (!calm_on) {
      enter(ctx, TWIP_RCV_CATCH);
    } else if (fabsf(v_err_mps) < TWIP_RCV_V_TOL_MPS) {
      enter(ctx, TWIP_RCV_NORMAL);
    } else if (ctx->phase_ticks >= ctx->rejoin_max_ticks) {
      ctx->n_timeouts++;
      enter(ctx, TWIP_RCV_NORMAL);
    }
    break;
  default:
    enter(ctx, TWIP_RCV_NORMAL);
    break;
  }
  if (ctx->phase == (uint8_t)TWIP_RCV_CATCH) {
    ctx->n_catch_ticks++;
  }
  return ctx->phase;
}

float twip_recovery_rejoin(twip_recovery_t *ctx, float dx_m, float dy_m, float delta_r_rad,
                           float v_r_mps)
{
  if (ctx == NULL || ctx->phase != (uint8_t)TWIP_RCV_REJOIN || !twip_finite(dx_m) ||
      !twip_finite(dy_m) || !twip_finite(delta_r_rad) || !twip_finite(v_r_mps) ||
      fabsf(v_r_mps) < 0.05f) {
    return 0.0f;
  }
  const float along = dx_m * cosf(delta_r_rad) + dy_m * sinf(delta_r_rad);
  const float d = twip_clampf(along / v_r_mps, -TWIP_RCV_SHIFT_MAX_S, TWIP_RCV_SHIFT_MAX_S);
  /* one recovery's shift within twice its elapsed time (recovery.h) */
  const float lim = 2.0f * (float)ctx->ev_ticks * ctx->dt_s;
  const float lo = ctx->ev_shift0_s - lim;
  const float hi = ctx->ev_shift0_s + lim;
  const float before = ctx->shift_s;
  ctx->shift_s = twip_clampf(before + d, lo, hi);
  return ctx->shift_s - before;
}

float twip_recovery_floor_shift(twip_recovery_t *ctx, float min_shift_s)
{
  if (ctx == NULL) {
    return 0.0f;
  }
  if (twip_finite(min_shift_s) && ctx->shift_s < min_shift_s) {
    ctx->shift_s = min_shift_s;
  }
  return ctx->shift_s;
}

float twip_recovery_clock_shift_s(const twip_recovery_t *ctx)
{
  return (ctx != NULL) ? ctx->shift_s : 0.0f;
}
