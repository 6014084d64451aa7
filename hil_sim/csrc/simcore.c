/* See simcore.h. Kept in the order of operations of hil_sim/plant.py. */
#include <math.h>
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
