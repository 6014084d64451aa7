/* See simcore.h. Kept in the order of operations of hil_sim/plant.py. */
#include <math.h>
#include <string.h>
#include "simcore.h"

void twip_sim_acc(const twip_sim_plant_t *p, double v, double w, double th, double thd,
                  double tau_v, double tau_w, double *acc)
{
    const double m_l = p->ml, ml2 = p->ml2;
    const double s = sin(th);
    const double c = cos(th);
    const double s2 = 2.0 * s * c;
    const double iw = p->alpha + ml2 * s * s;
    const double beta = p->PQ - p->m2l2 * c * c;
    const double r = p->r_m;
    const double w2 = w * w;
    const double thd2 = thd * thd;
    const double inv2b = 0.5 / beta;
    if (!p->full) {
        /* the paper's equations (docs/model.md section 1.3) */
        (void)v;
        const double w_dot = (-ml2 * s2 * thd * w + p->d_m * tau_w / r) / iw;
        const double v_dot = ((-p->m2l2 * p->g_mps2 * s2 - p->m2l2 * p->l_m * s2 * c * w2
                               + 2.0 * p->P * m_l * s * thd2) * inv2b
                              + (p->P + m_l * r * c) * tau_v / (beta * r));
        const double th_dd = ((-p->m2l2 * s2 * thd2 + p->Q * ml2 * s2 * w2
                               + 2.0 * p->Q * m_l * p->g_mps2 * s) * inv2b
                              - (p->Q * r + m_l * c) * tau_v / (beta * r));
        acc[0] = v_dot;
        acc[1] = w_dot;
        acc[2] = th_dd;
        return;
    }
    /* the full no-slip model (docs/model.md section 1.6): the paper's terms plus
     * m l sin(th) v w in the yaw equation and m l sin(th) w^2 in the forward one
     * (alpha, hence iw, is the full model's: hil_sim.world.plant_consts) */
    const double w_dot = (-ml2 * s2 * thd * w - m_l * s * v * w + p->d_m * tau_w / r) / iw;
    const double v_dot = ((-p->m2l2 * p->g_mps2 * s2 - p->m2l2 * p->l_m * s2 * c * w2
                           + 2.0 * p->P * m_l * s * (thd2 + w2)) * inv2b
                          + (p->P + m_l * r * c) * tau_v / (beta * r));
    const double th_dd = ((-p->m2l2 * s2 * (thd2 + w2) + p->Q * ml2 * s2 * w2
                           + 2.0 * p->Q * m_l * p->g_mps2 * s) * inv2b
                          - (p->Q * r + m_l * c) * tau_v / (beta * r));
    acc[0] = v_dot;
    acc[1] = w_dot;
    acc[2] = th_dd;
}

void twip_sim_rk4(const twip_sim_plant_t *p, double *st, double tv, double tw, double dt)
{
    const double tvs[3] = {tv, tv, tv}, tws[3] = {tw, tw, tw};
    twip_sim_rk4_ts(p, st, tvs, tws, dt);
}

void twip_sim_rk4_ts(const twip_sim_plant_t *p, double *st, const double *tv, const double *tw,
                     double dt)
{
    const double ir = 1.0 / p->r_m;
    const double D = p->d_m;
    const double x = st[0], y = st[1], dl = st[2], v = st[3], w = st[4];
    const double th = st[5], thd = st[6], pl = st[7], pr = st[8];
    const double h2 = 0.5 * dt;
    double a1[3], a2[3], a3[3], a4[3];

    twip_sim_acc(p, v, w, th, thd, tv[0], tw[0], a1);
    const double k1x = v * cos(dl), k1y = v * sin(dl);
    const double dl2 = dl + h2 * w, v2 = v + h2 * a1[0], w2 = w + h2 * a1[1];
    const double th2 = th + h2 * thd, thd2 = thd + h2 * a1[2];
    twip_sim_acc(p, v2, w2, th2, thd2, tv[1], tw[1], a2);
    const double k2x = v2 * cos(dl2), k2y = v2 * sin(dl2);
    const double dl3 = dl + h2 * w2, v3 = v + h2 * a2[0], w3 = w + h2 * a2[1];
    const double th3 = th + h2 * thd2, thd3 = thd + h2 * a2[2];
    twip_sim_acc(p, v3, w3, th3, thd3, tv[1], tw[1], a3);
    const double k3x = v3 * cos(dl3), k3y = v3 * sin(dl3);
    const double dl4 = dl + dt * w3, v4 = v + dt * a3[0], w4 = w + dt * a3[1];
    const double th4 = th + dt * thd3, thd4 = thd + dt * a3[2];
    twip_sim_acc(p, v4, w4, th4, thd4, tv[2], tw[2], a4);
    const double k4x = v4 * cos(dl4), k4y = v4 * sin(dl4);

    const double h6 = dt / 6.0;
    const double sv = v + 2.0 * (v2 + v3) + v4;
    const double sw = w + 2.0 * (w2 + w3) + w4;
    st[0] = x + h6 * (k1x + 2.0 * (k2x + k3x) + k4x);
    st[1] = y + h6 * (k1y + 2.0 * (k2y + k3y) + k4y);
    st[2] = dl + h6 * sw;
    st[3] = v + h6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0]);
    st[4] = w + h6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1]);
    st[5] = th + h6 * (thd + 2.0 * (thd2 + thd3) + thd4);
    st[6] = thd + h6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2]);
    st[7] = pl + h6 * (sv - D * sw) * ir;
    st[8] = pr + h6 * (sv + D * sw) * ir;
}

