/* The simulated plant in C (not firmware): docs/model.md section 1.3's
 * equations (the paper profile) or section 1.6's (the realistic one) and their RK4, the same arithmetic as hil_sim/plant.py
 * (Plant._acc / Plant._rk4), operation for operation in double precision,
 * compiled with -ffp-contract=off into pytwip._twip beside the world that
 * calls it (twip_world.c): the results are bit-identical to the Python
 * statement (tests/sim/test_simcore.py checks it). */
#ifndef TWIP_SIMCORE_H
#define TWIP_SIMCORE_H

typedef struct {
    /* derived constants of hil_sim.plant.Plant._bind_constants */
    double l_m, r_m, d_m, g_mps2;
    double P, Q, alpha, PQ, ml, ml2, m2l2;
    /* 0: the paper's equations (section 1.3); 1: the full no-slip model (section 1.6) */
    int full;
} twip_sim_plant_t;

/* (v_dot, w_dot, theta_ddot) into acc[3] */
void twip_sim_acc(const twip_sim_plant_t *p, double v, double w, double th, double thd,
                  double tau_v, double tau_w, double *acc);

/* one RK4 step of the 9-state, torques held */
void twip_sim_rk4(const twip_sim_plant_t *p, double *state, double tau_v, double tau_w,
                  double h);

/* the same RK4 step with the torques given at the stage times: tau_v[0] / tau_w[0]
 * at the step's start (stage 1), [1] at its middle (stages 2 and 3), [2] at its
 * end (stage 4); twip_sim_rk4 is this with all three equal */
void twip_sim_rk4_ts(const twip_sim_plant_t *p, double *state, const double *tau_v,
                     const double *tau_w, double h);

#endif
