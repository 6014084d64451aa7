/* See twip_sim.h. */
#include <math.h>
#include <stdint.h>
#include "twip/twip.h"
#include "twip_sim.h"
#include "simcore.h"

/* Vehicle i's plant constants (rows of consts) and state (column i of state). */
static void load_vehicle(const double *consts, const double *state, unsigned int n, unsigned int i,
                         twip_sim_plant_t *k, double *st)
{
  k->l_m = consts[TWIP_SIM_L * n + i];
  k->r_m = consts[TWIP_SIM_R * n + i];
  k->d_m = consts[TWIP_SIM_D * n + i];
  k->g_mps2 = consts[TWIP_SIM_G * n + i];
  k->P = consts[TWIP_SIM_P * n + i];
  k->Q = consts[TWIP_SIM_Q * n + i];
  k->alpha = consts[TWIP_SIM_ALPHA * n + i];
  k->PQ = consts[TWIP_SIM_PQ * n + i];
  k->ml = consts[TWIP_SIM_ML * n + i];
  k->ml2 = consts[TWIP_SIM_ML2 * n + i];
  k->m2l2 = consts[TWIP_SIM_M2L2 * n + i];
  for (unsigned int j = 0; j < 9; j++) {
    st[j] = state[j * n + i];
  }
}


/* Vehicle i's state and motor torques back, and its accelerations at the new
 * state with the last torques. */
static void store_vehicle(const twip_sim_plant_t *k, const double *st, double yl, double yr,
                          unsigned int n, unsigned int i, double *state, double *y_act,
                          double *acc_out)
{
  double acc[3];
  for (unsigned int j = 0; j < 9; j++) {
    state[j * n + i] = st[j];
  }
  y_act[i] = yl;
  y_act[n + i] = yr;
  twip_sim_acc(k, st[4], st[5], st[6], yl + yr, yr - yl, acc);
  acc_out[i] = acc[0];
  acc_out[n + i] = acc[1];
  acc_out[2 * n + i] = acc[2];
}

void twip_sim_plant_step(double *state, const double *cmd, double *y_act, const double *a_lag,
                         const double *consts, unsigned int n, double h, unsigned int substeps,
                         double *acc_out)
{
  for (unsigned int i = 0; i < n; i++) {
    /* the single-run core's plant (simcore.c: the one C copy of
     * hil_sim.plant.Plant's equations and RK4), per vehicle */
    twip_sim_plant_t k;
    double st[9];
    load_vehicle(consts, state, n, i, &k, st);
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
    store_vehicle(&k, st, yl, yr, n, i, state, y_act, acc_out);
  }
}

void twip_sim_plant_step_exact(double *state, const double *cmd, double *y_act,
                               const double *e_half, const double *e_full, const double *consts,
                               unsigned int n, double h, unsigned int substeps, double *acc_out)
{
  for (unsigned int i = 0; i < n; i++) {
    twip_sim_plant_t k;
    double st[9];
    load_vehicle(consts, state, n, i, &k, st);
    double yl = y_act[i], yr = y_act[n + i];
    const double cl = cmd[i], cr = cmd[n + i];
    const double eh = e_half[i], ef = e_full[i];
    if (!(ef > 0.0)) {
      /* no lag: the torques are the command, held (twip_sim_plant_step's arithmetic) */
      yl = cl;
      yr = cr;
      for (unsigned int s = 0; s < substeps; s++) {
        twip_sim_rk4(&k, st, yl + yr, yr - yl, h);
      }
    } else {
      for (unsigned int s = 0; s < substeps; s++) {
        /* y(t) = c + (y0 - c) exp(-t / lag) at the stage times 0, h/2, h */
        const double dl = yl - cl, dr = yr - cr;
        const double l1 = yl, r1 = yr;
        const double l2 = cl + dl * eh, r2 = cr + dr * eh;
        const double l4 = cl + dl * ef, r4 = cr + dr * ef;
        const double tv[3] = {l1 + r1, l2 + r2, l4 + r4};
        const double tw[3] = {r1 - l1, r2 - l2, r4 - l4};
        twip_sim_rk4_ts(&k, st, tv, tw, h);
        yl = l4;
        yr = r4;
      }
    }
    store_vehicle(&k, st, yl, yr, n, i, state, y_act, acc_out);
  }
}

void twip_sim_sense(unsigned int n, const double *state, const double *acc, const double *h_imu,
                    const double *g, const double *cpr, const double *k6, double *filt,
                    int filt_init, const double *lag, const double *scale, const double *off,
                    const float *noise, unsigned int noise_stride, const double *sig,
                    double *imu_lsb, double *enc)
{
  const double two_pi = 2.0 * 3.141592653589793;
  for (unsigned int i = 0; i < n; i++) {
    const double v = state[3 * n + i], w = state[4 * n + i];
    const double th = state[5 * n + i], thd = state[6 * n + i];
    const double vd = acc[i], wd = acc[n + i], thdd = acc[2 * n + i];
    const double s = sin(th), c = cos(th);
    const double h = h_imu[i], gi = g[i];
    double x[6];
    /* hil_sim.batch.specific_force and the body rates, numpy's operation order */
    x[0] = c * vd + h * (thdd - w * w * s * c) - gi * s;
    x[1] = v * w + h * (wd * s + 2.0 * w * c * thd);
    x[2] = s * vd - h * (w * w * s * s + thd * thd) + gi * c;
    x[3] = -w * s;
    x[4] = thd;
    x[5] = w * c;
    if (filt != 0) {
      for (unsigned int j = 0; j < 6; j++) {
        const unsigned int q = j * n + i;
        if (filt_init) {
          filt[q] = x[j];
        } else {
          filt[q] += lag[q] * (x[j] - filt[q]);
        }
        x[j] = filt[q] * scale[q] + off[q] + (double)noise[i * noise_stride + j] * sig[q];
      }
    }
    for (unsigned int j = 0; j < 6; j++) {
      imu_lsb[j * n + i] = x[j] * k6[j * n + i];
    }
    enc[i] = (state[7 * n + i] - th) * cpr[i] / two_pi;
    enc[n + i] = (state[8 * n + i] - th) * cpr[i] / two_pi;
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