/* ---------------------------------------------------------------- contact (section 1.7) */
/* the sign of D of each wheel in its ground speed v -+ D w: left -, right + */
static const double E_SIDE[2] = {-1.0, 1.0};

int twip_sim_acc_contact(const twip_sim_plant_t *p, const double *x, double tl, double tr,
                         const int *mode, double *acc, double *fn)
{
    const double v = x[0], w = x[1], th = x[2], thd = x[3];
    const double s = sin(th);
    const double c = cos(th);
    const double ml = p->ml, ml2 = p->ml2, D = p->d_m;
    const double thd2 = thd * thd;
    const double w2 = w * w;
    const double mlc = ml * c;
    /* the normal loads, linear in the accelerations: N_i = n0_i + nth th_dd + nw_i w_dot
     * (vertical balance of the CoM; the roll moment of the lateral accelerations
     * at the CoM height h = r + l cos(theta) and of the wheels at r, over 2 D) */
    const double h = p->r_m + p->l_m * c;
    const double half_n0 = 0.5 * (p->q0 * p->g_mps2 - mlc * thd2);
    const double roll0 = (p->m_kg * h * (v * w + 2.0 * p->l_m * c * thd * w) + p->mw2r * v * w)
                         / (2.0 * D);
    const double nth = -0.5 * ml * s;
    const double nw = p->m_kg * h * p->l_m * s / (2.0 * D);
    const double tq[2] = {tl, tr};
    double f0[2], fv[2], fth[2], fw[2], n0[2], nwi[2];
    int posed = 1;
    const int rot = p->jm[0] > 0.0 || p->jm[1] > 0.0;
    for (int pass = 0; pass < 2; pass++) {
    double p21 = 0.0, p22 = 0.0, p23 = 0.0, pb2 = 0.0;
    for (int i = 0; i < 2; i++) {
        const double e = E_SIDE[i];
        n0[i] = half_n0 + e * roll0;
        nwi[i] = e * nw;
        const int md = mode[i];
        const double jmi = p->jm[i];
        if (md == TWIP_SIM_STICK) {
            const double ri = p->rw[i];
            const double k = (rot ? p->jw + jmi : p->jw) / (ri * ri);
            f0[i] = tq[i] / ri;
            fv[i] = -k;
            fth[i] = rot ? jmi / ri : 0.0;
            fw[i] = -e * D * k;
            if (rot) {
                /* the rotor's reaction J_m (theta_dd - phi_i_dd) on the pitch */
                p21 -= jmi / ri;
                p22 += jmi;
                p23 -= jmi * e * D / ri;
            }
        } else {
            if (md == TWIP_SIM_OFF) {
                f0[i] = 0.0;
                fv[i] = 0.0;
                fth[i] = 0.0;
                fw[i] = 0.0;
            } else {
                const double ms = md == TWIP_SIM_SLIP_POS ? p->mu : -p->mu;
                f0[i] = ms * n0[i];
                fv[i] = 0.0;
                fth[i] = posed ? ms * nth : 0.0;
                fw[i] = posed ? ms * nwi[i] : 0.0;
            }
            if (rot) {
                /* a free wheel: (J_w + J_m) phi_dd = tau - r F + J_m theta_dd, so the
                 * pitch's J_m (theta_dd - phi_dd) = J_m J_w / (J_w + J_m) theta_dd
                 * - rho (tau - r F), rho = J_m / (J_w + J_m), F = f0 + fth theta_dd
                 * + fw w_dot */
                const double ri = p->rw[i];
                const double rho = jmi / (p->jw + jmi);
                p22 += jmi * p->jw / (p->jw + jmi) + rho * ri * fth[i];
                p23 += rho * ri * fw[i];
                pb2 += rho * (tq[i] - ri * f0[i]);
            }
        }
    }
    /* forward, pitch and yaw balances with F_i = f0 + fv v_dot + fth th_dd + fw w_dot */
    const double a11 = p->q0 - fv[0] - fv[1];
    const double a12 = mlc - fth[0] - fth[1];
    const double a13 = -fw[0] - fw[1];
    const double b1 = ml * s * (thd2 + w2) + f0[0] + f0[1];
    const double a21 = rot ? mlc + p21 : mlc;
    const double a22 = rot ? p->P + p22 : p->P;
    const double a23 = p23;
    const double b2 = rot ? -(tl + tr) + ml * p->g_mps2 * s + ml2 * s * c * w2 + pb2
                          : -(tl + tr) + ml * p->g_mps2 * s + ml2 * s * c * w2;
    const double a31 = D * (fv[0] - fv[1]);
    const double a32 = D * (fth[0] - fth[1]);
    const double a33 = p->i0 + ml2 * s * s + D * (fw[0] - fw[1]);
    const double b3 = -ml2 * 2.0 * s * c * thd * w - ml * s * v * w + D * (f0[1] - f0[0]);
    const double det = rot ? a11 * (a22 * a33 - a23 * a32) - a12 * (a21 * a33 - a23 * a31)
                                 + a13 * (a21 * a32 - a22 * a31)
                           : a11 * a22 * a33 - a12 * a21 * a33 + a13 * (a21 * a32 - a22 * a31);
    /* Painleve: a slipping wheel's friction mu N, with N depending on the
     * accelerations, can make the balances singular or inconsistent (det <= 0;
     * with Table 1 at about 23 deg of lean slipping forward). Then this
     * evaluation drops that dependence (N from the velocities only) and says
     * so: twip_sim_contact_step jams the wheel (sticks it, a tangential impact) */
    if (posed && !(det > 0.02 * a11 * a22 * a33)) {
        posed = 0;
        continue;
    }
    double vd, tdd, wd;
    if (!rot) {
        vd = (b1 * a22 * a33 - a12 * b2 * a33 + a13 * (b2 * a32 - a22 * b3)) / det;
        tdd = (a11 * b2 * a33 - b1 * a21 * a33 + a13 * (a21 * b3 - b2 * a31)) / det;
        wd = (a11 * (a22 * b3 - b2 * a32) - a12 * (a21 * b3 - b2 * a31)
              + b1 * (a21 * a32 - a22 * a31)) / det;
    } else {
        /* Cramer's rule with the pitch row's w_dot term a23 */
        vd = (b1 * (a22 * a33 - a23 * a32) - a12 * (b2 * a33 - a23 * b3)
              + a13 * (b2 * a32 - a22 * b3)) / det;
        tdd = (a11 * (b2 * a33 - a23 * b3) - b1 * (a21 * a33 - a23 * a31)
               + a13 * (a21 * b3 - b2 * a31)) / det;
        wd = (a11 * (a22 * b3 - b2 * a32) - a12 * (a21 * b3 - b2 * a31)
              + b1 * (a21 * a32 - a22 * a31)) / det;
    }
    acc[0] = vd;
    acc[1] = wd;
    acc[2] = tdd;
    for (int i = 0; i < 2; i++) {
        const double F = f0[i] + fv[i] * vd + fth[i] * tdd + fw[i] * wd;
        fn[i] = F;
        fn[2 + i] = n0[i] + nth * tdd + nwi[i] * wd;
        acc[3 + i] = mode[i] == TWIP_SIM_STICK ? (vd + E_SIDE[i] * D * wd) / p->rw[i]
                     : (rot ? (tq[i] - p->rw[i] * F + p->jm[i] * tdd) / (p->jw + p->jm[i])
                            : (tq[i] - p->rw[i] * F) / p->jw);
    }
    break;
    }
    return posed;
}

