/* The world of hil_sim.world for n vehicles (see twip_sim.h): sensors,
 * actuators, faults, bumps and the plant, one struct per vehicle. Simulator
 * code (double precision), not firmware. */
#include <math.h>
#include <stdint.h>
#include <string.h>
#include "twip/twip.h"
#include "twip_sim.h"
#include "simcore.h"

static const double TWO_PI = 2.0 * 3.141592653589793;
static const double IMU_RATE_HZ = 1000.0;   /* the MPU-6050's internal sample clock */

/* ------------------------------------------------------------------ random */
static uint64_t splitmix64(uint64_t *x)
{
  uint64_t z = (*x += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

void twip_sim_rng_seed(twip_sim_rng_t *r, uint64_t seed, uint64_t stream)
{
  uint64_t x = seed * 0x9E3779B97F4A7C15ull ^ (stream + 1u) * 0xD1B54A32D192ED03ull;
  for (int i = 0; i < 4; i++) {
    r->s[i] = splitmix64(&x);
  }
  r->spare = 0.0;
  r->has_spare = 0;
}

static inline uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

static inline uint64_t next_u64(twip_sim_rng_t *r)
{
  uint64_t *s = r->s;
  const uint64_t out = rotl(s[1] * 5u, 7) * 9u;
  const uint64_t t = s[1] << 17;
  s[2] ^= s[0];
  s[3] ^= s[1];
  s[1] ^= s[2];
  s[0] ^= s[3];
  s[2] ^= t;
  s[3] = rotl(s[3], 45);
  return out;
}

double twip_sim_rng_uniform(twip_sim_rng_t *r)
{
  return (double)(next_u64(r) >> 11) * (1.0 / 9007199254740992.0);
}

double twip_sim_rng_normal(twip_sim_rng_t *r)
{
  /* Marsaglia's polar method: two normals per accepted pair, the second kept
   * for the next call (part of the stream's state) */
  if (r->has_spare) {
    r->has_spare = 0;
    return r->spare;
  }
  double u, v, s;
  do {
    u = 2.0 * twip_sim_rng_uniform(r) - 1.0;
    v = 2.0 * twip_sim_rng_uniform(r) - 1.0;
    s = u * u + v * v;
  } while (s >= 1.0 || s == 0.0);
  const double f = sqrt(-2.0 * log(s) / s);
  r->spare = v * f;
  r->has_spare = 1;
  return u * f;
}

static double clipped_normal(twip_sim_rng_t *r, double sigma, double limit)
{
  const double z = twip_sim_rng_normal(r) * sigma;
  return z > limit ? limit : (z < -limit ? -limit : z);
}

/* ------------------------------------------------------------------ init */
void twip_sim_vehicle_init(twip_sim_vehicle_t *v, uint64_t seed)
{
  twip_sim_rng_seed(&v->rng_unit, seed, 0u);
  twip_sim_rng_seed(&v->rng_imu, seed, 1u);
  twip_sim_rng_seed(&v->rng_uwb, seed, 2u);
  twip_sim_rng_seed(&v->rng_bump, seed, 3u);
  /* the unit's errors, always drawn in this order (a sigma of 0 gives 0) */
  const double deg = 3.141592653589793 / 180.0, g0 = 9.80665;
  static const double ao_lim_mg[3] = {50.0, 50.0, 80.0};
  for (int a = 0; a < 3; a++) {
    v->offset[3 + a] = clipped_normal(&v->rng_unit, v->gyro_bias_sigma_dps, 20.0) * deg;
  }
  for (int a = 0; a < 3; a++) {
    v->offset[a] = clipped_normal(&v->rng_unit, v->accel_offset_sigma_mg[a], ao_lim_mg[a])
        * 1e-3 * g0;
  }
  for (int s = 0; s < 2; s++) {           /* accel, gyro */
    for (int i = 0; i < 3; i++) {
      for (int j = 0; j < 3; j++) {
        v->matrix[s][3 * i + j] = i == j ? 1.0 + clipped_normal(&v->rng_unit, v->scale_sigma, 0.03)
                                         : clipped_normal(&v->rng_unit, v->cross_sigma, 0.02);
      }
    }
  }
  for (int j = 0; j < TWIP_SIM_N_ANCHORS; j++) {
    v->bias_m[j] = (2.0 * twip_sim_rng_uniform(&v->rng_unit) - 1.0) * v->bias_max_m;
    v->nlos_on[j] = 0;
    v->range_m[j] = 0.0;
  }
  /* section 5.11's draws, on streams of their own (4: UWB, 5: IMU) so that the
   * draws above are the same whatever these models do; each made whatever its
   * sigma (a sigma of 0 gives 0) */
  twip_sim_rng_seed(&v->rng_uwb_tc, seed, 4u);
  twip_sim_rng_seed(&v->rng_imu_tc, seed, 5u);
  twip_sim_isense_draw(v, seed);     /* stream 6: the current-sense channels */
  for (int j = 0; j < TWIP_SIM_N_ANCHORS; j++) {
    for (int a = 0; a < 3; a++) {
      v->survey_m[j][a] = twip_sim_rng_normal(&v->rng_uwb_tc) * v->survey_sigma_m;
    }
  }
  for (int j = 0; j < TWIP_SIM_N_ANCHORS; j++) {
    v->gm_bias_m[j] = twip_sim_rng_normal(&v->rng_uwb_tc) * v->gm_sigma_m;  /* stationary */
    v->shadow_on[j] = 0;
  }
  for (int a = 0; a < 3; a++) {
    v->misalign_rad[a] = clipped_normal(&v->rng_imu_tc, v->misalign_sigma_rad,
                                        3.0 * v->misalign_sigma_rad);
    v->gyro_rw[a] = 0.0;
  }
  if (v->misalign_rad[0] != 0.0 || v->misalign_rad[1] != 0.0 || v->misalign_rad[2] != 0.0) {
    /* the sensor frame is the body frame rotated by R = Rz(c) Ry(b) Rx(a): a body
     * vector x reads R^T x in the sensor's axes, so each matrix becomes M R^T */
    const double ca = cos(v->misalign_rad[0]), sa = sin(v->misalign_rad[0]);
    const double cb = cos(v->misalign_rad[1]), sb = sin(v->misalign_rad[1]);
    const double cc = cos(v->misalign_rad[2]), sc = sin(v->misalign_rad[2]);
    const double R[9] = {cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa,
                         sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa,
                         -sb, cb * sa, cb * ca};
    for (int s = 0; s < 2; s++) {
      double m[9];
      memcpy(m, v->matrix[s], sizeof m);
      for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
          /* (M R^T)_ij = sum_k M_ik R_jk */
          v->matrix[s][3 * i + j] = m[3 * i] * R[3 * j] + m[3 * i + 1] * R[3 * j + 1]
              + m[3 * i + 2] * R[3 * j + 2];
        }
      }
    }
  }
  v->rw_count = 0;
  v->vib_init = 0;
  v->jitter_s = 0.0;
  memset(v->emitted_slope, 0, sizeof v->emitted_slope);
  v->pose_head = 0;
  v->pose_init = 0;
  v->st_shadowed = v->st_shadow_dropped = 0;
  v->acc[0] = v->acc[1] = v->acc[2] = 0.0;
  v->fifo_head = 0;
  memset(v->fifo, 0, sizeof v->fifo);
  v->cmd_nm[0] = v->cmd_nm[1] = 0.0;
  v->y_nm[0] = v->y_nm[1] = 0.0;
  v->applied_nm[0] = v->applied_nm[1] = 0.0;
  v->max_applied_nm = 0.0;
  v->n_saturated = 0;
  twip_sim_motor_init(v);
  v->imu_init = 0;
  v->imu_sample = 0;
  v->hist_head = 0;
  memset(v->burst, 0, sizeof v->burst);
  v->n_glitches = 0;
  v->new_mask = v->corrupt_mask = 0u;
  v->st_ranges = v->st_dropped = v->st_fault_dropped = 0;
  v->st_nlos = v->st_outliers = v->st_fault_biased = 0;
  v->n_bumps = 0;
  v->cmode[0] = v->cmode[1] = TWIP_SIM_CM_STICK;
  memset(v->fn_n, 0, sizeof v->fn_n);
  v->fric_work_j = 0.0;
  v->n_slip_events = v->n_lift_events = 0;
  v->slip_ticks[0] = v->slip_ticks[1] = v->lift_ticks[0] = v->lift_ticks[1] = 0;
  v->max_slip_mps = 0.0;
  v->min_load_n = INFINITY;
  v->tick_offset = 0u;
  v->tick_held = 0u;
  v->tick_holding = 0;
  for (int f = 0; f < v->n_faults && f < TWIP_SIM_MAX_FAULTS; f++) {
    v->fault[f].fired = 0;
    v->fault[f].dv_mps = v->fault[f].dthd_radps = v->fault[f].dps_ns = 0.0;
    v->fault[f].t_fired_s = NAN;
  }
}

