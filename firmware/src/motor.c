#include "twip/motor.h"
#include "common_priv.h"

#include <math.h>
#include <string.h>

/* Pololu 37D 30:1 metal gearmotor at 12 V (docs/model.md, "Gearmotor,
 * H-bridge and battery"): R = 12 V / 5.5 A; Ke = (12 V - 0.2 A R) / 34.6 rad/s;
 * Kt = Ke (SI); eta, Tc, b from the stall torque and the free-run current
 * with the free-run friction split half Coulomb, half viscous. */
const twip_motor_cfg_t twip_motor_cfg_default = {
  .drive = 2u,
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
  /* the current loop: an INA240A1-class amplifier (20 V/V) on a 10 mOhm shunt,
   * referenced to mid-rail; ki dt = 0.5 R per tick (docs/firmware.md) */
  .cur_gain_v_per_a = 0.2f,
  .cur_zero_v = 1.65f,
  .cur_ki_v_per_as = 0.0f,
  .cur_cal_s = 0.25f,
  .cur_cal_max_v = 0.1f,
  .cur_adapt = 1u,
  .cur_adapt_t_s = 5.0f,
  .cur_lag_ticks = 2u,
};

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
  {MOFF(cur_gain_v_per_a), 1u, 0.0f, 10.0f}, {MOFF(cur_zero_v), 0u, 0.0f, 10.0f},
  {MOFF(cur_ki_v_per_as), 0u, 0.0f, 1e5f},
  {MOFF(cur_cal_s), 0u, 0.01f, 10.0f},       {MOFF(cur_cal_max_v), 1u, 0.0f, 2.0f},
  {MOFF(cur_adapt_t_s), 0u, 0.05f, 1000.0f},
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
    if (!twip_finite(field(cfg, k_range[i].off))) {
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
  if (c->drive > 2u || c->cur_adapt > 2u || c->cur_lag_ticks < 1u || c->cur_lag_ticks > TWIP_MOTOR_CUR_HIST ||
      c->duty_dead >= c->duty_max || c->vbat_max_v <= c->vbat_min_v ||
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
  ctx->cur_v_per_count = c->adc_vref_v / (float)TWIP_MOTOR_ADC_MAX;
  ctx->lim_emf_k = c->drive == 2u ? 1.0f : c->bemf_comp;
  ctx->cur_inv_gain = 1.0f / c->cur_gain_v_per_a;
  {
    const float nw = c->cur_cal_s / c->dt_s + 0.5f;
    ctx->cur_cal_len = nw < 1.0f ? 1u : (nw > 10000.0f ? 10000u : (uint16_t)nw);
  }
  ctx->cur_cal = TWIP_MOTOR_CAL_NONE;
  {
    /* the identification's prior: the nominal constants, +-30 % (1 sigma) */
    const float sr = 0.3f * c->r_ohm;
    const float sk = 0.3f * c->ke_vs_per_rad;
    ctx->id_p0[0] = c->cur_adapt == 2u ? sr * sr : 0.0f; /* 1: Ke only, R nominal */
    ctx->id_p0[1] = sk * sk;
    const float f = c->dt_s / c->cur_adapt_t_s;
    ctx->id_q[0] = ctx->id_p0[0] * f;
    ctx->id_q[1] = ctx->id_p0[1] * f;
    ctx->id_inv_rn = 1.0f / (TWIP_MOTOR_ID_NOISE_V * TWIP_MOTOR_ID_NOISE_V);
    for (int k = 0; k < 2; k++) {
      ctx->id_r_ohm[k] = c->r_ohm;
      ctx->id_inv_r[k] = ctx->inv_r;
      ctx->id_ke[k] = c->ke_vs_per_rad;
      ctx->id_p[k][0] = ctx->id_p0[0];
      ctx->id_p[k][1] = 0.0f;
      ctx->id_p[k][2] = ctx->id_p0[1];
    }
  }
  ctx->cur_status[0] = ctx->cur_status[1] = TWIP_ERR_UNAVAILABLE;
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
  return c->ff_friction * (c->tc_nm * twip_clampf(w * ctx->inv_w_stick, -1.0f, 1.0f) +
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
  const float cap = twip_finite(tau_cap_nm) && tau_cap_nm > 0.0f ? tau_cap_nm : 0.0f;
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
    /* drive 1: what the duty adds for the back-EMF; drive 2: the physical
     * back-EMF (the current loop makes the current follow the request
     * whatever the feed-forward compensates, so the voltage left for it is
     * what the motor's own Ke w leaves) */
    const float emf = ctx->lim_emf_k * ctx->id_ke[k] * w;
    const float i_hi = minf(c->i_max_a, (vmax - emf) * ctx->id_inv_r[k]);
    const float i_lo = maxf(-c->i_max_a, (-vmax - emf) * ctx->id_inv_r[k]);
    const float gain = ctx->gain_nm_per_a;
    const float f = friction_nm(ctx, w);
    /* within the cap; never an empty range (a wheel beyond its free speed
     * gets [-cap, -cap .. ] clipped to one point rather than lo > hi) */
    const float hi = twip_clampf(gain * i_hi - f, -cap, cap);
    const float lo = twip_clampf(gain * i_lo - f, -cap, hi);
    ctx->tau_lo_nm[k] = lo;
    ctx->tau_hi_nm[k] = hi;
  }
  ctx->have_prev = true;
  return st;
}

/* ---- the current loop (drive = 2) -------------------------------------------
 * Per wheel, the voltage is the feed-forward (R i + k_bemf Ke w at the nominal
 * constants) plus a correction u. The reading of tick n is the current of
 * the duty of tick n - L (L = cur_lag_ticks: the duty acts one tick later and
 * is sampled at that tick's end), so the loop compares it with the request of
 * n - L and, Smith-predictor style, takes out what the corrections sent since
 * then will still change (at the nominal R):
 *
 *   e(n)   = i_req(n - L) - i_meas(n)
 *   e_c(n) = e(n) - (a(n - 1) - a(n - L)) / R
 *   u(n)   = clamp(u(n - 1) + ki dt e_c(n), +-TWIP_MOTOR_CUR_UMAX_V)
 *
 * where a(k) is the correction the clamped duty of tick k actually applied
 * (d_eff V_batt - V_ff: what is in flight, limits included), and u is not
 * integrated further in the direction of a duty limit the last duty hit
 * (conditional integration: no wind-up). With the true motor i = (V - Ke' w) / R',
 * u converges to (R' - R) i_req + (Ke' - Ke) w (a first-order recursion,
 * 1 - ki dt / R per tick, whatever L), i.e. the delivered current to the
 * request whatever the motor's Ke, R and the battery's voltage. The loop is
 * closed only while the reading is valid, the sensor calibrated and the last
 * L ticks were driven; otherwise the duty is the feed-forward alone. */
static bool cur_hist_ok(const twip_motor_t *ctx, unsigned L)
{
  for (unsigned j = 1u; j <= L; j++) {
    if (ctx->cur_hist_ok[(ctx->cur_head + TWIP_MOTOR_CUR_HIST - j) % TWIP_MOTOR_CUR_HIST] == 0u) {
      return false;
    }
  }
  return true;
}

/* slot of the entry j ticks back (1: the last driven tick) */
static unsigned cur_slot(const twip_motor_t *ctx, unsigned j)
{
  return (ctx->cur_head + TWIP_MOTOR_CUR_HIST - j) % TWIP_MOTOR_CUR_HIST;
}

static float cur_correction(twip_motor_t *ctx, int k)
{
  const twip_motor_cfg_t *c = &ctx->cfg;
  if (!ctx->cur_err_ok[k]) { /* feed-forward only; the loop restarts from 0 */
    ctx->cur_int_v[k] = 0.0f;
    return 0.0f;
  }
  const unsigned L = c->cur_lag_ticks;
  const float a_last = ctx->cur_hist_a[cur_slot(ctx, 1u)][k]; /* applied last tick */
  const float a_meas = ctx->cur_hist_a[cur_slot(ctx, L)][k];
  const float e_c = ctx->cur_err_a[k] - (a_last - a_meas) * ctx->inv_r;
  /* conditional integration: not further into a limit the last duty hit */
  const int8_t sat = ctx->cur_sat[k];
  float xi = ctx->cur_int_v[k];
  if (!((sat > 0 && e_c > 0.0f) || (sat < 0 && e_c < 0.0f))) {
    xi = twip_clampf(xi + c->cur_ki_v_per_as * c->dt_s * e_c, -TWIP_MOTOR_CUR_UMAX_V,
                TWIP_MOTOR_CUR_UMAX_V);
  }
  ctx->cur_int_v[k] = xi;
  return xi;
}

/* after wheel k's duty: what it requested and applied; the measured current
 * as the achieved torque while the reading is valid */
static void cur_after_duty(twip_motor_t *ctx, int k, float i_req, float applied_v, float f,
                           int8_t sat)
{
  ctx->cur_req_a[k] = i_req;
  ctx->cur_sat[k] = sat;
  ctx->cur_corr_v[k] = ctx->cur_err_ok[k] ? applied_v : 0.0f;
  ctx->cur_fallback[k] = !ctx->cur_err_ok[k];
  if (!ctx->cur_meas_ok[k] || ctx->cur_cal != (uint8_t)TWIP_MOTOR_CAL_OK) {
    ctx->n_cur_fallback++;
  }
  if (ctx->cur_meas_ok[k] && ctx->cur_cal == (uint8_t)TWIP_MOTOR_CAL_OK) {
    ctx->current_a[k] = ctx->cur_meas_a[k];
    ctx->tau_ach_nm[k] = ctx->gain_nm_per_a * ctx->cur_meas_a[k] - f;
  }
}

static void cur_push(twip_motor_t *ctx)
{
  const unsigned h = ctx->cur_head;
  for (int k = 0; k < 2; k++) {
    ctx->cur_hist_a[h][k] = ctx->cur_corr_v[k];
  }
  ctx->cur_req_hist[h][0] = ctx->cur_req_a[0];
  ctx->cur_req_hist[h][1] = ctx->cur_req_a[1];
  ctx->cur_hist_ok[h] = 1u;
  ctx->cur_head = (uint8_t)((h + 1u) % TWIP_MOTOR_CUR_HIST);
  ctx->cur_drove = true;
}

/* The motor identification (cur_adapt): per wheel, the voltage equation of
 * the reading, V_app(n - L) = R' i_meas(n) + Ke' w(n), a Kalman filter on
 * (R', Ke') with a random walk (the memory cur_adapt_t_s), the prior's
 * variance as a cap and the estimates within 0.5 .. 1.5 x nominal. w(n) is
 * the relative wheel speed at the sample: the encoder counts' speed over the
 * last tick extrapolated half a tick. */
static void id_update(twip_motor_t *ctx, int k, float y, float i, float w)
{
  const twip_motor_cfg_t *c = &ctx->cfg;
  float *p = ctx->id_p[k];
  p[0] = minf(p[0] + ctx->id_q[0], ctx->id_p0[0]);
  p[2] = minf(p[2] + ctx->id_q[1], ctx->id_p0[1]);
  const float pf0 = p[0] * i + p[1] * w;
  const float pf1 = p[1] * i + p[2] * w;
  const float s = (i * pf0 + w * pf1) * ctx->id_inv_rn + 1.0f; /* in units of the noise */
  const float g = ctx->id_inv_rn / s;
  const float e = y - (ctx->id_r_ohm[k] * i + ctx->id_ke[k] * w);
  if (c->cur_adapt == 2u) {
    ctx->id_r_ohm[k] = twip_clampf(ctx->id_r_ohm[k] + g * pf0 * e, 0.5f * c->r_ohm, 1.5f * c->r_ohm);
    ctx->id_inv_r[k] = 1.0f / ctx->id_r_ohm[k];
  }
  ctx->id_ke[k] = twip_clampf(ctx->id_ke[k] + g * pf1 * e, 0.5f * c->ke_vs_per_rad,
                         1.5f * c->ke_vs_per_rad);
  p[0] = maxf(p[0] - g * pf0 * pf0, 0.0f);
  p[1] -= g * pf0 * pf1;
  p[2] = maxf(p[2] - g * pf1 * pf1, 0.0f);
  ctx->n_id_updates++;
}

twip_status_t twip_motor_get_ident(const twip_motor_t *ctx, float r_ohm[2], float ke[2])
{
  if (ctx == NULL || r_ohm == NULL || ke == NULL) {
    return TWIP_ERR_NULL;
  }
  for (int k = 0; k < 2; k++) {
    r_ohm[k] = ctx->id_r_ohm[k];
    ke[k] = ctx->id_ke[k];
  }
  return TWIP_OK;
}

/* a new tick of readings: last tick's history slot (empty when it had no
 * duty) and the count of ticks without a duty */
static void cur_tick_start(twip_motor_t *ctx)
{
  if (!ctx->cur_drove) { /* the last tick had no duty: its slot is empty */
    const unsigned h = ctx->cur_head;
    ctx->cur_hist_a[h][0] = ctx->cur_hist_a[h][1] = 0.0f;
    ctx->cur_req_hist[h][0] = ctx->cur_req_hist[h][1] = 0.0f;
    ctx->cur_vapp_hist[h][0] = ctx->cur_vapp_hist[h][1] = 0.0f;
    ctx->cur_hist_ok[h] = 0u;
    ctx->cur_head = (uint8_t)((h + 1u) % TWIP_MOTOR_CUR_HIST);
    ctx->cur_int_v[0] = ctx->cur_int_v[1] = 0.0f;
    if (ctx->cur_idle < 255u) {
      ctx->cur_idle++;
    }
  } else {
    ctx->cur_idle = 0u;
  }
  ctx->cur_drove = false;
}

void twip_motor_current_none(twip_motor_t *ctx, bool cal_allowed)
{
  if (ctx == NULL || !ctx->initialised) {
    return;
  }
  /* no conversion this tick (the short path): feed-forward only; the loop
   * closes again L ticks after the readings are back (the history is dropped,
   * the drive records nothing this tick: cur_skip) */
  cur_tick_start(ctx);
  ctx->cur_status[0] = ctx->cur_status[1] = TWIP_ERR_UNAVAILABLE;
  ctx->cur_meas_ok[0] = ctx->cur_meas_ok[1] = false;
  ctx->cur_err_ok[0] = ctx->cur_err_ok[1] = false;
  memset(ctx->cur_hist_ok, 0, sizeof ctx->cur_hist_ok);
  ctx->cur_skip = true;
  ctx->id_n_counts = 0u;
  ctx->n_cur_invalid += 2u;
  if (!cal_allowed) { /* armed: no calibration; both wheels feed-forward only */
    ctx->cur_cal_n = 0u;
    ctx->n_cur_fallback += 2u;
  }
}

twip_status_t twip_motor_current(twip_motor_t *ctx, const uint16_t raw[2], uint8_t valid,
                                 bool cal_allowed, const int32_t counts[2], float rad_per_count)
{
  if (ctx == NULL || raw == NULL || counts == NULL) {
    return TWIP_ERR_NULL;
  }
  if (!ctx->initialised) {
    return TWIP_ERR_STATE;
  }
  if (valid == 0u) {
    twip_motor_current_none(ctx, cal_allowed);
    return TWIP_ERR_UNAVAILABLE;
  }
  const twip_motor_cfg_t *c = &ctx->cfg;
  cur_tick_start(ctx);
  ctx->cur_skip = false;
  /* the relative wheel speeds over the last tick (the identification's) */
  const bool have = ctx->id_n_counts >= 2u; /* this speed and the last one are of counts */
  float w_prev[2];
  for (int k = 0; k < 2; k++) {
    w_prev[k] = ctx->id_w_avg[k];
    ctx->id_w_avg[k] = (float)(counts[k] - ctx->id_counts[k]) * rad_per_count * ctx->inv_dt;
    ctx->id_counts[k] = counts[k];
  }
  if (ctx->id_n_counts < 2u) {
    ctx->id_n_counts++;
  }
  twip_status_t first = TWIP_OK;
  float v_adc[2] = {0.0f, 0.0f};
  bool raw_ok[2] = {false, false};
  for (int k = 0; k < 2; k++) {
    twip_status_t st = TWIP_OK;
    if (raw[k] > (uint16_t)TWIP_MOTOR_ADC_MAX) {
      st = TWIP_ERR_RANGE;
    } else if (raw[k] == 0u || raw[k] == (uint16_t)TWIP_MOTOR_ADC_MAX) {
      st = TWIP_ERR_INVALID; /* railed: beyond the sensor's range, or open / shorted */
    } else {
      v_adc[k] = (float)raw[k] * ctx->cur_v_per_count;
      raw_ok[k] = true;
      const float i = (v_adc[k] - c->cur_zero_v - ctx->cur_offset_v[k]) * ctx->cur_inv_gain;
      ctx->cur_meas_a[k] = i;
    }
    ctx->cur_status[k] = st;
    ctx->cur_meas_ok[k] = st == TWIP_OK;
    if (st != TWIP_OK) {
      ctx->n_cur_invalid++;
      if (first == TWIP_OK) {
        first = st;
      }
    }
  }
  /* zero-offset calibration: disarmed, no duty for longer than the lag (the
   * last readings are of zero duty), the wheels at rest (no back-EMF current) */
  const bool still = fabsf(ctx->omega_meas_radps[0]) < 1.0f &&
                     fabsf(ctx->omega_meas_radps[1]) < 1.0f;
  if (c->drive == 2u && cal_allowed && ctx->cur_idle > c->cur_lag_ticks && still && raw_ok[0] &&
      raw_ok[1]) {
    if (ctx->cur_cal_n == 0u) { /* a new window */
      ctx->cur_cal_sum_v[0] = ctx->cur_cal_sum_v[1] = 0.0f;
    }
    ctx->cur_cal_sum_v[0] += v_adc[0];
    ctx->cur_cal_sum_v[1] += v_adc[1];
    if (++ctx->cur_cal_n >= ctx->cur_cal_len) {
      const float inv_n = 1.0f / (float)ctx->cur_cal_n;
      const float o0 = ctx->cur_cal_sum_v[0] * inv_n - c->cur_zero_v;
      const float o1 = ctx->cur_cal_sum_v[1] * inv_n - c->cur_zero_v;
      if (fabsf(o0) > c->cur_cal_max_v || fabsf(o1) > c->cur_cal_max_v) {
        ctx->cur_cal = (uint8_t)TWIP_MOTOR_CAL_IMPLAUSIBLE;
        ctx->cur_offset_v[0] = ctx->cur_offset_v[1] = 0.0f;
      } else {
        ctx->cur_cal = (uint8_t)TWIP_MOTOR_CAL_OK;
        ctx->cur_offset_v[0] = o0;
        ctx->cur_offset_v[1] = o1;
      }
      ctx->cur_cal_n = 0u;
    }
  } else if (!cal_allowed) {
    ctx->cur_cal_n = 0u; /* a window is taken whole while disarmed */
  }
  /* this tick's loop error (closed only with a valid, calibrated reading and
   * L driven ticks behind it) */
  const unsigned L = c->cur_lag_ticks;
  const bool hist = cur_hist_ok(ctx, L);
  for (int k = 0; k < 2; k++) {
    ctx->cur_err_ok[k] = c->drive == 2u && hist && ctx->cur_meas_ok[k] &&
                         ctx->cur_cal == (uint8_t)TWIP_MOTOR_CAL_OK;
    ctx->cur_err_a[k] = ctx->cur_err_ok[k]
                            ? ctx->cur_req_hist[cur_slot(ctx, L)][k] - ctx->cur_meas_a[k]
                            : 0.0f;
    if (c->drive == 2u && ctx->cur_meas_ok[k] && ctx->cur_cal == (uint8_t)TWIP_MOTOR_CAL_OK) {
      ctx->current_a[k] = ctx->cur_meas_a[k]; /* the supervisor's overcurrent check */
    }
  }
  /* the identification, with the speed at the sample: the last tick's
   * average extrapolated half a tick */
  if (c->drive == 2u && c->cur_adapt != 0u && have) {
    for (int k = 0; k < 2; k++) {
      const float w_s = 1.5f * ctx->id_w_avg[k] - 0.5f * w_prev[k];
      if (ctx->cur_err_ok[k] && twip_finite(w_s)) {
        id_update(ctx, k, ctx->cur_vapp_hist[cur_slot(ctx, L)][k], ctx->cur_meas_a[k], w_s);
      }
    }
  }
  return first;
}

twip_status_t twip_motor_get_current(const twip_motor_t *ctx, float i_meas_a[2],
                                     int32_t status[2], uint8_t closed[2], uint8_t *cal,
                                     uint32_t *n_fallback)
{
  if (ctx == NULL) {
    return TWIP_ERR_NULL;
  }
  for (int k = 0; k < 2; k++) {
    if (i_meas_a != NULL) {
      i_meas_a[k] = ctx->cur_meas_ok[k] ? ctx->cur_meas_a[k] : NAN;
    }
    if (status != NULL) {
      status[k] = ctx->cur_status[k];
    }
    if (closed != NULL) {
      closed[k] = ctx->cur_err_ok[k] ? 1u : 0u;
    }
  }
  if (cal != NULL) {
    *cal = ctx->cur_cal;
  }
  if (n_fallback != NULL) {
    *n_fallback = ctx->n_cur_fallback;
  }
  return TWIP_OK;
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
  /* drive 2 with this tick's readings: the loop's bookkeeping */
  const bool book = c->drive == 2u && !ctx->cur_skip;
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
      duty[k] = cap > 0.0f ? twip_clampf(tau / cap, -1.0f, 1.0f) : 0.0f;
      ctx->current_a[k] = 0.0f;
      ctx->tau_ach_nm[k] = cap > 0.0f ? duty[k] * cap : 0.0f;
      continue;
    }
    const float w = ctx->omega_radps[k];
    const float gain = ctx->gain_nm_per_a;
    const float f = friction_nm(ctx, w);
    float i = (tau + f) * ctx->inv_gain;
    if (fabsf(i) > c->i_max_a) {
      i = twip_clampf(i, -c->i_max_a, c->i_max_a);
      ctx->n_current_limited++;
    }
    const float vb = ctx->vbat_used_v;
    const float v_ff = i * ctx->id_r_ohm[k] + c->bemf_comp * ctx->id_ke[k] * w;
    const float u = book ? cur_correction(ctx, k) : 0.0f;
    const float v = v_ff + u;
    float d = v * ctx->inv_vbat;
    if (d > 0.0f) {
      d += c->duty_dead;
    } else if (d < 0.0f) {
      d -= c->duty_dead;
    }
    int8_t sat = 0;
    if (fabsf(d) > c->duty_max) {
      sat = d > 0.0f ? (int8_t)1 : (int8_t)-1;
      d = twip_clampf(d, -c->duty_max, c->duty_max);
      ctx->n_duty_limited++;
    }

    duty[k] = d;
    /* what that duty gives (the model, at the voltage it was computed with) */
    const float d_eff = d > 0.0f ? maxf(d - c->duty_dead, 0.0f)
                                 : (d < 0.0f ? minf(d + c->duty_dead, 0.0f) : 0.0f);
    /* (id_*: the nominal constants unless drive 2 identified them) */
    const float i_got =
        twip_clampf((d_eff * vb - ctx->id_ke[k] * w) * ctx->id_inv_r[k], -c->i_max_a, c->i_max_a);
    ctx->current_a[k] = i_got;
    ctx->tau_ach_nm[k] = gain * i_got - f;
    if (book) {
      cur_after_duty(ctx, k, i, d_eff * vb - v_ff, f, sat);
      ctx->cur_vapp_hist[ctx->cur_head][k] = d_eff * vb;
    }
  }
  if (book) {
    cur_push(ctx);
  }
  ctx->cur_drove = true;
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