/* a wheel's slip velocity r_i phi_i_rate - (v -+ D w) */
static double slip_mps(const twip_sim_plant_t *p, const double *st, int i)
{
    return p->rw[i] * st[9 + i] - (st[3] + E_SIDE[i] * p->d_m * st[4]);
}

/* the friction power F_i u_i of the slipping wheels at a stage */
static double fric_power(const twip_sim_plant_t *p, const int *mode, const double *fn, double v,
                         double w, const double *om)
{
    double pw = 0.0;
    for (int i = 0; i < 2; i++) {
        if (mode[i] == TWIP_SIM_SLIP_POS || mode[i] == TWIP_SIM_SLIP_NEG) {
            pw += fn[i] * (p->rw[i] * om[i] - (v + E_SIDE[i] * p->d_m * w));
        }
    }
    return pw;
}

/* one RK4 step of the 11-state, modes held; returns the friction work */
static double rk4_contact_pre(const twip_sim_plant_t *p, double *st, const int *mode,
                              const double *tl, const double *tr, double dt, const double *pre_a,
                              const double *pre_fn)
{
    const double x = st[0], y = st[1], dl = st[2], v = st[3], w = st[4];
    const double th = st[5], thd = st[6], pl = st[7], pr = st[8], ol = st[9], orr = st[10];
    const double h2 = 0.5 * dt;
    double a1[5], a2[5], a3[5], a4[5], fn[4];

    double xs[6] = {v, w, th, thd, ol, orr};
    if (pre_a != NULL) {
        /* stage 1 already evaluated (the same state, torques and modes) */
        memcpy(a1, pre_a, sizeof a1);
        memcpy(fn, pre_fn, sizeof fn);
    } else {
        twip_sim_acc_contact(p, xs, tl[0], tr[0], mode, a1, fn);
    }
    const double p1 = fric_power(p, mode, fn, v, w, xs + 4);
    const double k1x = v * cos(dl), k1y = v * sin(dl);
    const double dl2 = dl + h2 * w, v2 = v + h2 * a1[0], w2 = w + h2 * a1[1];
    const double th2 = th + h2 * thd, thd2 = thd + h2 * a1[2];
    const double ol2 = ol + h2 * a1[3], or2 = orr + h2 * a1[4];
    xs[0] = v2; xs[1] = w2; xs[2] = th2; xs[3] = thd2; xs[4] = ol2; xs[5] = or2;
    twip_sim_acc_contact(p, xs, tl[1], tr[1], mode, a2, fn);
    const double p2 = fric_power(p, mode, fn, v2, w2, xs + 4);
    const double k2x = v2 * cos(dl2), k2y = v2 * sin(dl2);
    const double dl3 = dl + h2 * w2, v3 = v + h2 * a2[0], w3 = w + h2 * a2[1];
    const double th3 = th + h2 * thd2, thd3 = thd + h2 * a2[2];
    const double ol3 = ol + h2 * a2[3], or3 = orr + h2 * a2[4];
    xs[0] = v3; xs[1] = w3; xs[2] = th3; xs[3] = thd3; xs[4] = ol3; xs[5] = or3;
    twip_sim_acc_contact(p, xs, tl[1], tr[1], mode, a3, fn);
    const double p3 = fric_power(p, mode, fn, v3, w3, xs + 4);
    const double k3x = v3 * cos(dl3), k3y = v3 * sin(dl3);
    const double dl4 = dl + dt * w3, v4 = v + dt * a3[0], w4 = w + dt * a3[1];
    const double th4 = th + dt * thd3, thd4 = thd + dt * a3[2];
    const double ol4 = ol + dt * a3[3], or4 = orr + dt * a3[4];
    xs[0] = v4; xs[1] = w4; xs[2] = th4; xs[3] = thd4; xs[4] = ol4; xs[5] = or4;
    twip_sim_acc_contact(p, xs, tl[2], tr[2], mode, a4, fn);
    const double p4 = fric_power(p, mode, fn, v4, w4, xs + 4);
    const double k4x = v4 * cos(dl4), k4y = v4 * sin(dl4);

    const double h6 = dt / 6.0;
    st[0] = x + h6 * (k1x + 2.0 * (k2x + k3x) + k4x);
    st[1] = y + h6 * (k1y + 2.0 * (k2y + k3y) + k4y);
    st[2] = dl + h6 * (w + 2.0 * (w2 + w3) + w4);
    st[3] = v + h6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0]);
    st[4] = w + h6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1]);
    st[5] = th + h6 * (thd + 2.0 * (thd2 + thd3) + thd4);
    st[6] = thd + h6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2]);
    st[7] = pl + h6 * (ol + 2.0 * (ol2 + ol3) + ol4);
    st[8] = pr + h6 * (orr + 2.0 * (or2 + or3) + or4);
    st[9] = ol + h6 * (a1[3] + 2.0 * (a2[3] + a3[3]) + a4[3]);
    st[10] = orr + h6 * (a1[4] + 2.0 * (a2[4] + a3[4]) + a4[4]);
    /* a rolling wheel turns with the ground (the constraint, kept exact) */
    for (int i = 0; i < 2; i++) {
        if (mode[i] == TWIP_SIM_STICK) {
            st[9 + i] = (st[3] + E_SIDE[i] * p->d_m * st[4]) / p->rw[i];
        }
    }
    return h6 * (p1 + 2.0 * (p2 + p3) + p4);
}