/* ------------------------------------------------------------------ faults */
static int span_active(const twip_sim_vehicle_t *v, int kind, double t)
{
  if (!(t == t)) {                /* NaN: before release */
    return 0;
  }
  for (int f = 0; f < v->n_faults; f++) {
    const twip_sim_fault_t *q = &v->fault[f];
    if (q->kind == kind && t >= q->t0_s && t < q->t1_s) {
      return 1;
    }
  }
  return 0;
}

/* ------------------------------------------------------------------ sensors */
static int16_t q16(double x)
{
  /* round half away from zero, saturate (hil_sim.sensors.to_int16) */
  const double r = x >= 0.0 ? floor(x + 0.5) : -floor(0.5 - x);
  if (r >= 32767.0) {
    return 32767;
  }
  if (r <= -32768.0) {
    return -32768;
  }
  return (int16_t)r;
}

static void put_burst(uint8_t *b, const int16_t *v7)
{
  for (int j = 0; j < 7; j++) {
    const uint16_t u = (uint16_t)v7[j];
    b[2 * j] = (uint8_t)(u >> 8);
    b[2 * j + 1] = (uint8_t)(u & 0xFFu);
  }
}

static void imu_sense(twip_sim_vehicle_t *v, double dt_s, int stuck)
{
  const double *st = v->state;
  const double vv = st[3], w = st[4], th = st[5], thd = st[6];
  const double vd = v->acc[0], wd = v->acc[1], thdd = v->acc[2];
  const double s = sin(th), c = cos(th);
  const double h = v->h_imu_m, gi = v->consts[TWIP_SIM_G];
  double x[6];
  /* specific force and body rates at the mount (docs/model.md section 5.2) */
  x[0] = c * vd + h * (thdd - w * w * s * c) - gi * s;
  x[1] = vv * w + h * (wd * s + 2.0 * w * c * thd);
  x[2] = s * vd - h * (w * w * s * s + thd * thd) + gi * c;
  x[3] = -w * s;
  x[4] = thd;
  x[5] = w * c;
  int16_t o[7];
  if (!v->imu_real) {
    /* the exact part: the signal now, quantised */
    for (int j = 0; j < 3; j++) {
      o[j] = q16(x[j] * v->lsb_per_unit[j]);
      o[4 + j] = q16(x[3 + j] * v->lsb_per_unit[3 + j]);
    }
    o[3] = v->temp_raw;
    if (!stuck) {
      put_burst(v->burst, o);
    }
    return;
  }
  if (!v->imu_init) {
    /* the filters start in steady state on the first input; the noise at its
     * stationary distribution */
    for (int k = 0; k < TWIP_SIM_IMU_HIST; k++) {
      memcpy(v->hist[k], x, sizeof x);
    }
    memcpy(v->filt, x, sizeof x);
    memcpy(v->x_prev, x, sizeof x);
    memcpy(v->emitted, x, sizeof x);
    for (int j = 0; j < 6; j++) {
      v->noise[j] = v->noise_sigma[j] * twip_sim_rng_normal(&v->rng_imu);
      v->noise_b[j] = v->noise_sigma[j] * sqrt(1.0 - v->noise_a[j] * v->noise_a[j]);
    }
    v->imu_init = 1;
  }
  /* the 1 kHz samples since the last tick: the input interpolated linearly,
   * the DLPF's delay line and first-order stage per sample */
  int n_smp = (int)floor(dt_s * IMU_RATE_HZ + 0.5);
  if (n_smp < 1) {
    n_smp = 1;
  }
  const long div1 = 1 + (long)v->smplrt_div;
  const int mask = TWIP_SIM_IMU_HIST - 1;
  const int jit = v->jitter_max_s > 0.0;
  int emitted_now = 0;
  /* the delay of each axis: whole samples i0 and the fraction fr */
  int i0[6];
  double fr[6];
  for (int j = 0; j < 6; j++) {
    const double d = v->filt_delay_smp[j];
    i0[j] = (int)floor(d);
    fr[j] = d - (double)i0[j];
  }
  for (int k = 1; k <= n_smp; k++) {
    const double f = (double)k / (double)n_smp;
    v->hist_head = (v->hist_head + 1) & mask;
    const int head = v->hist_head;
    double *hx = v->hist[head];
    for (int j = 0; j < 6; j++) {
      hx[j] = v->x_prev[j] + (x[j] - v->x_prev[j]) * f;
    }
    v->imu_sample++;
    const int emit = v->imu_sample % div1 == 0;
    if (jit && emit) {             /* this sample is read: keep its slope too */
      for (int j = 0; j < 6; j++) {
        const int a = (head - i0[j]) & mask;
        const int b = (a - 1) & mask;
        const double xd = v->hist[a][j] * (1.0 - fr[j]) + v->hist[b][j] * fr[j];
        const double f0 = v->filt[j];
        v->filt[j] += v->filt_alpha[j] * (xd - v->filt[j]);
        v->emitted_slope[j] = (v->filt[j] - f0) * IMU_RATE_HZ;
      }
    } else {
      for (int j = 0; j < 6; j++) {
        const int a = (head - i0[j]) & mask;
        const int b = (a - 1) & mask;
        const double xd = v->hist[a][j] * (1.0 - fr[j]) + v->hist[b][j] * fr[j];
        v->filt[j] += v->filt_alpha[j] * (xd - v->filt[j]);
      }
    }
    if (emit) {
      memcpy(v->emitted, v->filt, sizeof v->filt);
      emitted_now = 1;
    }
  }
  memcpy(v->x_prev, x, sizeof x);
  /* band-limited noise: AR(1) over the tick, drawn every tick */
  double nz[6];
  for (int j = 0; j < 6; j++) {
    v->noise[j] = v->noise_a[j] * v->noise[j] + v->noise_b[j] * twip_sim_rng_normal(&v->rng_imu);
    nz[j] = v->noise[j];
  }
  /* section 5.11: the gyro bias's random walk (a step every rw_every ticks), the
   * read-time offset of this tick, the vibration lines of the two wheels */
  if (++v->rw_count >= v->rw_every) {
    v->rw_count = 0;
    for (int a = 0; a < 3; a++) {
      v->gyro_rw[a] += v->gyro_rw_step * twip_sim_rng_normal(&v->rng_imu_tc);
    }
  }
  v->jitter_s = (2.0 * twip_sim_rng_uniform(&v->rng_imu_tc) - 1.0) * v->jitter_max_s;
  double extra[6] = {0.0, 0.0, 0.0, v->gyro_rw[0], v->gyro_rw[1], v->gyro_rw[2]};
  {
    const double psi[2] = {st[7] - th, st[8] - th};
    if (!v->vib_init) {
      v->wheel_psi_prev[0] = psi[0];
      v->wheel_psi_prev[1] = psi[1];
      v->vib_init = 1;
    }
    if (v->vib_accel_k != 0.0 || v->vib_gyro_k != 0.0) {
      for (int w2 = 0; w2 < 2; w2++) {
        /* the wheel's mean speed over the last tick, its angle now: lines at the
         * wheel's rotation frequency and twice it */
        const double spd = fabs(psi[w2] - v->wheel_psi_prev[w2]) / dt_s;
        const double s1 = sin(psi[w2]), c1 = cos(psi[w2]);
        const double ls = s1 + v->vib_h2 * 2.0 * s1 * c1;
        const double lc = c1 + v->vib_h2 * (c1 * c1 - s1 * s1);
        extra[0] += v->vib_accel_k * spd * ls;
        extra[2] += v->vib_accel_k * spd * lc;
        extra[4] += v->vib_gyro_k * spd * ls;
      }
    }
    v->wheel_psi_prev[0] = psi[0];
    v->wheel_psi_prev[1] = psi[1];
  }
  if (stuck || !emitted_now) {      /* the data registers keep their contents (a
                                     * frozen part, or no new sample this tick) */
    return;
  }
  double ej[6];
  const double *eb = v->emitted;
  if (jit) {                        /* the signal at the read time t + jitter */
    for (int j = 0; j < 6; j++) {
      ej[j] = v->emitted[j] + v->jitter_s * v->emitted_slope[j];
    }
    eb = ej;
  }
  for (int s3 = 0; s3 < 2; s3++) {
    const double *m = v->matrix[s3];
    const double *e = eb + 3 * s3;
    for (int i = 0; i < 3; i++) {
      const int q = 3 * s3 + i;
      const double y = m[3 * i] * e[0] + m[3 * i + 1] * e[1] + m[3 * i + 2] * e[2];
      o[s3 == 0 ? i : 4 + i] = q16((y + v->offset[q] + nz[q] + extra[q]) * v->lsb_per_unit[q]);
    }
  }
  o[3] = v->temp_raw;
  put_burst(v->burst, o);
}

