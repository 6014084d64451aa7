/* See twip_sim.h. */
#include <math.h>
#include <stdint.h>
#include "twip/twip.h"
#include "twip_sim.h"

typedef struct {
  double m, l, r, D, g, P, Q, alpha, PQ, ml, ml2, m2l2;
} twip_sim_k_t;

static void twip_sim_acc(const twip_sim_k_t *k, double w, double s, double c, double thd,
                         double tau_v, double tau_w, double *v_dot, double *w_dot, double *th_dd)
{
  const double m_l = k->ml, ml2 = k->ml2;
  const double s2 = 2.0 * s * c;
  const double iw = k->alpha + ml2 * s * s;
  const double beta = k->PQ - k->m2l2 * c * c;
  const double r = k->r;
  const double w2 = w * w;
  const double thd2 = thd * thd;
  const double inv2b = 0.5 / beta;
  *w_dot = (-ml2 * s2 * thd * w + k->D * tau_w / r) / iw;
  *v_dot = ((-k->m2l2 * k->g * s2 - k->m2l2 * k->l * s2 * c * w2
             + 2.0 * k->P * m_l * s * thd2) * inv2b
            + (k->P + m_l * r * c) * tau_v / (beta * r));
  *th_dd = ((-k->m2l2 * s2 * thd2 + k->Q * ml2 * s2 * w2
             + 2.0 * k->Q * m_l * k->g * s) * inv2b
            - (k->Q * r + m_l * c) * tau_v / (beta * r));
}

static void twip_sim_rk4(const twip_sim_k_t *k, double *st, double tv, double tw, double dt)
{
  const double ir = 1.0 / k->r;
  const double D = k->D;
  const double x = st[0], y = st[1], dl = st[2], v = st[3], w = st[4], th = st[5], thd = st[6];
  const double pl = st[7], pr = st[8];
  const double h2 = 0.5 * dt;
  double a1v, a1w, a1t, a2v, a2w, a2t, a3v, a3w, a3t, a4v, a4w, a4t;

  /* the scalar plant's operations in its order (bit-identical results: the
   * closed loop amplifies a last-bit difference through the quantised sensors) */
  twip_sim_acc(k, w, sin(th), cos(th), thd, tv, tw, &a1v, &a1w, &a1t);
  const double k1x = v * cos(dl), k1y = v * sin(dl);
  const double dl2 = dl + h2 * w, v2 = v + h2 * a1v, w2 = w + h2 * a1w;
  const double th2 = th + h2 * thd, thd2 = thd + h2 * a1t;
  twip_sim_acc(k, w2, sin(th2), cos(th2), thd2, tv, tw, &a2v, &a2w, &a2t);
  const double k2x = v2 * cos(dl2), k2y = v2 * sin(dl2);
  const double dl3 = dl + h2 * w2, v3 = v + h2 * a2v, w3 = w + h2 * a2w;
  const double th3 = th + h2 * thd2, thd3 = thd + h2 * a2t;
  twip_sim_acc(k, w3, sin(th3), cos(th3), thd3, tv, tw, &a3v, &a3w, &a3t);
  const double k3x = v3 * cos(dl3), k3y = v3 * sin(dl3);
  const double dl4 = dl + dt * w3, v4 = v + dt * a3v, w4 = w + dt * a3w;
  const double th4 = th + dt * thd3, thd4 = thd + dt * a3t;
  twip_sim_acc(k, w4, sin(th4), cos(th4), thd4, tv, tw, &a4v, &a4w, &a4t);
  const double k4x = v4 * cos(dl4), k4y = v4 * sin(dl4);

  const double h6 = dt / 6.0;
  const double sv = v + 2.0 * (v2 + v3) + v4;
  const double sw = w + 2.0 * (w2 + w3) + w4;
  st[0] = x + h6 * (k1x + 2.0 * (k2x + k3x) + k4x);
  st[1] = y + h6 * (k1y + 2.0 * (k2y + k3y) + k4y);
  st[2] = dl + h6 * sw;
  st[3] = v + h6 * (a1v + 2.0 * (a2v + a3v) + a4v);
  st[4] = w + h6 * (a1w + 2.0 * (a2w + a3w) + a4w);
  st[5] = th + h6 * (thd + 2.0 * (thd2 + thd3) + thd4);
  st[6] = thd + h6 * (a1t + 2.0 * (a2t + a3t) + a4t);
  st[7] = pl + h6 * (sv - D * sw) * ir;
  st[8] = pr + h6 * (sv + D * sw) * ir;
}

