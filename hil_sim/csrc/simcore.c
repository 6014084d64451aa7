/* See simcore.h. Kept in the order of operations of the Python sources. */
#include <math.h>
#include "simcore.h"

void twip_sim_acc(const twip_sim_plant_t *p, double w, double th, double thd,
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

    twip_sim_acc(p, w, th, thd, tv[0], tw[0], a1);
    const double k1x = v * cos(dl), k1y = v * sin(dl);
    const double dl2 = dl + h2 * w, v2 = v + h2 * a1[0], w2 = w + h2 * a1[1];
    const double th2 = th + h2 * thd, thd2 = thd + h2 * a1[2];
    twip_sim_acc(p, w2, th2, thd2, tv[1], tw[1], a2);
    const double k2x = v2 * cos(dl2), k2y = v2 * sin(dl2);
    const double dl3 = dl + h2 * w2, v3 = v + h2 * a2[0], w3 = w + h2 * a2[1];
    const double th3 = th + h2 * thd2, thd3 = thd + h2 * a2[2];
    twip_sim_acc(p, w3, th3, thd3, tv[1], tw[1], a3);
    const double k3x = v3 * cos(dl3), k3y = v3 * sin(dl3);
    const double dl4 = dl + dt * w3, v4 = v + dt * a3[0], w4 = w + dt * a3[1];
    const double th4 = th + dt * thd3, thd4 = thd + dt * a3[2];
    twip_sim_acc(p, w4, th4, thd4, tv[2], tw[2], a4);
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

static int finite9(const double *s)
{
    for (int i = 0; i < 9; i++) {
        if (!isfinite(s[i])) {
            return 0;
        }
    }
    return 1;
}

int twip_sim_advance(const twip_sim_plant_t *p, double *state, twip_sim_act_t *act,
                     double tau_l, double tau_r, double h, int n,
                     double h_imu, double *acc, double *tau, double *imu)
{
    for (int j = 0; j < n; j++) {
        double tl = tau_l, tr = tau_r;
        if (act != 0) {
            const double a = act->a_lag;
            if (a < 0.0) {          /* no lag: y = c */
                act->y_l_nm = act->cmd_l_nm;
                act->y_r_nm = act->cmd_r_nm;
            } else {
                act->y_l_nm = act->y_l_nm + a * (act->cmd_l_nm - act->y_l_nm);
                act->y_r_nm = act->y_r_nm + a * (act->cmd_r_nm - act->y_r_nm);
            }
            const double al = fabs(act->y_l_nm), ar = fabs(act->y_r_nm);
            const double m = al >= ar ? al : ar;
            if (m > act->max_abs_nm) {
                act->max_abs_nm = m;
            }
            tl = act->y_l_nm;
            tr = act->y_r_nm;
        }
        if (!isfinite(tl) || !isfinite(tr)) {
            return -1;
        }
        twip_sim_rk4(p, state, tl + tr, tr - tl, h);
        twip_sim_acc(p, state[4], state[5], state[6], tl + tr, tr - tl, acc);
        tau[0] = tl;
        tau[1] = tr;
        if (imu != 0) {
            const double v = state[3], w = state[4], th = state[5], thd = state[6];
            const double vd = acc[0], wd = acc[1], thdd = acc[2];
            const double s = sin(th), c = cos(th);
            const double g = p->g_mps2;
            double *o = imu + 6 * j;
            o[0] = c * vd + h_imu * (thdd - w * w * s * c) - g * s;
            o[1] = v * w + h_imu * (wd * s + 2.0 * w * c * thd);
            o[2] = s * vd - h_imu * (w * w * s * s + thd * thd) + g * c;
            o[3] = -w * sin(th);
            o[4] = thd;
            o[5] = w * cos(th);
        }
    }
    return finite9(state) ? 0 : -1;
}

void twip_sim_ar1(double *w, long n, double a, double *y0)
{
    double y_0 = y0[0], y_1 = y0[1], y_2 = y0[2];
    for (long i = 0; i < n; i++) {
        double *r = w + 3 * i;
        y_0 = a * y_0 + r[0];
        y_1 = a * y_1 + r[1];
        y_2 = a * y_2 + r[2];
        r[0] = y_0;
        r[1] = y_1;
        r[2] = y_2;
    }
    y0[0] = y_0;
    y0[1] = y_1;
    y0[2] = y_2;
}

static void dlpf_fill(twip_sim_dlpf_t *d, double x0, double x1, double x2)
{
    const int len = d->n + 2;
    for (int i = 0; i < len; i++) {
        d->buf[i][0] = x0;
        d->buf[i][1] = x1;
        d->buf[i][2] = x2;
    }
    d->head = len - 1;
    d->y[0] = x0;
    d->y[1] = x1;
    d->y[2] = x2;
    d->has_y = 1;
}

void twip_sim_dlpf_step(twip_sim_dlpf_t *d, double x0, double x1, double x2)
{
    if (d->plain) {
        d->y[0] = x0;
        d->y[1] = x1;
        d->y[2] = x2;
        d->has_y = 1;
        return;
    }
    if (!d->has_y) {
        dlpf_fill(d, x0, x1, x2);
        return;
    }
    const int len = d->n + 2;
    d->head = (d->head + 1) % len;
    d->buf[d->head][0] = x0;
    d->buf[d->head][1] = x1;
    d->buf[d->head][2] = x2;
    const double *a = d->buf[(d->head - d->n + len) % len];
    double u0, u1, u2;
    if (d->f == 0.0) {
        u0 = a[0];
        u1 = a[1];
        u2 = a[2];
    } else {
        const double *b = d->buf[(d->head - d->n - 1 + 2 * len) % len];
        const double f = d->f, g = 1.0 - f;
        u0 = g * a[0] + f * b[0];
        u1 = g * a[1] + f * b[1];
        u2 = g * a[2] + f * b[2];
    }
    const double al = d->alpha;
    d->y[0] += al * (u0 - d->y[0]);
    d->y[1] += al * (u1 - d->y[1]);
    d->y[2] += al * (u2 - d->y[2]);
}

void twip_sim_dlpf_carry(twip_sim_dlpf_t *d, const twip_sim_dlpf_t *old)
{
    if (old->has_y) {
        dlpf_fill(d, old->y[0], old->y[1], old->y[2]);
    }
}

void twip_sim_dlpf_run(twip_sim_dlpf_t *d, const double *xs, int off, int n, int emit_j,
                       double *out)
{
    for (int j = 0; j < n; j++) {
        const double *x = xs + 6 * j + off;
        twip_sim_dlpf_step(d, x[0], x[1], x[2]);
        if (j == emit_j) {
            out[0] = d->y[0];
            out[1] = d->y[1];
            out[2] = d->y[2];
        }
    }
}

int twip_sim_all_finite(const double *x, long n)
{
    for (long i = 0; i < n; i++) {
        if (!isfinite(x[i])) {
            return 0;
        }
    }
    return 1;
}

int twip_sim_mpu_block(twip_sim_mpu_block_t *b, twip_sim_dlpf_t *af, twip_sim_dlpf_t *gf,
                       const double *x)
{
    const int n = b->n;
    long long n0 = b->n0, nt = 0;
    double t = 0.0;
    int emit_j = -1;
    if (n <= 0 || !twip_sim_all_finite(x, 6L * n)) {
        return 1;
    }
    for (int j = 0; j < n; j++) {          /* the fast-path conditions of update() */
        t = b->t_base_s + (double)(j + 1) * b->h_s;
        nt = (long long)floor(t * 8000.0 + 1e-6);
        if (!(nt > n0 && (nt & 7) == 0 && nt - n0 <= 8
              && fabs((double)nt * (1.0 / 8000.0) - t) < 1e-9)) {
            return 1;
        }
        if (((nt >> 3) % b->div1) == 0) {
            emit_j = j;
        }
        n0 = nt;
    }
    b->n_last = nt;
    b->t_last_s = t;
    b->emit_j = emit_j;
    for (int c = 0; c < 6; c++) {
        b->x_last[c] = x[6 * (n - 1) + c];
    }
    twip_sim_dlpf_run(af, x, 0, n, emit_j, b->a);
    twip_sim_dlpf_run(gf, x, 3, n, emit_j, b->g);
    for (int c = 0; c < 3; c++) {
        b->an[c] = 0.0;
        b->gn[c] = 0.0;
        b->an_last[c] = 0.0;
    }
    if (b->anoise != 0) {
        const double *r = b->anoise + 3 * (b->a_i + n - 1);
        for (int c = 0; c < 3; c++) {
            b->an_last[c] = r[c];
        }
        if (emit_j >= 0) {
            r = b->anoise + 3 * (b->a_i + emit_j);
            for (int c = 0; c < 3; c++) {
                b->an[c] = r[c];
            }
        }
    }
    if (b->gnoise != 0 && emit_j >= 0) {
        const double *r = b->gnoise + 3 * (b->g_i + emit_j);
        for (int c = 0; c < 3; c++) {
            b->gn[c] = r[c];
        }
    }
    return 0;
}

static int quant16(double x)
{
    if (x >= 0.0) {
        return x >= 32766.5 ? 32767 : (int)(x + 0.5);
    }
    return x <= -32767.5 ? -32768 : -(int)(0.5 - x);
}

static void put16(unsigned char *o, int v)
{
    const unsigned int u = (unsigned int)v & 0xFFFFu;
    o[0] = (unsigned char)(u >> 8);
    o[1] = (unsigned char)(u & 0xFFu);
}

void twip_sim_mpu_emit(const twip_sim_mpu_unit_t *u, const double *a, const double *an,
                       const double *g, const double *gn, double ak, double gk, int temp_raw,
                       unsigned char *out14)
{
    double ax, ay, az, gx, gy, gz;
    if (u->identity) {
        ax = a[0]; ay = a[1]; az = a[2];
        gx = g[0]; gy = g[1]; gz = g[2];
    } else {
        const double *m = u->ma;
        ax = m[0] * a[0] + m[1] * a[1] + m[2] * a[2];
        ay = m[3] * a[0] + m[4] * a[1] + m[5] * a[2];
        az = m[6] * a[0] + m[7] * a[1] + m[8] * a[2];
        m = u->mg;
        gx = m[0] * g[0] + m[1] * g[1] + m[2] * g[2];
        gy = m[3] * g[0] + m[4] * g[1] + m[5] * g[2];
        gz = m[6] * g[0] + m[7] * g[1] + m[8] * g[2];
    }
    put16(out14 + 0, quant16((ax + u->ao[0] + an[0]) * ak));
    put16(out14 + 2, quant16((ay + u->ao[1] + an[1]) * ak));
    put16(out14 + 4, quant16((az + u->ao[2] + an[2]) * ak));
    put16(out14 + 6, temp_raw);
    put16(out14 + 8, quant16((gx + u->gb[0] + gn[0]) * gk));
    put16(out14 + 10, quant16((gy + u->gb[1] + gn[1]) * gk));
    put16(out14 + 12, quant16((gz + u->gb[2] + gn[2]) * gk));
}