static void encoders_sense(twip_sim_vehicle_t *v, double t, uint16_t *el, uint16_t *er)
{
  const double th = v->state[5];
  int64_t cl = (int64_t)floor((v->state[7] - th) * v->cpr / TWO_PI);
  int64_t cr = (int64_t)floor((v->state[8] - th) * v->cpr / TWO_PI);
  if (t == t) {
    int glitch = 0;
    for (int f = 0; f < v->n_faults; f++) {
      twip_sim_fault_t *q = &v->fault[f];
      if (q->kind == TWIP_SIM_F_ENC_GLITCH && !q->fired && t >= q->t0_s - 1e-9) {
        q->fired = 1;
        q->t_fired_s = t;
        glitch |= q->arg;
      }
    }
    if (glitch & 1) {
      cl += (int64_t)v->glitch_counts;
    }
    if (glitch & 2) {
      cr += (int64_t)v->glitch_counts;
    }
    if (glitch) {
      v->n_glitches++;
    }
  }
  *el = (uint16_t)((uint64_t)cl & 0xFFFFu);
  *er = (uint16_t)((uint64_t)cr & 0xFFFFu);
}

/* Does the body's shadow cylinder (docs/model.md section 5.11) cut the segment
 * from the tag to the anchor? q: the anchor relative to the axle midpoint;
 * xb, yb, zb: the body's axes. In the body's frame the cylinder's axis is the
 * line (-back, 0, z), 0 <= z <= top, of radius rho; the tag is at (0, 0, h_tag). */
