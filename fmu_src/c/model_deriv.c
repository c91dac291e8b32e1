/* Exact directional derivatives of the plant's outputs (model_directional, model.h).
 *
 * Forward-mode dual numbers: every quantity carries its value and its derivative along
 * the seed (dq, dqd, dtau). The outputs p, rpy, G and the inverse dynamics
 * ID(q, qd, qdd) = M qdd + C qd + G + friction are evaluated on duals; since
 * M(q) qdd = tau - h(q, qd), the derivative of the forward dynamics is
 *   dqdd = M^-1 (dtau - dID(q, qd; qdd held)),
 * with M^-1 the Cholesky solve on the terms at the state (ModelData.at, model_dynamics.c).
 * ID here is a Newton-Euler recursion in the fixed frame F (link velocities and
 * accelerations outwards, forces and moments about the joint origins inwards), not
 * model_dynamics.c's Jacobian projection: the two agree only if both
 * are right (tests/test_model_exchange.py checks the derivatives against Pinocchio and
 * finite differences). No finite differences here: the result is exact to rounding.
 */
#include "model.h"
#include "rvm1_variables.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

typedef struct {
    double v; /* value */
    double d; /* derivative along the seed */
} Dual;

static Dual dual(double v, double d)
{
    Dual r;
    r.v = v;
    r.d = d;
    return r;
}

static Dual dadd(Dual a, Dual b) { return dual(a.v + b.v, a.d + b.d); }
static Dual dsub(Dual a, Dual b) { return dual(a.v - b.v, a.d - b.d); }
static Dual dmul(Dual a, Dual b) { return dual(a.v * b.v, a.v * b.d + a.d * b.v); }
static Dual dscale(double k, Dual a) { return dual(k * a.v, k * a.d); }

static Dual datan2(Dual y, Dual x)
{
    double r2 = x.v * x.v + y.v * y.v; /* 0 only where the angle itself is undefined */
    return dual(atan2(y.v, x.v), (x.v * y.d - y.v * x.d) / r2);
}

static Dual dsqrt(Dual a)
{
    double s = sqrt(a.v);
    return dual(s, a.d / (2.0 * s));
}

static Dual dtanh(Dual a)
{
    double t = tanh(a.v);
    return dual(t, (1.0 - t * t) * a.d);
}

static void cross3(const Dual a[3], const Dual b[3], Dual out[3])
{
    Dual x = dsub(dmul(a[1], b[2]), dmul(a[2], b[1]));
    Dual y = dsub(dmul(a[2], b[0]), dmul(a[0], b[2]));
    Dual z = dsub(dmul(a[0], b[1]), dmul(a[1], b[0]));
    out[0] = x;
    out[1] = y;
    out[2] = z;
}

static Dual dot3(const Dual a[3], const Dual b[3])
{
    return dadd(dadd(dmul(a[0], b[0]), dmul(a[1], b[1])), dmul(a[2], b[2]));
}

/* out = A v for a dual matrix and a constant vector. */
static void matvec_const(const Dual A[3][3], const double v[3], Dual out[3])
{
    int r;
    for (r = 0; r < 3; r++)
        out[r] = dadd(dadd(dscale(v[0], A[r][0]), dscale(v[1], A[r][1])), dscale(v[2], A[r][2]));
}

static void matvec(const Dual A[3][3], const Dual v[3], Dual out[3])
{
    int r;
    for (r = 0; r < 3; r++) out[r] = dadd(dadd(dmul(A[r][0], v[0]), dmul(A[r][1], v[1])), dmul(A[r][2], v[2]));
}

typedef struct {
    Dual R[RVM1_NJ][3][3]; /* link rotations in F */
    Dual o[RVM1_NJ][3];    /* link frame origins in F [m] */
    Dual c[RVM1_NJ][3];    /* link CoMs in F [m] */
} DualFrames;

