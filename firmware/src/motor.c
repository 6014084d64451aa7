#include "twip/motor.h"

#include <math.h>
#include <string.h>

/* Pololu 37D 30:1 metal gearmotor at 12 V (docs/model.md, "Gearmotor,
 * H-bridge and battery"): R = 12 V / 5.5 A; Ke = (12 V - 0.2 A R) / 34.6 rad/s;
 * Kt = Ke (SI); eta, Tc, b from the stall torque and the free-run current
 * with the free-run friction split half Coulomb, half viscous. */
const twip_motor_cfg_t twip_motor_cfg_default = {
  .drive = 1u,
  .kt_nm_per_a = 0.3342091f,
  .ke_vs_per_rad = 0.3342091f,
  .r_ohm = 2.181818f,
  .eta = 0.7591166f,
  .tc_nm = 0.02537037f,
  .b_nms_per_rad = 7.332477e-4f,
  .w_stick_radps = 0.5f,
  .ff_friction = 1.0f,
  .i_max_a = 5.0f,
  .duty_max = 0.98f,
  .duty_dead = 0.02f,
  .vbat_nom_v = 11.1f,
  .vbat_min_v = 6.0f,
  .vbat_max_v = 13.5f,
  .adc_vref_v = 3.3f,
  .batt_vdiv = 5.0f,
  .vbat_tau_s = 0.05f,
  .lead_s = 0.005f,
  .accel_tau_s = 0.01f,
  .dt_s = 0.005f,
  .bemf_comp = 1.0f,
};

static float clampf(float x, float lo, float hi)
{
  return x < lo ? lo : (x > hi ? hi : x);
}

/* min / max without libm's NaN rules (the operands are finite here) */
static float minf(float a, float b)
{
  return a < b ? a : b;
}

static float maxf(float a, float b)
{
  return a > b ? a : b;
}

/* The float fields' ranges: (offset, lo, hi, lo_open) — lo_open: the value must be > lo. */
#define MOFF(f) ((uint8_t)offsetof(twip_motor_cfg_t, f))
static const struct {
  uint8_t off;
  uint8_t lo_open;
  float lo, hi;
} k_range[] = {
  {MOFF(kt_nm_per_a), 1u, 0.0f, 10.0f},  {MOFF(ke_vs_per_rad), 1u, 0.0f, 10.0f},
  {MOFF(r_ohm), 1u, 0.0f, 100.0f},       {MOFF(eta), 1u, 0.0f, 1.0f},
  {MOFF(tc_nm), 0u, 0.0f, 1.0f},         {MOFF(b_nms_per_rad), 0u, 0.0f, 0.1f},
  {MOFF(w_stick_radps), 1u, 0.0f, 10.0f}, {MOFF(ff_friction), 0u, 0.0f, 1.0f},
  {MOFF(i_max_a), 1u, 0.0f, 50.0f},      {MOFF(duty_max), 1u, 0.0f, 1.0f},
  {MOFF(duty_dead), 0u, 0.0f, 0.2f},     {MOFF(vbat_nom_v), 1u, 0.0f, 100.0f},
  {MOFF(vbat_min_v), 1u, 0.0f, 100.0f},  {MOFF(vbat_max_v), 1u, 0.0f, 100.0f},
  {MOFF(adc_vref_v), 1u, 0.0f, 10.0f},   {MOFF(batt_vdiv), 0u, 1.0f, 100.0f},
  {MOFF(vbat_tau_s), 0u, 0.0f, 10.0f},   {MOFF(lead_s), 0u, 0.0f, 0.1f},
  {MOFF(accel_tau_s), 0u, 0.0f, 1.0f},   {MOFF(dt_s), 1u, 0.0f, 0.1f},
  {MOFF(bemf_comp), 0u, 0.0f, 1.0f},
};

static float field(const twip_motor_cfg_t *c, uint8_t off)
{
  float v;
  memcpy(&v, (const uint8_t *)c + off, sizeof v);
  return v;
}