static int body_blocks(const twip_sim_vehicle_t *v, const double *q, const double *xb,
                       const double *yb, const double *zb)
{
  const double rho = v->body_radius_m, c = v->body_back_m, top = v->body_top_m;
  /* the segment P + t (Q - P), t in [0, 1], in coordinates centred on the axis */
  const double px = c, py = 0.0, pz = v->h_tag_m;
  const double dx = q[0] * xb[0] + q[1] * xb[1] + q[2] * xb[2] + c - px;
  const double dy = q[0] * yb[0] + q[1] * yb[1] + q[2] * yb[2] - py;
  const double dz = q[0] * zb[0] + q[1] * zb[1] + q[2] * zb[2] - pz;
  double lo = 0.0, hi = 1.0;
  /* inside the radius: a t^2 + b t + c0 <= 0 */
  const double a = dx * dx + dy * dy, b = 2.0 * (px * dx + py * dy);
  const double c0 = px * px + py * py - rho * rho;
  if (a > 0.0) {
    const double disc = b * b - 4.0 * a * c0;
    if (disc <= 0.0) {
      return 0;
    }
    const double sq = sqrt(disc);
    lo = fmax(lo, (-b - sq) / (2.0 * a));
    hi = fmin(hi, (-b + sq) / (2.0 * a));
  } else if (c0 > 0.0) {
    return 0;
  }
  /* between the axle's plane and the top: 0 <= pz + t dz <= top */
  if (dz != 0.0) {
    const double t0 = -pz / dz, t1 = (top - pz) / dz;
    lo = fmax(lo, fmin(t0, t1));
    hi = fmin(hi, fmax(t0, t1));
  } else if (pz < 0.0 || pz > top) {
    return 0;
  }
  return lo < hi;
}

static void uwb_sense(twip_sim_vehicle_t *v, uint32_t tick, double t)
{
  v->new_mask = 0u;
  v->corrupt_mask = 0u;
  const int lat = v->uwb_real && v->latency_ticks > 0.0;
  const int hmask = TWIP_SIM_TAG_HIST - 1;
  if (lat) {                        /* the pose history, every tick */
    const double *s0 = v->state;
    if (!v->pose_init) {
      for (int k = 0; k < TWIP_SIM_TAG_HIST; k++) {
        v->pose_hist[k][0] = s0[0];
        v->pose_hist[k][1] = s0[1];
        v->pose_hist[k][2] = s0[2];
        v->pose_hist[k][3] = s0[5];
      }
      v->pose_init = 1;
    }
    v->pose_head = (v->pose_head + 1) & hmask;
    double *ph = v->pose_hist[v->pose_head];
    ph[0] = s0[0];
    ph[1] = s0[1];
    ph[2] = s0[2];
    ph[3] = s0[5];
  }
  int due[TWIP_SIM_N_ANCHORS], any = 0;
  for (int j = 0; j < TWIP_SIM_N_ANCHORS; j++) {
    const long ph = v->phase_ticks[j];
    due[j] = (long)tick >= ph && ((long)tick - ph) % v->period_ticks == 0;
    any |= due[j];
  }
  if (!any) {
    return;
  }
  /* the pose the ranges see: now, or latency_ticks ago (linear between ticks) */
  double pose[4] = {v->state[0], v->state[1], v->state[2], v->state[5]};
  if (lat) {
    const int i0 = (int)floor(v->latency_ticks);
    const double fr = v->latency_ticks - (double)i0;
    const double *pa = v->pose_hist[(v->pose_head - i0) & hmask];
    const double *pb = v->pose_hist[(v->pose_head - i0 - 1) & hmask];
    for (int k = 0; k < 4; k++) {
      pose[k] = pa[k] + (pb[k] - pa[k]) * fr;
    }
  }
  const double th = pose[3];
  const double sth = sin(th), cth = cos(th), sdl = sin(pose[2]), cdl = cos(pose[2]);
  const double hs = v->h_tag_m * sth;
  const double px = pose[0] + hs * cdl;
  const double py = pose[1] + hs * sdl;
  const double pz = v->consts[TWIP_SIM_R] + v->h_tag_m * cth;
  const int shadow = v->uwb_real && v->body_radius_m > 0.0;
  const double xb[3] = {cth * cdl, cth * sdl, -sth}, yb[3] = {-sdl, cdl, 0.0};
  const double zb[3] = {sth * cdl, sth * sdl, cth};
  const int drop_f = span_active(v, TWIP_SIM_F_UWB_DROPOUT, t);
  double fbias[TWIP_SIM_N_ANCHORS] = {0.0, 0.0, 0.0, 0.0};
  if (t == t) {
    for (int f = 0; f < v->n_faults; f++) {
      const twip_sim_fault_t *q = &v->fault[f];
      if (q->kind == TWIP_SIM_F_UWB_NLOS && t >= q->t0_s && t < q->t1_s && q->arg >= 0
          && q->arg < TWIP_SIM_N_ANCHORS) {
        fbias[q->arg] += q->value;
      }
    }
  }
  const double p_exit = 1.0 / v->nlos_len;
  for (int j = 0; j < TWIP_SIM_N_ANCHORS; j++) {
    if (!due[j]) {
      continue;
    }
    /* the anchor where it really is: the surveyed position the firmware knows
     * plus the survey error (0 in the paper profile) */
    double an[3];
    for (int a = 0; a < 3; a++) {
      an[a] = v->anchor_m[j][a] + (v->uwb_real ? v->survey_m[j][a] : 0.0);
    }
    const double d = sqrt((px - an[0]) * (px - an[0]) + (py - an[1]) * (py - an[1])
                          + (pz - an[2]) * (pz - an[2]));
    double r = d;
    int corrupt = 0;
    if (v->uwb_real) {
      /* every draw happens whatever the faults do (a fault does not shift the
       * noise of the rest of the run) */
      twip_sim_rng_t *g = &v->rng_uwb;
      const double u_drop = twip_sim_rng_uniform(g);
      const double u_nlos = twip_sim_rng_uniform(g);
      const double e_nlos = -v->nlos_mean_m * log1p(-twip_sim_rng_uniform(g));
      const double u_out = twip_sim_rng_uniform(g);
      const double e_out = (2.0 * twip_sim_rng_uniform(g) - 1.0) * v->outlier_m;
      const double noise = twip_sim_rng_normal(g) * v->sigma_m;
      v->nlos_on[j] = v->nlos_on[j] ? (u_nlos >= p_exit) : (u_nlos < v->nlos_p);
      /* section 5.11's draws (stream 4), also whatever is used: the Gauss-Markov
       * step, the shadowed range's dropout and extra path */
      twip_sim_rng_t *g4 = &v->rng_uwb_tc;
      const double w_gm = twip_sim_rng_normal(g4);
      const double u_sdrop = twip_sim_rng_uniform(g4);
      const double e_shadow = -v->shadow_mean_m * log1p(-twip_sim_rng_uniform(g4));
      v->gm_bias_m[j] = v->gm_a * v->gm_bias_m[j]
          + v->gm_sigma_m * sqrt(1.0 - v->gm_a * v->gm_a) * w_gm;
      if (shadow) {
        const double q[3] = {an[0] - pose[0], an[1] - pose[1], an[2] - v->consts[TWIP_SIM_R]};
        v->shadow_on[j] = body_blocks(v, q, xb, yb, zb);
      }
      if (drop_f) {
        v->st_fault_dropped++;
        continue;
      }
      if (u_drop < v->dropout_p) {
        v->st_dropped++;
        continue;
      }
      if (v->shadow_on[j] && u_sdrop < v->shadow_drop_p) {
        v->st_shadow_dropped++;
        continue;
      }
      r = d + v->bias_m[j] + v->sig_bias_m * log10((d > 0.1 ? d : 0.1) / v->sig_ref_m) + noise
          + v->gm_bias_m[j];
      if (v->shadow_on[j]) {
        r += e_shadow;
        v->st_shadowed++;
        corrupt = 1;
      }
      if (v->nlos_on[j]) {
        r += e_nlos;
        v->st_nlos++;
        corrupt = 1;
      }
      if (u_out < v->outlier_p) {
        r += e_out;
        v->st_outliers++;
        corrupt = 1;
      }
    } else if (drop_f) {
      v->st_fault_dropped++;
      continue;
    }
    if (fbias[j] > 0.0) {
      r += fbias[j];
      v->st_fault_biased++;
      corrupt = 1;
    }
    if (v->uwb_real && r < 0.0) {
      r = 0.0;
    }
    v->st_ranges++;
    v->range_m[j] = r;
    v->new_mask |= (uint8_t)(1u << j);
    if (corrupt) {
      v->corrupt_mask |= (uint8_t)(1u << j);
    }
  }
}

