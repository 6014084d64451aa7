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
 * Advance n plants (model.md 1.3, hil_sim.plant.Plant's equations and RK4,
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