static double rk4_contact(const twip_sim_plant_t *p, double *st, const int *mode,
                          const double *tl, const double *tr, double dt)
{
    return rk4_contact_pre(p, st, mode, tl, tr, dt, NULL, NULL);
}

static int slipping(int md) { return md == TWIP_SIM_SLIP_POS || md == TWIP_SIM_SLIP_NEG; }

/* the modes at the state st with the torques tl, tr (see twip_sim_contact_step) */
static int decide_modes_eval(const twip_sim_plant_t *p, double *st, int *mode, double tl,
                             double tr, long *n_ev, double *a, double *fn)
{
    for (int it = 0; it < 3; it++) {
        const double xs[6] = {st[3], st[4], st[5], st[6], st[9], st[10]};
        if (!twip_sim_acc_contact(p, xs, tl, tr, mode, a, fn)) {
            /* Painleve (see twip_sim_acc_contact): the slipping wheels jam */
            for (int i = 0; i < 2; i++) {
                if (slipping(mode[i])) {
                    mode[i] = TWIP_SIM_STICK;
                    st[9 + i] = (st[3] + E_SIDE[i] * p->d_m * st[4]) / p->rw[i];
                }
            }
            return 0;
        }
        int changed = 0;
        for (int i = 0; i < 2; i++) {
            const double F = fn[i], N = fn[2 + i];
            const int md = mode[i];
            const double u = slip_mps(p, st, i);
            if (md == TWIP_SIM_STICK && fabs(u) > TWIP_SIM_STICK_TOL_MPS) {
                /* a "rolling" wheel whose rim does not move with the ground (a
                 * start state, a state set from outside): it slips */
                mode[i] = u > 0.0 ? TWIP_SIM_SLIP_POS : TWIP_SIM_SLIP_NEG;
                n_ev[0]++;
                changed = 1;
            } else if (md != TWIP_SIM_OFF && !(N > 0.0)) {
                mode[i] = TWIP_SIM_OFF;
                n_ev[1]++;
                changed = 1;
            } else if (md == TWIP_SIM_STICK && fabs(F) > p->mu * N) {
                mode[i] = F > 0.0 ? TWIP_SIM_SLIP_POS : TWIP_SIM_SLIP_NEG;
                n_ev[0]++;
                changed = 1;
            } else if (md == TWIP_SIM_OFF && N > 0.0) {
                mode[i] = u > 0.0 ? TWIP_SIM_SLIP_POS
                                  : (u < 0.0 ? TWIP_SIM_SLIP_NEG : TWIP_SIM_STICK);
                changed = 1;
            }
        }
        if (!changed) {
            return 1;   /* a, fn: the accelerations and forces in the final modes */
        }
    }
    return 0;
}