/* The board's tick number at the rig's tick `tick`: tick0 + tick + the
 * tick-jumps fired by now (each once, N ticks, modulo 2^32), held at its value
 * while a tick-stall lasts. */
static uint32_t board_tick(twip_sim_vehicle_t *q, uint32_t tick, double t)
{
  if (t == t) {
    for (int f = 0; f < q->n_faults; f++) {
      twip_sim_fault_t *fq = &q->fault[f];
      if (fq->kind == TWIP_SIM_F_TICK_JUMP && !fq->fired && t >= fq->t0_s - 1e-9) {
        fq->fired = 1;
        fq->t_fired_s = t;
        q->tick_offset += (uint32_t)(int64_t)fq->value;
      }
    }
  }
  const uint32_t b = q->tick0 + tick + q->tick_offset;
  if (span_active(q, TWIP_SIM_F_TICK_STALL, t)) {
    if (!q->tick_holding) {
      q->tick_holding = 1;
      q->tick_held = b;
    }
    return q->tick_held;
  }
  q->tick_holding = 0;
  return b;
}

void twip_sim_world_sense(twip_sim_vehicle_t *v, unsigned int n, uint32_t tick, double t_run_s,
                          double dt_s, twip_inputs_t *in)
{
  for (unsigned int i = 0; i < n; i++) {
    twip_sim_vehicle_t *q = &v[i];
    twip_inputs_t *p = &in[i];
    memcpy(q->state_tick, q->state, sizeof q->state);
    imu_sense(q, dt_s, span_active(q, TWIP_SIM_F_IMU_STUCK, t_run_s));
    uint16_t el, er;
    encoders_sense(q, t_run_s, &el, &er);
    uwb_sense(q, tick, t_run_s);
    p->tick = board_tick(q, tick, t_run_s);
    p->imu_ok = 1u;
    memcpy(p->imu_burst, q->burst, 14);
    p->enc_left = el;
    p->enc_right = er;
    p->uwb_new_mask = q->new_mask;
    /* the battery ADC (gearmotor world; the ideal torque actuator has no battery) */
    p->adc_vbat_raw = q->motor_model ? twip_sim_adc_vbat(q) : 0u;
    p->adc_vbat_valid = q->motor_model ? 1u : 0u;
    /* the motor current-sense ADC (gearmotor world): the last substep's current */
    if (q->motor_model) {
      for (int k = 0; k < 2; k++) {
        const double z = q->is_noise_lsb > 0.0 ? q->is_noise_lsb * twip_sim_rng_normal(&q->rng_isense)
                                               : 0.0;
        p->adc_cur_raw[k] = twip_sim_adc_isense(q, k, q->mot_i_a[k], z);
      }
      p->adc_cur_valid = 1u;
    } else {
      p->adc_cur_raw[0] = p->adc_cur_raw[1] = 0u;
      p->adc_cur_valid = 0u;
    }
    if (q->new_mask != 0u) {
      for (unsigned int j = 0; j < TWIP_SIM_N_ANCHORS; j++) {
        p->uwb_range_m[j] = (float)q->range_m[j];
      }
    }
  }
}

/* ------------------------------------------------------------------ actuators, plant */
/* the rotors in the plant: each engaged gear train's J_m (the contact model
 * with the gearmotors only; docs/model.md section 1.8) */
static void set_rotors(const twip_sim_vehicle_t *v, twip_sim_plant_t *k)
{
  const int on = k->full && v->motor_model && v->mot_rotor_in_plant;
  for (int i = 0; i < 2; i++) {
    k->jm[i] = on && v->mot_engaged[i] ? v->mot_jm_kgm2 : 0.0;
  }
}

static void load_plant(const twip_sim_vehicle_t *v, twip_sim_plant_t *k)
{
  const double *c = v->consts;
  k->l_m = c[TWIP_SIM_L];
  k->r_m = c[TWIP_SIM_R];
  k->d_m = c[TWIP_SIM_D];
  k->g_mps2 = c[TWIP_SIM_G];
  k->P = c[TWIP_SIM_P];
  k->Q = c[TWIP_SIM_Q];
  k->alpha = c[TWIP_SIM_ALPHA];
  k->PQ = c[TWIP_SIM_PQ];
  k->ml = c[TWIP_SIM_ML];
  k->ml2 = c[TWIP_SIM_ML2];
  k->m2l2 = c[TWIP_SIM_M2L2];
  k->full = c[TWIP_SIM_MODEL] != 0.0;
  const double *cc = v->cconsts;
  k->m_kg = cc[TWIP_SIM_C_M];
  k->q0 = cc[TWIP_SIM_C_Q0];
  k->i0 = cc[TWIP_SIM_C_I0];
  k->jw = cc[TWIP_SIM_C_JW];
  k->mw2r = cc[TWIP_SIM_C_MW2R];
  k->mu = cc[TWIP_SIM_C_MU];
  k->rw[0] = cc[TWIP_SIM_C_RL];
  k->rw[1] = cc[TWIP_SIM_C_RR];
  set_rotors(v, k);
}

