/* The world's gearmotors, H-bridges and battery (docs/model.md, "Gearmotor,
 * H-bridge and battery"): simulator code (double precision), not firmware.
 * Per plant substep, from the state at the substep's start:
 *
 *   duty (the firmware's, after the computation delay)
 *     -> H-bridge: |d| <= 1; |d| < duty_min -> 0; d_eff = sgn d (|d| - f_pwm t_dead)
 *     -> bus: V = E(soc) - R_int I_batt,  I_batt = sum d_eff,k i_k + I_aux
 *        (solved exactly with the currents below; E = cells x OCV(soc))
 *     -> armature (quasi-static: L/R ~ 1 ms against the 5 ms step):
 *        i_k = (d_eff,k V - Ke_k w_m,k) / R_k, clipped to +-i_max (the driver)
 *     -> shaft: eta Kt_k i_k - b w_m - Coulomb (stick band: the friction holds
 *        up to Tc against the drive at rest)
 *     -> backlash: a dead zone of +-backlash/2 between the motor side (inertia
 *        J_m at the output) and the wheel. Engaged (the gap closed on the side
 *        the torque pushes), the torque passes and the motor side moves with
 *        the wheel; once the torque pulls away from the contact the motor side
 *        is free: it turns on its own (J_m, implicit Euler) and passes no
 *        torque until the gap closes on the other side (a plastic impact:
 *        its speed becomes the wheel's).
 *   charge: soc -= I_batt h / (3600 capacity).
 *
 * The motor's speed w_m is the wheel's relative to the body (the motor is
 * mounted on it): twip_sim_wheel_rel_radps (the spin-rate state of the
 * contact model, which slips, or the rolling kinematics of the paper's). */
#include <math.h>
#include <stdint.h>
#include <string.h>
#include "twip/twip.h"
#include "twip_sim.h"

/* LiPo open-circuit voltage per cell at soc = 0, 0.1, ..., 1 (a typical
 * resting-voltage curve of a LiPo cell at 25 degC, docs/model.md) */
static const double OCV_CELL_V[11] = {3.27, 3.69, 3.73, 3.77, 3.79, 3.82,
                                      3.87, 3.92, 3.97, 4.05, 4.20};

double twip_sim_batt_ocv_cell(double soc)
{
  if (!(soc > 0.0)) {
    return OCV_CELL_V[0];
  }
  if (soc >= 1.0) {
    return OCV_CELL_V[10];
  }
  const double x = soc * 10.0;
  int i = (int)floor(x);
  if (i > 9) {
    i = 9;
  }
  const double f = x - (double)i;
  return OCV_CELL_V[i] + (OCV_CELL_V[i + 1] - OCV_CELL_V[i]) * f;
}

double twip_sim_wheel_rel_radps(const twip_sim_vehicle_t *v, int wheel)
{
  const double *s = v->state;
  const double *c = v->consts;
  const double r = c[TWIP_SIM_R], D = c[TWIP_SIM_D];
  if (c[TWIP_SIM_MODEL] != 0.0) {
    /* the full model with the contact (docs/model.md §1.7): each wheel's own
     * spin-rate state (rolling or slipping) */
    return s[9 + (wheel ? 1 : 0)] - s[6];
  }
  const double phid = wheel == 0 ? (s[3] - D * s[4]) / r : (s[3] + D * s[4]) / r;
  return phid - s[6];
}

double twip_sim_hbridge(const twip_sim_vehicle_t *v, double duty)
{
  if (!isfinite(duty)) {
    return 0.0;
  }
  double a = fabs(duty);
  a = a > 1.0 ? 1.0 : a;
  if (a < v->hb_duty_min) {
    return 0.0;
  }
  a -= v->hb_f_pwm_hz * v->hb_t_dead_s;
  if (a <= 0.0) {
    return 0.0;
  }
  return duty > 0.0 ? a : -a;
}

/* the armature current (before the limit) at the bus voltage */
static double raw_current(const twip_sim_vehicle_t *v, int k, double d_eff, double v_bus,
                          double w_m)
{
  return (d_eff * v_bus - v->mot_ke[k] * w_m) / v->mot_r[k];
}

static double clip(double x, double lim)
{
  return x > lim ? lim : (x < -lim ? -lim : x);
}

/* shaft torque from the current: eta Kt i - b w - Coulomb with the stick band */
static double shaft(const twip_sim_vehicle_t *v, int k, double i, double w_m)
{
  const double tm = v->mot_eta * v->mot_kt[k] * i - v->mot_b_nms * w_m;
  const double tc = v->mot_tc_nm;
  const double ws = v->mot_w_stick_radps;
  double f;
  if (fabs(w_m) >= ws) {
    f = w_m > 0.0 ? tc : -tc;
  } else {
    /* at rest the friction holds up to Tc against the drive; the sign blends
     * linearly into the sliding friction over the stick band */
    const double s = w_m / ws;
    const double hold = tm > tc ? tc : (tm < -tc ? -tc : tm);
    f = tc * s + (1.0 - fabs(s)) * hold;
  }
  return tm - f;
}