twip_status_t twip_motor_init(twip_motor_t *ctx, const twip_motor_cfg_t *cfg)
{
  if (ctx == NULL || cfg == NULL) {
    return TWIP_ERR_NULL;
  }
  const size_t n = sizeof k_range / sizeof k_range[0];
  for (size_t i = 0; i < n; i++) {
    if (!twip_isfinite(field(cfg, k_range[i].off))) {
      return TWIP_ERR_NAN;
    }
  }
  for (size_t i = 0; i < n; i++) {
    const float v = field(cfg, k_range[i].off);
    const bool low = k_range[i].lo_open != 0u ? v <= k_range[i].lo : v < k_range[i].lo;
    if (low || v > k_range[i].hi) {
      return TWIP_ERR_RANGE;
    }
  }
  const twip_motor_cfg_t *c = cfg;
  if (c->drive > 1u || c->duty_dead >= c->duty_max || c->vbat_max_v <= c->vbat_min_v ||
      c->vbat_nom_v < c->vbat_min_v || c->vbat_nom_v > c->vbat_max_v) {
    return TWIP_ERR_RANGE;
  }
  const twip_motor_t zero = {0};
  *ctx = zero;
  ctx->cfg = *cfg;
  ctx->vbat_v = cfg->vbat_nom_v;
  ctx->vbat_used_v = cfg->vbat_nom_v;
  ctx->vbat_status = TWIP_ERR_UNAVAILABLE;
  ctx->inv_r = 1.0f / c->r_ohm;
  ctx->gain_nm_per_a = c->eta * c->kt_nm_per_a;
  ctx->inv_gain = 1.0f / ctx->gain_nm_per_a;
  ctx->inv_w_stick = 1.0f / c->w_stick_radps;
  ctx->v_per_count = c->adc_vref_v / (float)TWIP_MOTOR_ADC_MAX * c->batt_vdiv;
  ctx->k_vbat = c->dt_s / (c->vbat_tau_s + c->dt_s);
  ctx->k_acc = c->dt_s / (c->accel_tau_s + c->dt_s);
  ctx->inv_dt = 1.0f / c->dt_s;
  ctx->inv_vbat = 1.0f / c->vbat_nom_v;
  ctx->initialised = true;
  for (int w = 0; w < 2; w++) {
    ctx->tau_lo_nm[w] = 0.0f;
    ctx->tau_hi_nm[w] = 0.0f;
  }
  return TWIP_OK;
}

twip_status_t twip_motor_battery(twip_motor_t *ctx, uint16_t raw, uint8_t valid)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!ctx->initialised) {
    return TWIP_ERR_STATE;
  }
  const twip_motor_cfg_t *c = &ctx->cfg;
  twip_status_t st = TWIP_OK;
  float v = 0.0f;
  if (valid == 0u) {
    st = TWIP_ERR_UNAVAILABLE;
  } else if (raw > (uint16_t)TWIP_MOTOR_ADC_MAX) {
    st = TWIP_ERR_RANGE;
  } else {
    v = (float)raw * ctx->v_per_count;
    if (v < c->vbat_min_v || v > c->vbat_max_v) {
      st = TWIP_ERR_INVALID;
    }
  }
  ctx->vbat_status = st;
  if (st != TWIP_OK) {
    ctx->n_adc_invalid++;
    ctx->vbat_valid = false;
    if (ctx->vbat_used_v != c->vbat_nom_v) {
      ctx->vbat_used_v = c->vbat_nom_v;
      ctx->inv_vbat = 1.0f / c->vbat_nom_v;
    }
    return st;
  }
  if (!ctx->vbat_valid) {
    ctx->vbat_v = v;
  } else {
    ctx->vbat_v += ctx->k_vbat * (v - ctx->vbat_v);
  }
  ctx->vbat_valid = true;
  ctx->vbat_used_v = ctx->vbat_v;
  ctx->inv_vbat = 1.0f / ctx->vbat_v;
  return TWIP_OK;
}