int twip_sim_contact_acc(const twip_sim_vehicle_t *v, const double *x, double tl, double tr,
                         const int *mode, double *acc, double *fn)
{
  twip_sim_plant_t k;
  load_plant(v, &k);
  if (!k.full) {
    return 0;
  }
  return twip_sim_acc_contact(&k, x, tl, tr, mode, acc, fn);
}

/* the spin rate of each rolling wheel from the ground speed (the paper's
 * model: both, always; the contact model: the wheels that stick) */
static void sync_spin(twip_sim_vehicle_t *v, const twip_sim_plant_t *k)
{
  double *s = v->state;
  for (int i = 0; i < 2; i++) {
    if (!k->full) {
      s[9 + i] = (s[3] + (i ? k->d_m : -k->d_m) * s[4]) / k->r_m;
    } else if (v->cmode[i] == TWIP_SIM_CM_STICK) {
      s[9 + i] = (s[3] + (i ? k->d_m : -k->d_m) * s[4]) / k->rw[i];
    }
  }
}

/* one plant step of h: the paper's equations (twip_sim_rk4_ts, the torques as
 * tau_v, tau_w) or the full model with the contact (twip_sim_contact_step, per
 * wheel); torques at the step's start, middle and end */
static void plant_step(twip_sim_vehicle_t *v, const twip_sim_plant_t *k, const double *tl,
                       const double *tr, double h)
{
  if (!k->full) {
    const double tv[3] = {tl[0] + tr[0], tl[1] + tr[1], tl[2] + tr[2]};
    const double tw[3] = {tr[0] - tl[0], tr[1] - tl[1], tr[2] - tl[2]};
    twip_sim_rk4_ts(k, v->state, tv, tw, h);
    return;
  }
  long ev[2] = {0, 0};
  twip_sim_contact_step(k, v->state, v->cmode, tl, tr, h, &v->fric_work_j, ev);
  v->n_slip_events += ev[0];
  v->n_lift_events += ev[1];
}

static void push(twip_sim_vehicle_t *v, double impulse_ns, double *dv, double *dthd, double *dps)
{
  /* a horizontal impulse at the CoM (docs/model.md section 5.6) */
  const double *c = v->consts;
  double P = c[TWIP_SIM_P], Q = c[TWIP_SIM_Q];
  const double m = c[TWIP_SIM_M], l = c[TWIP_SIM_L];
  const double cs = cos(v->state[5]);
  double m12 = m * l * cs;
  {
    /* the engaged rotors turn with their (rolling) wheels relative to the body:
     * J_m / r^2 more mass forward, J_m more pitch inertia, -J_m / r coupling */
    twip_sim_plant_t kr;
    load_plant(v, &kr);
    for (int i = 0; i < 2; i++) {
      if (kr.jm[i] > 0.0) {
        const double ri = kr.rw[i];
        Q += kr.jm[i] / (ri * ri);
        P += kr.jm[i];
        m12 -= kr.jm[i] / ri;
      }
    }
  }
  const double det = Q * P - m12 * m12;
  const double b1 = impulse_ns, b2 = impulse_ns * l * cs;
  const double p0 = Q * v->state[3] + m12 * v->state[6];
  *dv = (P * b1 - m12 * b2) / det;
  *dthd = (-m12 * b1 + Q * b2) / det;
  v->state[3] += *dv;
  v->state[6] += *dthd;
  *dps = (Q * v->state[3] + m12 * v->state[6]) - p0;
  twip_sim_plant_t k;
  load_plant(v, &k);
  sync_spin(v, &k);
}

