/* The batch simulator's plant kernel (hil_sim.batch): NOT firmware. It lives in
 * the simulator, in double precision, and is compiled into the pytwip._twip
 * extension beside the firmware only so the batch runner has one C library.
 * This header is read verbatim as a cffi cdef: plain declarations only. */

/** Per-vehicle plant constants, rows of the consts array (NCONST x n, row-major). */
enum {
  TWIP_SIM_M = 0, TWIP_SIM_L = 1, TWIP_SIM_R = 2, TWIP_SIM_D = 3, TWIP_SIM_G = 4,
  TWIP_SIM_P = 5, TWIP_SIM_Q = 6, TWIP_SIM_ALPHA = 7, TWIP_SIM_PQ = 8, TWIP_SIM_ML = 9,
  TWIP_SIM_ML2 = 10, TWIP_SIM_M2L2 = 11, TWIP_SIM_NCONST = 12
};

/**
 * Advance n plants (docs/model.md section 1.3, hil_sim.plant.Plant's equations and RK4,
 * the same operations in the same order) by `substeps` RK4 steps of h seconds.
 * state: 9 x n row-major (x, y, delta, v, w, theta, theta_rate, phi_l, phi_r).
 * cmd: 2 x n, the torque command per wheel held over the tick; y_act: 2 x n,
 * the motor torques, updated per substep as y += a (cmd - y) (a_lag[i] >= 1:
 * y = cmd, no lag) before each RK4 step. acc_out: 3 x n, (v_dot, w_dot,
 * theta_ddot) at the final state with the last substep's torques.
 */
void twip_sim_plant_step(double *state, const double *cmd, double *y_act, const double *a_lag,
                         const double *consts, unsigned int n, double h, unsigned int substeps,
                         double *acc_out);

/**
 * The batch default's integrator: `substeps` RK4 steps of h per tick with the
 * first-order motor lag solved exactly instead of stepped and held: over a
 * step from y0, y(t) = cmd + (y0 - cmd) exp(-t / lag), evaluated at the RK4
 * stage times (start, middle, end). e_half[i] = exp(-h / (2 lag_i)), e_full[i]
 * = exp(-h / lag_i); e_full[i] <= 0 means no lag (y = cmd, held: the same
 * arithmetic as twip_sim_plant_step with a_lag >= 1). Other arguments as
 * twip_sim_plant_step; y_act ends at y(substeps h).
 */
void twip_sim_plant_step_exact(double *state, const double *cmd, double *y_act,
                               const double *e_half, const double *e_full, const double *consts,
                               unsigned int n, double h, unsigned int substeps, double *acc_out);

/**
 * The IMU's and encoders' physical values of n vehicles in one pass (the
 * operations of hil_sim.batch's numpy code, in its order): state 9 x n, acc
 * 3 x n (v_dot, w_dot, theta_ddot); h_imu, g, cpr per vehicle; k6 6 x n (LSB
 * per unit). With filt != NULL (realistic, all 6 x n): the DLPF lag filt +=
 * lag (x - filt) (filt = x when filt_init), then x = filt scale + off +
 * noise sig, the noise of vehicle i at noise[i * noise_stride + 0..5]
 * (float32). Writes imu_lsb 6 x n (unrounded LSB) and enc 2 x n (unwrapped
 * counts (phi - theta) CPR / 2 pi), the inputs of twip_sim_pack_inputs.
 */
void twip_sim_sense(unsigned int n, const double *state, const double *acc, const double *h_imu,
                    const double *g, const double *cpr, const double *k6, double *filt,
                    int filt_init, const double *lag, const double *scale, const double *off,
                    const float *noise, unsigned int noise_stride, const double *sig,
                    double *imu_lsb, double *enc);

/**
 * Pack one tick of sensor readings of n vehicles into in[0..n-1] (the board's
 * formats, as hil_sim.sensors / hil_sim.world produce them): imu_lsb 6 x n
 * (accel x, y, z, gyro x, y, z in LSB, unrounded: rounded half away from
 * zero, saturated to int16, stored big-endian with TEMP_OUT = temp_raw),
 * enc_counts 2 x n (unwrapped counts phi_rel * CPR / 2 pi: floor, wrapped to
 * 16 bits), ranges_m TWIP_UWB_NUM_ANCHORS x n (the held latest ranges,
 * written when new_mask[i] != 0), new_mask n. Sets tick and imu_ok = 1.
 */
void twip_sim_pack_inputs(twip_inputs_t *in, unsigned int n, uint32_t tick, const double *imu_lsb,
                          int16_t temp_raw, const double *enc_counts, const double *ranges_m,
                          const uint8_t *new_mask);
