/* RV-M1 dynamics: kinematics, M(q), C(q, qd) qd, G(q), forward dynamics, RK4 (C99, libm only).
 *
 * The same equations as the Python package (rvm1.kinematics, rvm1.dynamics,
 * rvm1.integrate), written for speed:
 *   tau = M(q) qdd + C(q, qd) qd + G(q) + fv qd + fc tanh(qd / v_coulomb)
 * with the CoM-Jacobian mass matrix (paper eq. 39, erratum 3), the velocity-product
 * torque C qd from a forward recursion of link accelerations at qdd = 0, G from the CoM
 * Jacobians (eq. 31), and qdd by a Cholesky solve. Everything the torque does not enter
 * (the link frames, M, C qd, G) is computed once per state, as an Rvm1Terms (model.h):
 * RK4 leaves the terms of its end state behind for the next substep's first stage, and
 * the outputs, qdd and the derivatives read them. The hot path (model_rk4: terms and
 * forward dynamics four times per substep) stays in this one file, static helpers the
 * compiler inlines. Parameters are model_params.c's; nothing here holds mutable state.
 */
#include "model.h"

#include <math.h>
#include <string.h>

/* ------------------------------------------------------------------ small algebra */

static void cross(const double a[3], const double b[3], double out[3])
{
    double x = a[1] * b[2] - a[2] * b[1];
    double y = a[2] * b[0] - a[0] * b[2];
    double z = a[0] * b[1] - a[1] * b[0];
    out[0] = x;
    out[1] = y;
    out[2] = z;
}