unsigned int twip_sim_world_act(twip_sim_vehicle_t *v, unsigned int n, const twip_outputs_t *out,
                                int released, double t_run_s, double dt_s, unsigned int substeps,
                                double h_s, int lag_exact, double fell_rad)
{
  unsigned int fallen = 0;
  if (!released) {
    return 0;
  }
  for (unsigned int i = 0; i < n; i++) {
    twip_sim_vehicle_t *q = &v[i];
    /* clamp (the driver's current limit); a non-finite command drives nothing */
    double tl = (double)out[i].tau_left_nm, tr = (double)out[i].tau_right_nm;
    if (!isfinite(tl)) {
      tl = 0.0;
    }
    if (!isfinite(tr)) {
      tr = 0.0;
    }
    const double lim = q->tau_max_nm;
    const double cl = fmin(fmax(tl, -lim), lim), cr = fmin(fmax(tr, -lim), lim);
    if (cl != tl || cr != tr) {
      q->n_saturated++;
    }
    /* the computation delay: the command of tick k acts from tick k + delay */
    if (q->delay_ticks > 0) {
      double *slot = q->fifo[q->fifo_head];
      q->cmd_nm[0] = slot[0];
      q->cmd_nm[1] = slot[1];
      slot[0] = cl;
      slot[1] = cr;
      q->fifo_head = (q->fifo_head + 1) % q->delay_ticks;
    } else {
      q->cmd_nm[0] = cl;
      q->cmd_nm[1] = cr;
    }
    if (q->motor_model) {
      /* the duties through the same computation delay, then the H-bridges */
      double dl = (double)out[i].duty_left, dr = (double)out[i].duty_right;
      dl = isfinite(dl) ? dl : 0.0;
      dr = isfinite(dr) ? dr : 0.0;
      if (q->delay_ticks > 0) {
        double *slot = q->fifo_duty[q->fifo_head == 0 ? q->delay_ticks - 1 : q->fifo_head - 1];
        q->duty_cmd[0] = slot[0];
        q->duty_cmd[1] = slot[1];
        slot[0] = dl;
        slot[1] = dr;
      } else {
        q->duty_cmd[0] = dl;
        q->duty_cmd[1] = dr;
      }
      for (int k = 0; k < 2; k++) {
        q->duty_eff[k] = twip_sim_hbridge(q, q->duty_cmd[k]);
        const double ad = fabs(q->duty_cmd[k]);
        q->max_abs_duty = ad > q->max_abs_duty ? ad : q->max_abs_duty;
      }
    }
    /* pushes due, then the floor's bumps */
    for (int f = 0; f < q->n_faults; f++) {
      twip_sim_fault_t *fq = &q->fault[f];
      if (fq->kind == TWIP_SIM_F_PUSH && !fq->fired && t_run_s >= fq->t0_s - 1e-9) {
        fq->fired = 1;
        fq->t_fired_s = t_run_s;
        push(q, fq->value, &fq->dv_mps, &fq->dthd_radps, &fq->dps_ns);
      }
    }
    if (q->bump_rate_hz > 0.0 && q->bump_sigma_ns > 0.0) {
      const double u = twip_sim_rng_uniform(&q->rng_bump);
      const double z = twip_sim_rng_normal(&q->rng_bump);
      if (u < 1.0 - exp(-q->bump_rate_hz * dt_s)) {
        double a, b, c;
        push(q, z * q->bump_sigma_ns, &a, &b, &c);
        q->n_bumps++;
      }
    }
    /* the plant over the tick, the motor lag per substep */
    twip_sim_plant_t k;
    load_plant(q, &k);
    double *s = q->state;
    double yl = q->y_nm[0], yr = q->y_nm[1];
    const double ccl = q->cmd_nm[0], ccr = q->cmd_nm[1];
    double mx = q->max_applied_nm;
    if (q->motor_model) {
      /* the gearmotors per substep, from the state at its start */
      for (unsigned int j = 0; j < substeps; j++) {
        double tq[2];
        twip_sim_motor_step(q, h_s, tq);
        set_rotors(q, &k);
        yl = tq[0];
        yr = tq[1];
        double im[2] = {0.0, 0.0};
        if (q->mot_rotor_in_plant) {
          twip_sim_motor_impact(q, h_s, im);
        }
        const double pl = yl + im[0], pr = yr + im[1];
        const double tl3[3] = {pl, pl, pl}, tr3[3] = {pr, pr, pr};
        plant_step(q, &k, tl3, tr3, h_s);
        const double m = fmax(fabs(yl), fabs(yr));
        mx = m > mx ? m : mx;
      }
    } else if (!(q->lag_s > 0.0)) {
      yl = ccl;
      yr = ccr;
      const double tl3[3] = {yl, yl, yl}, tr3[3] = {yr, yr, yr};
      for (unsigned int j = 0; j < substeps; j++) {
        plant_step(q, &k, tl3, tr3, h_s);
      }
      const double m = fmax(fabs(yl), fabs(yr));
      mx = m > mx ? m : mx;
    } else if (lag_exact) {
      const double eh = exp(-0.5 * h_s / q->lag_s), ef = exp(-h_s / q->lag_s);
      for (unsigned int j = 0; j < substeps; j++) {
        const double dl = yl - ccl, dr = yr - ccr;
        const double l2 = ccl + dl * eh, r2 = ccr + dr * eh;
        const double l4 = ccl + dl * ef, r4 = ccr + dr * ef;
        const double tl3[3] = {yl, l2, l4}, tr3[3] = {yr, r2, r4};
        plant_step(q, &k, tl3, tr3, h_s);
        yl = l4;
        yr = r4;
        const double m = fmax(fabs(yl), fabs(yr));
        mx = m > mx ? m : mx;
      }
    } else {
      const double a = 1.0 - exp(-h_s / q->lag_s);
      for (unsigned int j = 0; j < substeps; j++) {
        yl = yl + a * (ccl - yl);
        yr = yr + a * (ccr - yr);
        const double tl3[3] = {yl, yl, yl}, tr3[3] = {yr, yr, yr};
        plant_step(q, &k, tl3, tr3, h_s);
        const double m = fmax(fabs(yl), fabs(yr));
        mx = m > mx ? m : mx;
      }
    }
    q->max_applied_nm = mx;
    q->y_nm[0] = yl;
    q->y_nm[1] = yr;
    q->applied_nm[0] = yl;
    q->applied_nm[1] = yr;
    if (!k.full) {
      twip_sim_acc(&k, s[3], s[4], s[5], s[6], yl + yr, yr - yl, q->acc);
      sync_spin(q, &k);
    } else {
      double a5[5];
      const double xs[6] = {s[3], s[4], s[5], s[6], s[9], s[10]};
      twip_sim_acc_contact(&k, xs, yl, yr, q->cmode, a5, q->fn_n);
      q->acc[0] = a5[0];
      q->acc[1] = a5[1];
      q->acc[2] = a5[2];
      for (int w = 0; w < 2; w++) {
        const int md = q->cmode[w];
        q->slip_ticks[w] += md == TWIP_SIM_CM_SLIP_POS || md == TWIP_SIM_CM_SLIP_NEG;
        q->lift_ticks[w] += md == TWIP_SIM_CM_OFF;
        const double u = fabs(k.rw[w] * s[9 + w] - (s[3] + (w ? k.d_m : -k.d_m) * s[4]));
        q->max_slip_mps = u > q->max_slip_mps ? u : q->max_slip_mps;
        q->min_load_n = q->fn_n[2 + w] < q->min_load_n ? q->fn_n[2 + w] : q->min_load_n;
      }
    }
    fallen += fabs(s[5]) > fell_rad;
  }
  return fallen;
}