/* The chain R_x(alpha) T_x(a) R_z(theta) T_z(S) of paper eq. 2 at q + eps dq. */
static void dual_frames(const Rvm1Params *p, const double q[RVM1_NJ], const double dq[RVM1_NJ], DualFrames *f)
{
    const double a[RVM1_NJ] = {0.0, 0.0, p->a23, p->a34, 0.0};
    const double S[RVM1_NJ] = {0.0, 0.0, 0.0, 0.0, p->S5};
    Dual Rp[3][3], op[3];
    int j, r, k;
    for (r = 0; r < 3; r++) {
        op[r] = dual(0.0, 0.0);
        for (k = 0; k < 3; k++) Rp[r][k] = dual(r == k ? 1.0 : 0.0, 0.0);
    }
    for (j = 0; j < RVM1_NJ; j++) {
        const Dual c = dual(cos(q[j]), -sin(q[j]) * dq[j]), s = dual(sin(q[j]), cos(q[j]) * dq[j]);
        const double ca = RVM1_CA[j], sa = RVM1_SA[j];
        const double offset[3] = {a[j], -sa * S[j], ca * S[j]};
        Dual local[3][3], step[3];
        local[0][0] = c;
        local[0][1] = dscale(-1.0, s);
        local[0][2] = dual(0.0, 0.0);
        local[1][0] = dscale(ca, s);
        local[1][1] = dscale(ca, c);
        local[1][2] = dual(-sa, 0.0);
        local[2][0] = dscale(sa, s);
        local[2][1] = dscale(sa, c);
        local[2][2] = dual(ca, 0.0);
        matvec_const((const Dual(*)[3])Rp, offset, step);
        for (r = 0; r < 3; r++) op[r] = dadd(op[r], step[r]);
        for (r = 0; r < 3; r++)
            for (k = 0; k < 3; k++)
                f->R[j][r][k] = dadd(dadd(dmul(Rp[r][0], local[0][k]), dmul(Rp[r][1], local[1][k])),
                                     dmul(Rp[r][2], local[2][k]));
        memcpy(Rp, f->R[j], sizeof Rp);
        memcpy(f->o[j], op, sizeof op);
        matvec_const((const Dual(*)[3])f->R[j], p->com[j], step);
        for (r = 0; r < 3; r++) f->c[j][r] = dadd(op[r], step[r]);
    }
}

/* tau = ID(q, qd, qdd) [N.m] by Newton-Euler in F; gravity enters as the base's
 * acceleration -g. Friction (fv qd + fc tanh(qd / v_coulomb)) only if with_friction. */
static void dual_inverse_dynamics(const Rvm1Params *p, const DualFrames *f, const Dual qd[RVM1_NJ],
                                  const double qdd[RVM1_NJ], int with_friction, Dual tau[RVM1_NJ])
{
    Dual w[3], al[3], ao[3], o_prev[3], z[RVM1_NJ][3], rc[RVM1_NJ][3];
    Dual force[RVM1_NJ][3], moment[RVM1_NJ][3], f_out[3], n_out[3];
    int i, r, k, l;
    for (r = 0; r < 3; r++) {
        w[r] = al[r] = o_prev[r] = dual(0.0, 0.0);
        ao[r] = dual(-p->g[r], 0.0);
    }
    for (i = 0; i < RVM1_NJ; i++) {
        Dual d[3], t1[3], t2[3], wz[3], ac[3], IF[3][3], T[3][3], Iw[3], Ial[3];
        for (r = 0; r < 3; r++) {
            z[i][r] = f->R[i][r][2];
            d[r] = dsub(f->o[i][r], o_prev[r]);
            rc[i][r] = dsub(f->c[i][r], f->o[i][r]);
        }
        /* the origin o_i is fixed in link i-1 */
        cross3(al, d, t1);
        cross3(w, d, t2);
        cross3(w, t2, t2);
        for (r = 0; r < 3; r++) ao[r] = dadd(ao[r], dadd(t1[r], t2[r]));
        for (r = 0; r < 3; r++) wz[r] = dmul(z[i][r], qd[i]);
        cross3(w, wz, t1);
        for (r = 0; r < 3; r++) {
            al[r] = dadd(dadd(al[r], dscale(qdd[i], z[i][r])), t1[r]);
            w[r] = dadd(w[r], wz[r]);
        }
        cross3(al, rc[i], t1);
        cross3(w, rc[i], t2);
        cross3(w, t2, t2);
        for (r = 0; r < 3; r++) {
            ac[r] = dadd(ao[r], dadd(t1[r], t2[r]));
            force[i][r] = dscale(p->mass[i], ac[r]);
        }
        /* I_i^F = R_i I_i R_i^T (paper eq. 40) */
        for (r = 0; r < 3; r++)
            for (k = 0; k < 3; k++) {
                Dual acc = dual(0.0, 0.0);
                for (l = 0; l < 3; l++) acc = dadd(acc, dscale(p->inertia[i][l][k], f->R[i][r][l]));
                T[r][k] = acc;
            }
        for (r = 0; r < 3; r++)
            for (k = 0; k < 3; k++) {
                Dual acc = dual(0.0, 0.0);
                for (l = 0; l < 3; l++) acc = dadd(acc, dmul(T[r][l], f->R[i][k][l]));
                IF[r][k] = acc;
            }
        matvec((const Dual(*)[3])IF, w, Iw);
        matvec((const Dual(*)[3])IF, al, Ial);
        cross3(w, Iw, t1);
        for (r = 0; r < 3; r++) moment[i][r] = dadd(Ial[r], t1[r]);
        memcpy(o_prev, f->o[i], sizeof o_prev);
    }
    for (r = 0; r < 3; r++) f_out[r] = n_out[r] = dual(0.0, 0.0);
    for (i = RVM1_NJ - 1; i >= 0; i--) {
        /* moments about o_i of link i's load and of what links i+1.. pass to it */
        Dual t1[3], t2[3], d[3];
        cross3(rc[i], force[i], t1);
        if (i + 1 < RVM1_NJ) {
            for (r = 0; r < 3; r++) d[r] = dsub(f->o[i + 1][r], f->o[i][r]);
            cross3(d, f_out, t2);
        } else {
            for (r = 0; r < 3; r++) t2[r] = dual(0.0, 0.0);
        }
        for (r = 0; r < 3; r++) {
            n_out[r] = dadd(dadd(moment[i][r], t1[r]), dadd(n_out[r], t2[r]));
            f_out[r] = dadd(force[i][r], f_out[r]);
        }
        tau[i] = dot3(z[i], n_out);
        if (with_friction && p->has_friction)
            tau[i] = dadd(tau[i], dadd(dscale(p->fv[i], qd[i]),
                                       dscale(p->fc[i], dtanh(dscale(1.0 / p->v_coulomb, qd[i])))));
    }
}