double twip_sim_motor_torque(const twip_sim_vehicle_t *v, int wheel, double duty_eff,
                             double v_bus, double w_m_radps, double *current_a)
{
  const int k = wheel ? 1 : 0;
  const double i = clip(raw_current(v, k, duty_eff, v_bus, w_m_radps), v->hb_i_max_a);
  if (current_a != NULL) {
    *current_a = i;
  }
  return shaft(v, k, i, w_m_radps);
}

uint16_t twip_sim_adc_vbat(const twip_sim_vehicle_t *v)
{
  const double x = v->batt_v / v->adc_vdiv / v->adc_vref_v * (double)TWIP_MOTOR_ADC_MAX;
  const double r = floor(x + 0.5);
  if (!(r > 0.0)) {
    return 0u;
  }
  return r >= (double)TWIP_MOTOR_ADC_MAX ? (uint16_t)TWIP_MOTOR_ADC_MAX : (uint16_t)r;
}

/* The current-sense channel (docs/model.md §5.13): the amplifier's output
 * V = zero + offset + gain (1 + gain_err) i, plus white noise at the ADC, read
 * as round(V / vref 4095) within the 12-bit rails. i: the armature current at
 * the tick's last substep (the quasi-static current is the PWM period's
 * average, which a conversion synchronous with the PWM centre reads). */
uint16_t twip_sim_adc_isense(const twip_sim_vehicle_t *v, int wheel, double i_a, double z_lsb)
{
  const int k = wheel ? 1 : 0;
  const double vo = v->is_zero_v + v->is_offset_v[k] + v->is_gain_v_per_a * (1.0 + v->is_gain_err[k]) * i_a;
  const double x = vo / v->adc_vref_v * (double)TWIP_MOTOR_ADC_MAX + z_lsb;
  const double r = floor(x + 0.5);
  if (!(r > 0.0)) {
    return 0u;
  }
  return r >= (double)TWIP_MOTOR_ADC_MAX ? (uint16_t)TWIP_MOTOR_ADC_MAX : (uint16_t)r;
}

void twip_sim_isense_draw(twip_sim_vehicle_t *v, uint64_t seed)
{
  twip_sim_rng_seed(&v->rng_isense, seed, 6u);
  for (int k = 0; k < 2; k++) {   /* always drawn, in this order (a max of 0 gives 0) */
    v->is_gain_err[k] = (2.0 * twip_sim_rng_uniform(&v->rng_isense) - 1.0) * v->is_gain_err_max;
    v->is_offset_v[k] = (2.0 * twip_sim_rng_uniform(&v->rng_isense) - 1.0) * v->is_offset_max_v;
  }
}

void twip_sim_motor_init(twip_sim_vehicle_t *v)
{
  v->batt_soc = v->batt_soc0;
  v->batt_v = v->batt_cells * twip_sim_batt_ocv_cell(v->batt_soc0);
  v->batt_i_a = 0.0;
  for (int k = 0; k < 2; k++) {
    v->duty_cmd[k] = 0.0;
    v->duty_eff[k] = 0.0;
    v->mot_i_a[k] = 0.0;
    v->mot_gap_rad[k] = 0.5 * v->mot_backlash_rad;   /* resting on the forward flank */
    v->mot_wm_radps[k] = 0.0;
    v->mot_engaged[k] = 1;
  }
  v->max_i_a = 0.0;
  v->min_batt_v = v->batt_v;
  v->max_wheel_radps = 0.0;
  v->charge_used_as = 0.0;
  v->max_abs_duty = 0.0;
  v->n_i_limited = 0;
  v->n_engage = 0;
  v->mot_imp_nms[0] = v->mot_imp_nms[1] = 0.0;
  v->mot_imp_nm[0] = v->mot_imp_nm[1] = 0.0;
  memset(v->fifo_duty, 0, sizeof v->fifo_duty);
}

void twip_sim_motor_impact(twip_sim_vehicle_t *v, double h_s, double *imp_nm)
{
  /* the plastic impact is instantaneous against the plant's dynamics: all of
   * it over the substep that follows the closure (a longer release would keep
   * pushing after the flanks part; docs/model.md section 1.8) */
  for (int k = 0; k < 2; k++) {
    const double t = v->mot_imp_nms[k] / h_s;
    v->mot_imp_nms[k] = 0.0;
    v->mot_imp_nm[k] = t;
    imp_nm[k] = t;
  }
}

