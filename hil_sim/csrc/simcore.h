/* hil_sim's compiled core: the simulated world's hot loops (not firmware).
 *
 * The same arithmetic as hil_sim/plant.py (Plant._acc / Plant._rk4),
 * hil_sim/world.py (RealisticActuators.substep), hil_sim/sensors.py
 * (specific_force_body, body_angular_velocity) and the AR(1) recursion of
 * hil_sim/mpu6050.py (_Noise._refill), operation for operation in double
 * precision, compiled with -ffp-contract=off: the results are bit-identical
 * to the Python reference (tests/sim/test_simcore.py checks it). This header is
 * also the cffi cdef (plain declarations only). */
#ifndef TWIP_SIMCORE_H
#define TWIP_SIMCORE_H

typedef struct {
    /* derived constants of hil_sim.plant.Plant._bind_constants */
    double l_m, r_m, d_m, g_mps2;
    double P, Q, alpha, PQ, ml, ml2, m2l2;
} twip_sim_plant_t;

/* six doubles in this order (hil_sim.plant.PlantCore copies them as double[6]) */
typedef struct {
    double a_lag;          /* 1 - exp(-h / lag_s); negative: no lag (y = command) */
    double cmd_l_nm, cmd_r_nm;  /* the command the actuators follow */
    double y_l_nm, y_r_nm;      /* the motor torques (state) */
    double max_abs_nm;          /* largest |torque| applied so far */
} twip_sim_act_t;

/* (v_dot, w_dot, theta_ddot) into acc[3] */
void twip_sim_acc(const twip_sim_plant_t *p, double w, double th, double thd,
                  double tau_v, double tau_w, double *acc);

/* one RK4 step of the 9-state, torques held */
void twip_sim_rk4(const twip_sim_plant_t *p, double *state, double tau_v, double tau_w,
                  double h);

/* the same RK4 step with the torques given at the stage times: tau_v[0] / tau_w[0]
 * at the step's start (stage 1), [1] at its middle (stages 2 and 3), [2] at its
 * end (stage 4); twip_sim_rk4 is this with all three equal */
void twip_sim_rk4_ts(const twip_sim_plant_t *p, double *state, const double *tau_v,
                     const double *tau_w, double h);

/* n substeps of h: per substep the actuator lag update (when act != NULL),
 * one RK4 step (torques held over it), the accelerations at its end into
 * acc[3]; with imu != NULL also the specific force and body angular rate at
 * the IMU mount (h_imu_m above the axle) at each substep's end into
 * imu[6 j .. 6 j + 5]. tau[2] gets the torques of the last substep.
 * Returns 0, or -1 (nothing changed after the failing substep) when a torque
 * or the state is not finite. */
int twip_sim_advance(const twip_sim_plant_t *p, double *state, twip_sim_act_t *act,
                     double tau_l_nm, double tau_r_nm, double h, int n,
                     double h_imu_m, double *acc, double *tau, double *imu);

/* y[i] = a y[i-1] + w[i] in place over n rows of 3 channels; y0[3] carries
 * the last row in and out */
void twip_sim_ar1(double *w, long n, double a, double *y0);

/* The MPU-6050 model's DLPF (hil_sim/mpu6050.py _Filter): a pure delay of
 * n + f samples (linear interpolation) then y += alpha (x - y), 3 channels.
 * The delay line is a ring of the last n + 2 inputs. */
#define TWIP_SIM_DLPF_MAXN 64
#define TWIP_SIM_DLPF_LEN 66   /* TWIP_SIM_DLPF_MAXN + 2 */
typedef struct {
    int n;                 /* whole samples of delay, 0..TWIP_SIM_DLPF_MAXN */
    double f;              /* fractional sample of delay [0, 1) */
    double alpha;          /* T / (tau + T) */
    int plain;             /* no delay and alpha 1: y = x */
    int has_y;             /* 0: not started (the next input fills the line) */
    int head;              /* ring index of the latest input */
    double buf[TWIP_SIM_DLPF_LEN][3];
    double y[3];
} twip_sim_dlpf_t;

/* one input sample (as _Filter.step) */
void twip_sim_dlpf_step(twip_sim_dlpf_t *d, double x0, double x1, double x2);

/* continue from another filter's output (as _Filter.carry) */
void twip_sim_dlpf_carry(twip_sim_dlpf_t *d, const twip_sim_dlpf_t *old);

/* n steps on xs[6 j + off .. 6 j + off + 2]; the output after step emit_j into
 * out[3] (emit_j -1: none) */
void twip_sim_dlpf_run(twip_sim_dlpf_t *d, const double *xs, int off, int n, int emit_j,
                       double *out);

/* The MPU-6050 model's 1 kHz fast path over a block of n samples
 * (Mpu6050Device.update_block): sample j at t_base_s + (j + 1) h_s must be
 * exactly one 1 kHz base tick after the previous one, as Mpu6050Device.update's
 * fast path requires; the DLPFs step on every sample and the noise blocks (NULL:
 * noise-free) advance by n; out: the last sample's tick and time, the sample of
 * the last data-register update (emit_j, -1 none) with its filtered values and
 * noise, and the accel noise of the last sample. */
typedef struct {
    double t_base_s, h_s;
    int n;
    long long n0;          /* the last processed 8 kHz base tick */
    int div1;              /* 1 + SMPLRT_DIV */
    const double *anoise;  /* accel noise rows (3 doubles each) from row a_i, or NULL */
    long a_i;
    const double *gnoise;
    long g_i;
    long long n_last;
    double t_last_s;
    int emit_j;
    double a[3], g[3], an[3], gn[3], an_last[3];
    double x_last[6];      /* the last sample's inputs */
} twip_sim_mpu_block_t;

/* 0: done; 1: not the fast path or non-finite input (nothing changed) */
int twip_sim_mpu_block(twip_sim_mpu_block_t *b, twip_sim_dlpf_t *af, twip_sim_dlpf_t *gf,
                       const double *x);

/* A data-register update's numbers (Mpu6050Device._emit): out = M v + offset
 * + noise, times the LSB scale, rounded half away from zero, saturated to
 * int16, big-endian into out14 (accel xyz, temp_raw, gyro xyz). */
typedef struct {
    int identity;          /* both matrices are I */
    double ma[9], mg[9];   /* accel / gyro matrices, row-major */
    double ao[3], gb[3];   /* accel offset [m/s^2], gyro bias [rad/s] */
} twip_sim_mpu_unit_t;

void twip_sim_mpu_emit(const twip_sim_mpu_unit_t *u, const double *a, const double *an,
                       const double *g, const double *gn, double ak, double gk, int temp_raw,
                       unsigned char *out14);

/* 1 if the n values are all finite */
int twip_sim_all_finite(const double *x, long n);

#endif
