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
    /* 0: the paper's equations (section 1.3); 1: the full model (section 1.6)
     * with the wheel-floor contact (section 1.7) */
    int full;
    /* the contact model's constants (section 1.7; full only): body mass, the
     * translating mass m + 2 M_w, the yaw inertia without the wheels' spin
     * share J_delta + 2 D^2 M_w + J_w, J_w, 2 M_w r (the wheels' roll moment
     * arm), the floor's mu and each wheel's own radius (left, right) */
    double m_kg, q0, i0, jw, mw2r, mu, rw[2];
    /* each wheel's gearmotor rotor, reflected to the output (J_rotor N^2), when
     * its gear train is engaged (section 1.8; 0: none, or the backlash gap is
     * open and the motor side turns on its own, twip_motor.c). It turns with
     * the wheel RELATIVE to the body: kinetic energy J_m (phi_i_rate -
     * theta_rate)^2 / 2, so it adds to the wheel's spin inertia and reacts on
     * the body's pitch. Contact model (full) only. */
    double jm[2];
} twip_sim_plant_t;

/* a wheel's contact (section 1.7): rolling (the constraint force carries it),
 * slipping with its slip velocity positive or negative (the floor gives
 * +-mu N), or off the floor (N <= 0: no traction) */
enum { TWIP_SIM_STICK = 0, TWIP_SIM_SLIP_POS = 1, TWIP_SIM_SLIP_NEG = 2, TWIP_SIM_OFF = 3 };
/* fine RK4 steps per plant step while a wheel slips or is off the floor */
#define TWIP_SIM_SLIP_SUBSTEPS 8
/* a rolling wheel's |slip velocity| above this [m/s] (set from outside) slips */
#define TWIP_SIM_STICK_TOL_MPS 1e-9

/* The contact model's accelerations at x = (v, w, theta, theta_rate, phi_l_rate,
 * phi_r_rate) with the wheel torques tl, tr and the wheels' modes held:
 * acc = (v_dot, w_dot, theta_ddot, phi_l_ddot, phi_r_ddot), fn = (F_l, F_r,
 * N_l, N_r), the floor's forward and normal forces on each wheel. Returns 0
 * when a slipping wheel makes the balances singular (Painleve; the slipping
 * wheels' friction then uses N without its acceleration terms), else 1. */
int twip_sim_acc_contact(const twip_sim_plant_t *p, const double *x, double tl, double tr,
                         const int *mode, double *acc, double *fn);

/* One plant step of h of the 11-state (the 9 of section 1.3 and each wheel's
 * spin rate) with the contact model: tl[3], tr[3] the wheel torques at the
 * step's start, middle and end (as twip_sim_rk4_ts). The modes are decided at
 * the step's start (rolling -> slipping when |F| > mu N, -> off when N <= 0);
 * while a wheel slips or is off the step is TWIP_SIM_SLIP_SUBSTEPS fine RK4
 * steps (torques interpolated through the three given), and a slipping wheel
 * whose slip velocity crosses zero re-sticks at the crossing (located by
 * linear interpolation, the step split there). mode[2] is updated; *work_j
 * gains the friction work of the step; n_ev[0] counts the wheels that started
 * slipping, n_ev[1] those that lifted off. */
void twip_sim_contact_step(const twip_sim_plant_t *p, double *st, int *mode, const double *tl,
                           const double *tr, double h, double *work_j, long *n_ev);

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
