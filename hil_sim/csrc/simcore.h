/* hil_sim's compiled core: the simulated world's hot loops (not firmware).
 *
 * The same arithmetic as hil_sim/plant.py (Plant._acc / Plant._rk4),
 * hil_sim/world.py (RealisticActuators.substep), hil_sim/sensors.py
 * (specific_force_body, body_angular_velocity) and the AR(1) recursion of
 * hil_sim/mpu6050.py (_Noise._refill), operation for operation in double
 * precision, compiled with -ffp-contract=off: the results are bit-identical
 * to the Python reference (tests/test_simcore.py checks it). This header is
 * also the cffi cdef (plain declarations only). */
#ifndef TWIP_SIMCORE_H
#define TWIP_SIMCORE_H

typedef struct {
    /* derived constants of hil_sim.plant.Plant._bind_constants */
    double l_m, r_m, d_m, g_mps2;
    double P, Q, alpha, PQ, ml, ml2, m2l2;
} twip_sim_plant_t;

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

/* 1 if the n values are all finite */
int twip_sim_all_finite(const double *x, long n);

#endif