void twip_sim_plant_step(double *state, const double *cmd, double *y_act, const double *a_lag,
                         const double *consts, unsigned int n, double h, unsigned int substeps,
                         double *acc_out)
{
  for (unsigned int i = 0; i < n; i++) {
    twip_sim_k_t k;
    double st[9];
    k.m = consts[TWIP_SIM_M * n + i];
    k.l = consts[TWIP_SIM_L * n + i];
    k.r = consts[TWIP_SIM_R * n + i];
    k.D = consts[TWIP_SIM_D * n + i];
    k.g = consts[TWIP_SIM_G * n + i];
    k.P = consts[TWIP_SIM_P * n + i];
    k.Q = consts[TWIP_SIM_Q * n + i];
    k.alpha = consts[TWIP_SIM_ALPHA * n + i];
    k.PQ = consts[TWIP_SIM_PQ * n + i];
    k.ml = consts[TWIP_SIM_ML * n + i];
    k.ml2 = consts[TWIP_SIM_ML2 * n + i];
    k.m2l2 = consts[TWIP_SIM_M2L2 * n + i];
    for (unsigned int j = 0; j < 9; j++) {
      st[j] = state[j * n + i];
    }
    double yl = y_act[i], yr = y_act[n + i];
    const double cl = cmd[i], cr = cmd[n + i];
    const double a = a_lag[i];
    for (unsigned int s = 0; s < substeps; s++) {
      if (a >= 1.0) {
        yl = cl;
        yr = cr;
      } else {
        yl = yl + a * (cl - yl);
        yr = yr + a * (cr - yr);
      }
      twip_sim_rk4(&k, st, yl + yr, yr - yl, h);
    }
    for (unsigned int j = 0; j < 9; j++) {
      state[j * n + i] = st[j];
    }
    y_act[i] = yl;
    y_act[n + i] = yr;
    twip_sim_acc(&k, st[4], sin(st[5]), cos(st[5]), st[6], yl + yr, yr - yl, &acc_out[i],
                 &acc_out[n + i], &acc_out[2 * n + i]);
  }
}

static int16_t twip_sim_q16(double x)
{
  /* as hil_sim.sensors._to_int16: round half away from zero, saturate */
  const double r = x >= 0.0 ? floor(x + 0.5) : -floor(0.5 - x);
  if (r >= 32767.0) {
    return 32767;
  }
  if (r <= -32768.0) {
    return -32768;
  }
  return (int16_t)r;
}

void twip_sim_pack_inputs(twip_inputs_t *in, unsigned int n, uint32_t tick, const double *imu_lsb,
                          int16_t temp_raw, const double *enc_counts, const double *ranges_m,
                          const uint8_t *new_mask)
{
  for (unsigned int i = 0; i < n; i++) {
    twip_inputs_t *p = &in[i];
    int16_t v[7];
    v[0] = twip_sim_q16(imu_lsb[i]);
    v[1] = twip_sim_q16(imu_lsb[n + i]);
    v[2] = twip_sim_q16(imu_lsb[2 * n + i]);
    v[3] = temp_raw;
    v[4] = twip_sim_q16(imu_lsb[3 * n + i]);
    v[5] = twip_sim_q16(imu_lsb[4 * n + i]);
    v[6] = twip_sim_q16(imu_lsb[5 * n + i]);
    for (unsigned int j = 0; j < 7; j++) {
      const uint16_t u = (uint16_t)v[j];
      p->imu_burst[2 * j] = (uint8_t)(u >> 8);
      p->imu_burst[2 * j + 1] = (uint8_t)(u & 0xFFu);
    }
    p->tick = tick;
    p->imu_ok = 1u;
    p->enc_left = (uint16_t)((uint64_t)(int64_t)floor(enc_counts[i]) & 0xFFFFu);
    p->enc_right = (uint16_t)((uint64_t)(int64_t)floor(enc_counts[n + i]) & 0xFFFFu);
    p->uwb_new_mask = new_mask[i];
    if (new_mask[i] != 0u) {
      for (unsigned int j = 0; j < TWIP_UWB_NUM_ANCHORS; j++) {
        p->uwb_range_m[j] = (float)ranges_m[j * n + i];
      }
    }
  }
}