static double dot(const double a[3], const double b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void matvec(const double A[3][3], const double v[3], double out[3])
{
    int r;
    for (r = 0; r < 3; r++) out[r] = A[r][0] * v[0] + A[r][1] * v[1] + A[r][2] * v[2];
}
/* -------------------------------------------------------------------- kinematics */

static void frames(const Rvm1Params *p, const double q[RVM1_NJ], Rvm1Frames *f)
{
    const double a[RVM1_NJ] = {0.0, 0.0, p->a23, p->a34, 0.0};
    const double S[RVM1_NJ] = {0.0, 0.0, 0.0, 0.0, p->S5};
    double Rp[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    double op[3] = {0.0, 0.0, 0.0};
    int j, r, k;
    for (j = 0; j < RVM1_NJ; j++) {
        double c = cos(q[j]), s = sin(q[j]);
        double ca = RVM1_CA[j], sa = RVM1_SA[j];
        /* R_x(alpha) R_z(theta) written out (paper eq. 2); S_j lies along the new z */
        const double local[3][3] = {{c, -s, 0.0}, {s * ca, c * ca, -sa}, {s * sa, c * sa, ca}};
        const double offset[3] = {a[j], -sa * S[j], ca * S[j]};
        double step[3];
        matvec((const double(*)[3])Rp, offset, step);
        for (r = 0; r < 3; r++) op[r] += step[r];
        for (r = 0; r < 3; r++)
            for (k = 0; k < 3; k++)
                f->R[j][r][k] = Rp[r][0] * local[0][k] + Rp[r][1] * local[1][k] + Rp[r][2] * local[2][k];
        memcpy(Rp, f->R[j], sizeof Rp);
        memcpy(f->o[j], op, sizeof op);
        matvec((const double(*)[3])f->R[j], p->com[j], step);
        for (r = 0; r < 3; r++) f->c[j][r] = op[r] + step[r];
    }
}

static void axis(const Rvm1Frames *f, int j, double z[3])
{
    z[0] = f->R[j][0][2];
    z[1] = f->R[j][1][2];
    z[2] = f->R[j][2][2];
}

/* I_i^F = R_i I_i R_i^T (eq. 40). */
static void world_inertia(const Rvm1Params *p, const Rvm1Frames *f, int i, double IF[3][3])
{
    double T[3][3];
    int r, k, l;
    for (r = 0; r < 3; r++)
        for (k = 0; k < 3; k++) {
            double acc = 0.0;
            for (l = 0; l < 3; l++) acc += f->R[i][r][l] * p->inertia[i][l][k];
            T[r][k] = acc;
        }
    for (r = 0; r < 3; r++)
        for (k = 0; k < 3; k++) {
            double acc = 0.0;
            for (l = 0; l < 3; l++) acc += T[r][l] * f->R[i][k][l];
            IF[r][k] = acc;
        }
}
/* ---------------------------------------------------------------------- dynamics */

/* M(q), C(q, qd) qd and G(q) at one state. */
static void terms(const Rvm1Params *p, const Rvm1Frames *f, const double qd[RVM1_NJ],
                  double M[RVM1_NJ][RVM1_NJ], double Cqd[RVM1_NJ], double G[RVM1_NJ])
{
    double z[RVM1_NJ][3], IF[RVM1_NJ][3][3];
    double Jv[RVM1_NJ][RVM1_NJ][3]; /* Jv[i][j]: velocity of CoM i per unit qd_j */
    double IFz[RVM1_NJ][RVM1_NJ][3]; /* IF_i z_j */
    double force[RVM1_NJ][3], moment[RVM1_NJ][3]; /* inertial load of link i at qdd = 0 */
    double w_prev[3] = {0, 0, 0}, al_prev[3] = {0, 0, 0}, ao_prev[3] = {0, 0, 0};
    double o_prev[3] = {0, 0, 0};
    int i, j, k, r;

    for (i = 0; i < RVM1_NJ; i++) {
        axis(f, i, z[i]);
        world_inertia(p, f, i, IF[i]);
    }
    for (i = 0; i < RVM1_NJ; i++)
        for (j = 0; j <= i; j++) {
            double lever[3];
            for (r = 0; r < 3; r++) lever[r] = f->c[i][r] - f->o[j][r];
            cross(z[j], lever, Jv[i][j]);
            matvec((const double(*)[3])IF[i], z[j], IFz[i][j]);
        }
    /* M_jk = sum_{i >= max(j,k)} m_i Jv_ij . Jv_ik + z_j . IF_i z_k */
    for (j = 0; j < RVM1_NJ; j++)
        for (k = 0; k <= j; k++) {
            double acc = 0.0;
            for (i = j; i < RVM1_NJ; i++)
                acc += p->mass[i] * dot(Jv[i][j], Jv[i][k]) + dot(z[j], IFz[i][k]);
            M[j][k] = acc;
            M[k][j] = acc;
        }
    /* Velocity-product accelerations (qdd = 0) link by link: each frame origin o_i is
     * fixed in link i-1, each CoM in link i. */
    for (i = 0; i < RVM1_NJ; i++) {
        double w[3], wz[3], al[3], d[3], t1[3], t2[3], ao[3], rc[3], ac[3], Iw[3], gyro[3];
        for (r = 0; r < 3; r++) d[r] = f->o[i][r] - o_prev[r];
        cross(al_prev, d, t1);
        cross(w_prev, d, t2);
        cross(w_prev, t2, t2);
        for (r = 0; r < 3; r++) ao[r] = ao_prev[r] + t1[r] + t2[r];
        for (r = 0; r < 3; r++) wz[r] = z[i][r] * qd[i];
        cross(w_prev, wz, t1);
        for (r = 0; r < 3; r++) {
            al[r] = al_prev[r] + t1[r];
            w[r] = w_prev[r] + wz[r];
        }
        for (r = 0; r < 3; r++) rc[r] = f->c[i][r] - f->o[i][r];
        cross(al, rc, t1);
        cross(w, rc, t2);
        cross(w, t2, t2);
        for (r = 0; r < 3; r++) ac[r] = ao[r] + t1[r] + t2[r];
        for (r = 0; r < 3; r++) force[i][r] = p->mass[i] * ac[r];
        matvec((const double(*)[3])IF[i], w, Iw);
        cross(w, Iw, gyro);
        matvec((const double(*)[3])IF[i], al, t1);
        for (r = 0; r < 3; r++) moment[i][r] = t1[r] + gyro[r];
        memcpy(w_prev, w, sizeof w);
        memcpy(al_prev, al, sizeof al);
        memcpy(ao_prev, ao, sizeof ao);
        memcpy(o_prev, f->o[i], sizeof o_prev);
    }
    /* Project onto the joints: C qd_j = sum_i Jv_ij . F_i + z_j . N_i; G_j = -sum_i m_i Jv_ij . g */
    for (j = 0; j < RVM1_NJ; j++) {
        double c_acc = 0.0, g_acc = 0.0;
        for (i = j; i < RVM1_NJ; i++) {
            c_acc += dot(Jv[i][j], force[i]) + dot(z[j], moment[i]);
            g_acc -= p->mass[i] * dot(Jv[i][j], p->g);
        }
        Cqd[j] = c_acc;
        G[j] = g_acc;
    }
}

/* G_j = -sum_{i >= j} m_i (z_j x (c_i - o_j)) . g, summed as in terms() (same bits). */
static void gravity_of_frames(const Rvm1Params *p, const Rvm1Frames *f, double G[RVM1_NJ])
{
    int i, j, r;
    for (j = 0; j < RVM1_NJ; j++) {
        double z[3], lever[3], jv[3], g_acc = 0.0;
        axis(f, j, z);
        for (i = j; i < RVM1_NJ; i++) {
            for (r = 0; r < 3; r++) lever[r] = f->c[i][r] - f->o[j][r];
            cross(z, lever, jv);
            g_acc -= p->mass[i] * dot(jv, p->g);
        }
        G[j] = g_acc;
    }
}

/* x = M^-1 b by Cholesky (b is overwritten); returns 0, or -1 if M is not positive definite. */
static int cholesky_solve(const double M[RVM1_NJ][RVM1_NJ], double b[RVM1_NJ], double x[RVM1_NJ])
{
    double L[RVM1_NJ][RVM1_NJ];
    int i, j, k;
    for (j = 0; j < RVM1_NJ; j++) {
        double d = M[j][j];
        for (k = 0; k < j; k++) d -= L[j][k] * L[j][k];
        if (!(d > 0.0)) return -1; /* also catches NaN */
        L[j][j] = sqrt(d);
        for (i = j + 1; i < RVM1_NJ; i++) {
            double s = M[i][j];
            for (k = 0; k < j; k++) s -= L[i][k] * L[j][k];
            L[i][j] = s / L[j][j];
        }
    }
    for (i = 0; i < RVM1_NJ; i++) { /* L y = b */
        double s = b[i];
        for (k = 0; k < i; k++) s -= L[i][k] * b[k];
        b[i] = s / L[i][i];
    }
    for (i = RVM1_NJ - 1; i >= 0; i--) { /* L^T x = y */
        double s = b[i];
        for (k = i + 1; k < RVM1_NJ; k++) s -= L[k][i] * x[k];
        x[i] = s / L[i][i];
    }
    return 0;
}
static void terms_at(const Rvm1Params *p, const double q[RVM1_NJ], const double qd[RVM1_NJ], Rvm1Terms *at)
{
    frames(p, q, &at->f);
    terms(p, &at->f, qd, at->M, at->Cqd, at->G);
}

/* qdd from M qdd = tau - h by Cholesky; returns 0, or -1 if M is not positive definite. */
static int forward_dynamics(const Rvm1Params *p, const Rvm1Terms *at, const double qd[RVM1_NJ],
                            const double tau[RVM1_NJ], double qdd[RVM1_NJ])
{
    double b[RVM1_NJ];
    int i;
    for (i = 0; i < RVM1_NJ; i++) {
        double h = at->Cqd[i] + at->G[i];
        if (p->has_friction) h += p->fv[i] * qd[i] + p->fc[i] * tanh(qd[i] / p->v_coulomb);
        b[i] = tau[i] - h;
    }
    return cholesky_solve((const double(*)[RVM1_NJ])at->M, b, qdd);
}

/* ------------------------------------------------------------------------ entry points */

void model_terms_at(const Rvm1Params *p, const double q[RVM1_NJ], const double qd[RVM1_NJ], Rvm1Terms *at)
{
    terms_at(p, q, qd, at);
}

int model_forward(const Rvm1Params *p, const Rvm1Terms *at, const double qd[RVM1_NJ],
                  const double tau[RVM1_NJ], double qdd[RVM1_NJ])
{
    return forward_dynamics(p, at, qd, tau, qdd) ? MODEL_BAD_INPUT : MODEL_OK;
}

/* A later RK4 stage at (q + c kq, qd + c kv): its slopes sq (its qd) and sv (its qdd). */
static int stage(const Rvm1Params *p, const double q[RVM1_NJ], const double qd[RVM1_NJ],
                 const double tau[RVM1_NJ], double c, const double kq[RVM1_NJ], const double kv[RVM1_NJ],
                 double sq[RVM1_NJ], double sv[RVM1_NJ])
{
    double qa[RVM1_NJ];
    Rvm1Terms at;
    int i;
    for (i = 0; i < RVM1_NJ; i++) {
        qa[i] = q[i] + c * kq[i];
        sq[i] = qd[i] + c * kv[i];
    }
    terms_at(p, qa, sq, &at);
    return forward_dynamics(p, &at, sq, tau, sv);
}

/* One classical RK4 step (rvm1.integrate.rk4_step); the first stage is at's. */
int model_rk4(const Rvm1Params *p, double q[RVM1_NJ], double qd[RVM1_NJ], Rvm1Terms *at,
              const double tau[RVM1_NJ], double h)
{
    double k1v[RVM1_NJ], k2v[RVM1_NJ], k3v[RVM1_NJ], k4v[RVM1_NJ];
    double k2q[RVM1_NJ], k3q[RVM1_NJ], k4q[RVM1_NJ];
    double hh = 0.5 * h, h6 = h / 6.0;
    int i;
    if (forward_dynamics(p, at, qd, tau, k1v) || stage(p, q, qd, tau, hh, qd, k1v, k2q, k2v)
        || stage(p, q, qd, tau, hh, k2q, k2v, k3q, k3v) || stage(p, q, qd, tau, h, k3q, k3v, k4q, k4v))
        return MODEL_DIVERGED;
    for (i = 0; i < RVM1_NJ; i++) {
        q[i] = q[i] + h6 * (qd[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]);
        qd[i] = qd[i] + h6 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
    }
    terms_at(p, q, qd, at);
    return MODEL_OK;
}

int model_solve_terms(const Rvm1Terms *at, const double b[RVM1_NJ], double x[RVM1_NJ])
{
    double rhs[RVM1_NJ];
    memcpy(rhs, b, sizeof rhs);
    return cholesky_solve((const double(*)[RVM1_NJ])at->M, rhs, x) ? MODEL_BAD_INPUT : MODEL_OK;
}

void model_gravity(const Rvm1Params *p, const double q[RVM1_NJ], double G[RVM1_NJ])
{
    Rvm1Frames f;
    frames(p, q, &f);
    gravity_of_frames(p, &f, G);
}

void model_mass_matrix(const Rvm1Params *p, const double q[RVM1_NJ], double M[RVM1_NJ * RVM1_NJ])
{
    const double zero[RVM1_NJ] = {0.0, 0.0, 0.0, 0.0, 0.0};
    Rvm1Terms at;
    terms_at(p, q, zero, &at);
    memcpy(M, at.M, sizeof at.M);
}

void model_inverse_dynamics(const Rvm1Params *p, const double q[RVM1_NJ], const double qd[RVM1_NJ],
                            const double qdd[RVM1_NJ], double tau[RVM1_NJ])
{
    Rvm1Terms at;
    int i, k;
    terms_at(p, q, qd, &at);
    for (i = 0; i < RVM1_NJ; i++) {
        double acc = 0.0;
        for (k = 0; k < RVM1_NJ; k++) acc += at.M[i][k] * qdd[k];
        acc += at.Cqd[i] + at.G[i];
        if (p->has_friction) acc += p->fv[i] * qd[i] + p->fc[i] * tanh(qd[i] / p->v_coulomb);
        tau[i] = acc;
    }
}