static void decide_modes(const twip_sim_plant_t *p, double *st, int *mode, double tl,
                         double tr, long *n_ev)
{
    double a[5], fn[4];
    (void)decide_modes_eval(p, st, mode, tl, tr, n_ev, a, fn);
}

/* a torque at the fraction f of the step from its values at 0, 1/2 and 1 */
static double tq_at(const double *t3, double f)
{
    if (t3[0] == t3[1] && t3[1] == t3[2]) {
        return t3[0];
    }
    return t3[0] + f * (-3.0 * t3[0] + 4.0 * t3[1] - t3[2])
           + f * f * (2.0 * t3[0] - 4.0 * t3[1] + 2.0 * t3[2]);
}


/* a piece of the plant step from the fraction fa to fb of h, modes held,
 * the torques interpolated; returns its friction work */
static double piece(const twip_sim_plant_t *p, double *st, const int *mode, const double *tl,
                    const double *tr, double h, double fa, double fb)
{
    const double fm = 0.5 * (fa + fb);
    const double tla[3] = {tq_at(tl, fa), tq_at(tl, fm), tq_at(tl, fb)};
    const double tra[3] = {tq_at(tr, fa), tq_at(tr, fm), tq_at(tr, fb)};
    return rk4_contact(p, st, mode, tla, tra, h * (fb - fa));
}