/* Friction feed-forward f(w) at the output shaft. */
static float friction_nm(const twip_motor_t *ctx, float w)
{
  const twip_motor_cfg_t *c = &ctx->cfg;
  return c->ff_friction * (c->tc_nm * clampf(w * ctx->inv_w_stick, -1.0f, 1.0f) +
                           c->b_nms_per_rad * w);
}

twip_status_t twip_motor_limits(twip_motor_t *ctx, float w_l_radps, float w_r_radps,
                                float tau_cap_nm)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!ctx->initialised) {
    return TWIP_ERR_STATE;
  }
  twip_status_t st = TWIP_OK;
  const float cap = twip_isfinite(tau_cap_nm) && tau_cap_nm > 0.0f ? tau_cap_nm : 0.0f;
  const twip_motor_cfg_t *c = &ctx->cfg;
  if (c->drive == 0u) { /* a torque-controlled driver: the cap, nothing to predict */
    ctx->tau_lo_nm[0] = ctx->tau_lo_nm[1] = -cap;
    ctx->tau_hi_nm[0] = ctx->tau_hi_nm[1] = cap;
    return TWIP_OK;
  }
  const float w_in[2] = {w_l_radps, w_r_radps};
  for (int k = 0; k < 2; k++) {
    float w = w_in[k];
    if (!(w - w == 0.0f)) { /* NaN or infinite */
      w = 0.0f;
      st = TWIP_ERR_NAN;
    }
    /* the speed when the duty acts: predicted lead_s ahead */
    const float a_new = ctx->have_prev ? (w - ctx->omega_meas_radps[k]) * ctx->inv_dt : 0.0f;
    ctx->alpha_radps2[k] += ctx->k_acc * (a_new - ctx->alpha_radps2[k]);
    ctx->omega_meas_radps[k] = w;
    w += c->lead_s * ctx->alpha_radps2[k];
    ctx->omega_radps[k] = w;
    const float vmax = (c->duty_max - c->duty_dead) * ctx->vbat_used_v;
    const float emf = c->bemf_comp * c->ke_vs_per_rad * w; /* what the duty adds for it */
    const float i_hi = minf(c->i_max_a, (vmax - emf) * ctx->inv_r);
    const float i_lo = maxf(-c->i_max_a, (-vmax - emf) * ctx->inv_r);
    const float gain = ctx->gain_nm_per_a;
    const float f = friction_nm(ctx, w);
    /* within the cap; never an empty range (a wheel beyond its free speed
     * gets [-cap, -cap .. ] clipped to one point rather than lo > hi) */
    const float hi = clampf(gain * i_hi - f, -cap, cap);
    const float lo = clampf(gain * i_lo - f, -cap, hi);
    ctx->tau_lo_nm[k] = lo;
    ctx->tau_hi_nm[k] = hi;
  }
  ctx->have_prev = true;
  return st;
}