void twip_sim_motor_step(twip_sim_vehicle_t *v, double h_s, double *tau)
{
  double w[2], wm[2], d[2];
  for (int k = 0; k < 2; k++) {
    w[k] = twip_sim_wheel_rel_radps(v, k);
    wm[k] = v->mot_engaged[k] ? w[k] : v->mot_wm_radps[k];
    d[k] = v->duty_eff[k];
    const double aw = fabs(w[k]);
    v->max_wheel_radps = aw > v->max_wheel_radps ? aw : v->max_wheel_radps;
  }
  /* the bus voltage with both armature currents and the aux load (exact for
   * the unclipped currents; with a clipped one, once more from the clipped) */
  const double E = v->batt_cells * twip_sim_batt_ocv_cell(v->batt_soc);
  const double Rb = v->batt_r_int_ohm;
  double num = E - Rb * v->batt_i_aux_a, den = 1.0;
  for (int k = 0; k < 2; k++) {
    num += Rb * d[k] * v->mot_ke[k] * wm[k] / v->mot_r[k];
    den += Rb * d[k] * d[k] / v->mot_r[k];
  }
  double vb = num / den;
  double i[2];
  int limited = 0;
  for (int k = 0; k < 2; k++) {
    const double ir = raw_current(v, k, d[k], vb, wm[k]);
    i[k] = clip(ir, v->hb_i_max_a);
    if (i[k] != ir) {
      limited = 1;
      v->n_i_limited++;
    }
  }
  if (limited) {
    vb = E - Rb * (d[0] * i[0] + d[1] * i[1] + v->batt_i_aux_a);
    for (int k = 0; k < 2; k++) {
      i[k] = clip(raw_current(v, k, d[k], vb, wm[k]), v->hb_i_max_a);
    }
  }
  const double ib = d[0] * i[0] + d[1] * i[1] + v->batt_i_aux_a;
  v->batt_v = vb;
  v->batt_i_a = ib;
  v->min_batt_v = vb < v->min_batt_v ? vb : v->min_batt_v;
  v->charge_used_as += ib * h_s;
  if (v->batt_capacity_ah > 0.0) {
    v->batt_soc -= ib * h_s / (3600.0 * v->batt_capacity_ah);
    v->batt_soc = v->batt_soc < 0.0 ? 0.0 : (v->batt_soc > 1.0 ? 1.0 : v->batt_soc);
  }
  const double half = 0.5 * v->mot_backlash_rad;
  for (int k = 0; k < 2; k++) {
    v->mot_i_a[k] = i[k];
    const double ai = fabs(i[k]);
    v->max_i_a = ai > v->max_i_a ? ai : v->max_i_a;
    const double tq = shaft(v, k, i[k], wm[k]);
    if (!(half > 0.0)) {
      tau[k] = tq;
      continue;
    }
    if (v->mot_engaged[k]) {
      /* the contact holds while the torque pushes into the flank it rests on */
      const double side = v->mot_gap_rad[k] > 0.0 ? 1.0 : -1.0;
      if (tq * side >= 0.0) {
        tau[k] = tq;
        v->mot_wm_radps[k] = w[k];
        continue;
      }
      v->mot_engaged[k] = 0;
      v->mot_wm_radps[k] = w[k];
    }
    /* free in the gap: the motor side on its own inertia; implicit in the
     * speed-proportional part (back-EMF and viscous friction) */
    tau[k] = 0.0;
    const double jm = v->mot_jm_kgm2;
    const double c = v->mot_eta * v->mot_kt[k] * v->mot_ke[k] / v->mot_r[k] + v->mot_b_nms;
    const double w0 = v->mot_wm_radps[k];
    const double drive = tq + c * w0;           /* the torque without its speed part */
    const double w1 = (jm * w0 + h_s * drive) / (jm + h_s * c);
    v->mot_wm_radps[k] = w1;
    double g = v->mot_gap_rad[k] + h_s * (0.5 * (w0 + w1) - w[k]);
    if (g >= half || g <= -half) {
      g = g >= half ? half : -half;
      v->mot_engaged[k] = 1;
      v->mot_wm_radps[k] = w[k];
      v->n_engage++;
      if (v->mot_rotor_in_plant) {
        /* the plastic impact: the motor side's momentum relative to the wheel,
         * J_m (w_m - w), passes to the wheel (over the next substep,
         * twip_sim_motor_impact; the rotor joins the plant's inertia from now on:
         * section 1.8) */
        v->mot_imp_nms[k] += jm * (w1 - w[k]);
      }
    }
    v->mot_gap_rad[k] = g;
  }
}