void twip_sim_log_rows(const twip_sim_vehicle_t *v, const twip_fw_t *fws,
                       const twip_outputs_t *out, unsigned int n, int released,
                       const int32_t *fields, unsigned int nf, double *dst,
                       unsigned int j)
{
  /* the firmware's log record is needed unless every field is the world's or
   * an output's */
  int need_log = 0;
  for (unsigned int m = 0; m < nf; m++) {
    const int f = fields[m];
    need_log |= (f >= TWIP_SIM_LOG_EST_X_M && f <= TWIP_SIM_LOG_W_D_RADPS)
        || (f >= TWIP_SIM_LOG_FW_UWB_ACCEPTED && f <= TWIP_SIM_LOG_GATED3)
        || (f >= TWIP_SIM_LOG_FW_TC_EVENTS && f <= TWIP_SIM_LOG_FW_TC_SLIP_R_MPS);
  }
  for (unsigned int i = 0; i < n; i++) {
    const twip_sim_vehicle_t *q = &v[i];
    const twip_outputs_t *o = &out[i];
    twip_log_t lg;
    if (need_log) {
      (void)twip_get_log(&fws[i], &lg);
    }
    const int pos_ok = (o->flags & TWIP_FLAG_POS_INIT) != 0u;
    const int ref_ok = released && o->mode == TWIP_MODE_TRACK;
    for (unsigned int m = 0; m < nf; m++) {
      const int f = fields[m];
      double x;
      if (f <= TWIP_SIM_LOG_PHI_R_RAD) {
        x = q->state_tick[f];
      } else {
        switch (f) {
        case TWIP_SIM_LOG_DELTA_RAD:
          x = atan2(sin(q->state_tick[2]), cos(q->state_tick[2]));
          break;
        case TWIP_SIM_LOG_TAU_L_APPLIED_NM: x = q->applied_nm[0]; break;
        case TWIP_SIM_LOG_TAU_R_APPLIED_NM: x = q->applied_nm[1]; break;
        case TWIP_SIM_LOG_UWB_NEW_MASK: x = (double)q->new_mask; break;
        case TWIP_SIM_LOG_UWB_CORRUPT_MASK: x = (double)q->corrupt_mask; break;
        case TWIP_SIM_LOG_EST_X_M: x = pos_ok ? (double)lg.state.x_m : NAN; break;
        case TWIP_SIM_LOG_EST_Y_M: x = pos_ok ? (double)lg.state.y_m : NAN; break;
        case TWIP_SIM_LOG_EST_DELTA_RAD: x = (double)lg.state.delta_rad; break;
        case TWIP_SIM_LOG_EST_V_MPS: x = (double)lg.state.v_mps; break;
        case TWIP_SIM_LOG_EST_W_RADPS: x = (double)lg.state.w_radps; break;
        case TWIP_SIM_LOG_EST_THETA_RAD: x = (double)lg.state.theta_rad; break;
        case TWIP_SIM_LOG_EST_THETA_RATE_RADPS: x = (double)lg.state.theta_rate_radps; break;
        case TWIP_SIM_LOG_REF_X_M: x = ref_ok ? (double)lg.ref.x_m : NAN; break;
        case TWIP_SIM_LOG_REF_Y_M: x = ref_ok ? (double)lg.ref.y_m : NAN; break;
        case TWIP_SIM_LOG_REF_DELTA_RAD: x = ref_ok ? (double)lg.ref.delta_rad : NAN; break;
        case TWIP_SIM_LOG_REF_V_MPS: x = ref_ok ? (double)lg.ref.v_mps : NAN; break;
        case TWIP_SIM_LOG_REF_W_RADPS: x = ref_ok ? (double)lg.ref.w_radps : NAN; break;
        case TWIP_SIM_LOG_S1: x = (double)lg.ctrl.s1_radps; break;
        case TWIP_SIM_LOG_S2: x = (double)lg.ctrl.s2_radps; break;
        case TWIP_SIM_LOG_V_D_MPS: x = (double)lg.ctrl.v_d_mps; break;
        case TWIP_SIM_LOG_W_D_RADPS: x = (double)lg.ctrl.w_d_radps; break;
        case TWIP_SIM_LOG_TAU_L_NM: x = (double)o->tau_left_nm; break;
        case TWIP_SIM_LOG_TAU_R_NM: x = (double)o->tau_right_nm; break;
        case TWIP_SIM_LOG_MODE: x = (double)o->mode; break;
        case TWIP_SIM_LOG_FLAGS: x = (double)o->flags; break;
        case TWIP_SIM_LOG_FW_UWB_ACCEPTED:
        case TWIP_SIM_LOG_FW_UWB_REJECTED: {
          const uint32_t *c = f == TWIP_SIM_LOG_FW_UWB_ACCEPTED ? lg.uwb_accepted : lg.uwb_rejected;
          x = 0.0;
          for (int a = 0; a < TWIP_UWB_N_ANCHORS; a++) {
            x += (double)c[a];
          }
          break;
        }
        case TWIP_SIM_LOG_FW_RANGE_ACCEPTED: x = (double)lg.est_range_accepted; break;
        case TWIP_SIM_LOG_FW_RANGE_GATED: x = (double)lg.est_range_gated; break;
        case TWIP_SIM_LOG_SLIP_L_MPS:
        case TWIP_SIM_LOG_SLIP_R_MPS: {
          const int w = f - TWIP_SIM_LOG_SLIP_L_MPS;
          const double *st = q->state_tick;
          const double rw = q->consts[TWIP_SIM_MODEL] != 0.0 ? q->cconsts[TWIP_SIM_C_RL + w]
                                                            : q->consts[TWIP_SIM_R];
          const double d = q->consts[TWIP_SIM_D];
          x = rw * st[9 + w] - (st[3] + (w ? d : -d) * st[4]);
          break;
        }
        case TWIP_SIM_LOG_FW_TC_EVENTS: x = (double)lg.tc_events; break;
        case TWIP_SIM_LOG_FW_TC_GAIN_L: x = (double)lg.tc_gain[0]; break;
        case TWIP_SIM_LOG_FW_TC_GAIN_R: x = (double)lg.tc_gain[1]; break;
        case TWIP_SIM_LOG_FW_TC_SLIP_L_MPS: x = (double)lg.tc_slip_mps[0]; break;
        case TWIP_SIM_LOG_FW_TC_SLIP_R_MPS: x = (double)lg.tc_slip_mps[1]; break;
        case TWIP_SIM_LOG_LOAD_L_N: x = q->fn_n[2]; break;
        case TWIP_SIM_LOG_LOAD_R_N: x = q->fn_n[3]; break;
        case TWIP_SIM_LOG_CONTACT: {
          int b = 0;
          for (int w = 0; w < 2; w++) {
            const int md = q->cmode[w];
            b |= (md == TWIP_SIM_CM_SLIP_POS || md == TWIP_SIM_CM_SLIP_NEG) ? (1 << w) : 0;
            b |= md == TWIP_SIM_CM_OFF ? (4 << w) : 0;
          }
          x = (double)b;
          break;
        }
        case TWIP_SIM_LOG_DUTY_L: x = (double)o->duty_left; break;
        case TWIP_SIM_LOG_DUTY_R: x = (double)o->duty_right; break;
        case TWIP_SIM_LOG_I_L_A: x = q->motor_model ? q->mot_i_a[0] : NAN; break;
        case TWIP_SIM_LOG_I_R_A: x = q->motor_model ? q->mot_i_a[1] : NAN; break;
        case TWIP_SIM_LOG_VBATT_V: x = q->motor_model ? q->batt_v : NAN; break;
        default: {
          const int a = f - TWIP_SIM_LOG_GATED0;
          x = a >= 0 && a < TWIP_EST_N_ANCHORS ? (double)lg.est_anchor_gated[a] : NAN;
          break;
        }
        }
      }
      dst[((size_t)j * nf + m) * n + i] = x;
    }
  }
}