void twip_sim_contact_step(const twip_sim_plant_t *p, double *st, int *mode, const double *tl,
                           const double *tr, double h, double *work_j, long *n_ev)
{
    double a0[5], fn0[4];
    const int have = decide_modes_eval(p, st, mode, tl[0], tr[0], n_ev, a0, fn0);
    if (mode[0] == TWIP_SIM_STICK && mode[1] == TWIP_SIM_STICK) {
        *work_j += rk4_contact_pre(p, st, mode, tl, tr, h, have ? a0 : NULL, have ? fn0 : NULL);
        return;
    }
    const int nf = TWIP_SIM_SLIP_SUBSTEPS;
    for (int j = 0; j < nf; j++) {
        const double f0 = (double)j / (double)nf, f1 = (double)(j + 1) / (double)nf;
        if (j > 0) {
            decide_modes(p, st, mode, tq_at(tl, f0), tq_at(tr, f0), n_ev);
        }
        double fa = f0;
        for (int ev = 0; ev < 4 && fa < f1; ev++) {
            double s0[11];
            memcpy(s0, st, sizeof s0);
            const double u0[2] = {slip_mps(p, st, 0), slip_mps(p, st, 1)};
            double wk = piece(p, st, mode, tl, tr, h, fa, f1);
            /* the first slipping wheel whose slip velocity crossed zero */
            double frac = 2.0, ulo = 0.0, uhi = 0.0, sg = 0.0;
            int wi = -1;
            for (int i = 0; i < 2; i++) {
                if (!slipping(mode[i])) {
                    continue;
                }
                const double u1 = slip_mps(p, st, i);
                const double si = mode[i] == TWIP_SIM_SLIP_POS ? 1.0 : -1.0;
                if (si * u1 <= 0.0) {
                    const double fr = u0[i] / (u0[i] - u1);
                    if (fr < frac) {
                        frac = fr;
                        wi = i;
                        ulo = u0[i];
                        uhi = u1;
                        sg = si;
                    }
                }
            }
            if (wi < 0) {
                *work_j += wk;
                fa = f1;
                break;
            }
            /* locate the crossing (regula falsi on the piece's fraction, bracketed),
             * end the piece there and re-stick the wheel */
            double lo = 0.0, hi = 1.0;
            double x = frac < 0.0 ? 0.0 : (frac > 1.0 ? 1.0 : frac);
            for (int it = 0; it < 3; it++) {
                memcpy(st, s0, sizeof s0);
                wk = piece(p, st, mode, tl, tr, h, fa, fa + x * (f1 - fa));
                const double ux = slip_mps(p, st, wi);
                if (fabs(ux) < TWIP_SIM_STICK_TOL_MPS) {
                    break;
                }
                if (sg * ux > 0.0) {
                    lo = x;
                    ulo = ux;
                } else {
                    hi = x;
                    uhi = ux;
                }
                if (ulo - uhi == 0.0) {
                    break;
                }
                x = lo + (hi - lo) * ulo / (ulo - uhi);
                if (it == 2) {
                    memcpy(st, s0, sizeof s0);
                    wk = piece(p, st, mode, tl, tr, h, fa, fa + x * (f1 - fa));
                }
            }
            *work_j += wk;
            mode[wi] = TWIP_SIM_STICK;
            st[9 + wi] = (st[3] + E_SIDE[wi] * p->d_m * st[4]) / p->rw[wi];
            fa = fa + x * (f1 - fa);
            decide_modes(p, st, mode, tq_at(tl, fa), tq_at(tr, fa), n_ev);
        }
        if (fa < f1) {
            *work_j += piece(p, st, mode, tl, tr, h, fa, f1);
        }
    }
}