#define FAIL(...) do { snprintf(msg, len, __VA_ARGS__); return MODEL_BAD_INPUT; } while (0)

int model_directional(const ModelData *m, const double *values, const double *seed, double *dvalues,
                      char *msg, size_t len)
{
    const double *dq = seed, *dqd = seed + RVM1_NJ, *dtau = seed + 2 * RVM1_NJ;
    const Rvm1Params *p = &m->p;
    const double zero[RVM1_NJ] = {0.0, 0.0, 0.0, 0.0, 0.0};
    double v[RVM1_N_VARIABLES], qdd[RVM1_NJ], b[RVM1_NJ], dqdd[RVM1_NJ];
    Dual qd[RVM1_NJ], still[RVM1_NJ], tau[RVM1_NJ], G[RVM1_NJ], tool[3];
    const Dual (*R)[3];
    DualFrames f;
    int i;
    for (i = 0; i < RVM1_NJ; i++)
        if (!isfinite(dq[i]) || !isfinite(dqd[i]) || !isfinite(dtau[i]))
            FAIL("the seed of q[%d], qd[%d] or tau[%d] is not finite", i + 1, i + 1, i + 1);
    memcpy(v, values, sizeof v);
    if (model_lazy_outputs(m, v, msg, len) != MODEL_OK) return MODEL_BAD_INPUT;
    for (i = 0; i < RVM1_NJ; i++) {
        qdd[i] = v[VR_qdd[i]];
        qd[i] = dual(m->qd[i], dqd[i]);
        still[i] = dual(0.0, 0.0);
    }
    dual_frames(p, m->q, dq, &f);
    dual_inverse_dynamics(p, &f, qd, qdd, 1, tau);
    for (i = 0; i < RVM1_NJ; i++) b[i] = dtau[i] - tau[i].d;
    if (model_solve_terms(&m->at, b, dqdd) != MODEL_OK)
        FAIL("dqdd: the mass matrix is not positive definite at the current state");
    /* G(q) = ID(q, 0, 0) without friction */
    dual_inverse_dynamics(p, &f, still, zero, 0, G);
    R = (const Dual(*)[3])f.R[4];
    for (i = 0; i < 3; i++) tool[i] = dadd(f.o[4][i], dscale(p->p_z, R[i][2]));
    for (i = 0; i < RVM1_NJ; i++) {
        dvalues[VR_q[i]] = dq[i];
        dvalues[VR_qd[i]] = dqd[i];
        dvalues[VR_qdd[i]] = dqdd[i];
        dvalues[VR_G[i]] = G[i].d;
    }
    for (i = 0; i < 3; i++) dvalues[VR_p[i]] = tool[i].d;
    /* rpy as model_outputs (paper eq. 11-13); undefined (non-finite) at pitch +-90 deg */
    dvalues[VR_rpy[0]] = datan2(R[2][1], R[2][2]).d;
    dvalues[VR_rpy[1]] = datan2(dscale(-1.0, R[2][0]),
                                dsqrt(dadd(dmul(R[0][0], R[0][0]), dmul(R[1][0], R[1][0])))).d;
    dvalues[VR_rpy[2]] = datan2(R[1][0], R[0][0]).d;
    return MODEL_OK;
}