twip_status_t twip_motor_drive(twip_motor_t *ctx, float tau_l_nm, float tau_r_nm, float *duty_l,
                               float *duty_r)
{
  if (ctx == NULL || duty_l == NULL || duty_r == NULL) {
    return TWIP_ERR_NULL;
  }
  *duty_l = 0.0f;
  *duty_r = 0.0f;
  if (!ctx->initialised) {
    return TWIP_ERR_STATE;
  }
  const twip_motor_cfg_t *c = &ctx->cfg;
  const float req[2] = {tau_l_nm, tau_r_nm};
  float duty[2] = {0.0f, 0.0f};
  twip_status_t st = TWIP_OK;
  for (int k = 0; k < 2; k++) {
    float tau = req[k];
    if (!(tau - tau == 0.0f)) { /* NaN or infinite */
      st = TWIP_ERR_NAN;
      tau = 0.0f;
    }
    if (c->drive == 0u) {
      const float cap = maxf(fabsf(ctx->tau_lo_nm[k]), fabsf(ctx->tau_hi_nm[k]));
      duty[k] = cap > 0.0f ? clampf(tau / cap, -1.0f, 1.0f) : 0.0f;
      ctx->current_a[k] = 0.0f;
      ctx->tau_ach_nm[k] = cap > 0.0f ? duty[k] * cap : 0.0f;
      continue;
    }
    const float w = ctx->omega_radps[k];
    const float gain = ctx->gain_nm_per_a;
    const float f = friction_nm(ctx, w);
    float i = (tau + f) * ctx->inv_gain;
    if (fabsf(i) > c->i_max_a) {
      i = clampf(i, -c->i_max_a, c->i_max_a);
      ctx->n_current_limited++;
    }
    const float vb = ctx->vbat_used_v;
    const float v = i * c->r_ohm + c->bemf_comp * c->ke_vs_per_rad * w;
    float d = v * ctx->inv_vbat;
    if (d > 0.0f) {
      d += c->duty_dead;
    } else if (d < 0.0f) {
      d -= c->duty_dead;
    }
    if (fabsf(d) > c->duty_max) {
      d = clampf(d, -c->duty_max, c->duty_max);
      ctx->n_duty_limited++;
    }
    duty[k] = d;
    /* what that duty gives (the model, at the voltage it was computed with) */
    const float d_eff = d > 0.0f ? maxf(d - c->duty_dead, 0.0f)
                                 : (d < 0.0f ? minf(d + c->duty_dead, 0.0f) : 0.0f);
    const float i_got = clampf((d_eff * vb - c->ke_vs_per_rad * w) * ctx->inv_r, -c->i_max_a,
                               c->i_max_a);
    ctx->current_a[k] = i_got;
    ctx->tau_ach_nm[k] = gain * i_got - f;
  }
  ctx->duty[0] = duty[0];
  ctx->duty[1] = duty[1];
  *duty_l = duty[0];
  *duty_r = duty[1];
  return st;
}

twip_status_t twip_motor_get_limits(const twip_motor_t *ctx, float *lo_l, float *hi_l,
                                    float *lo_r, float *hi_r)
{
  if (ctx == NULL || lo_l == NULL || hi_l == NULL || lo_r == NULL || hi_r == NULL) {
    return TWIP_ERR_NULL;
  }
  *lo_l = ctx->tau_lo_nm[0];
  *hi_l = ctx->tau_hi_nm[0];
  *lo_r = ctx->tau_lo_nm[1];
  *hi_r = ctx->tau_hi_nm[1];
  return TWIP_OK;
}

twip_status_t twip_motor_get_achieved(const twip_motor_t *ctx, float *tau_l_nm, float *tau_r_nm)
{
  if (ctx == NULL || tau_l_nm == NULL || tau_r_nm == NULL) {
    return TWIP_ERR_NULL;
  }
  *tau_l_nm = ctx->tau_ach_nm[0];
  *tau_r_nm = ctx->tau_ach_nm[1];
  return TWIP_OK;
}

float twip_motor_vbat_v(const twip_motor_t *ctx)
{
  return ctx != NULL ? ctx->vbat_used_v : 0.0f;
}

twip_status_t twip_motor_get_power(const twip_motor_t *ctx, float *vbat_v, float *i_l_a,
                                   float *i_r_a)
{
  if (ctx == NULL || vbat_v == NULL || i_l_a == NULL || i_r_a == NULL) {
    return TWIP_ERR_NULL;
  }
  if (ctx->cfg.drive == 0u) {
    *vbat_v = *i_l_a = *i_r_a = NAN;
    return TWIP_OK;
  }
  *vbat_v = ctx->vbat_valid ? ctx->vbat_v : NAN;
  *i_l_a = ctx->current_a[0];
  *i_r_a = ctx->current_a[1];
  return TWIP_OK;
}

uint32_t twip_motor_adc_invalid_count(const twip_motor_t *ctx)
{
  return ctx != NULL ? ctx->n_adc_invalid : 0u;
}
