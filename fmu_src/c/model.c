/* RV-M1 plant model: dynamics, RK4 integration and parameter checks (C99, libm only).
 *
 * The same equations as the Python package (rvm1.kinematics, rvm1.dynamics,
 * rvm1.integrate), written for speed:
 *   tau = M(q) qdd + C(q, qd) qd + G(q) + fv qd + fc tanh(qd / v_coulomb)
 * with the CoM-Jacobian mass matrix (paper eq. 39, erratum 3), the velocity-product
 * torque C qd from a forward recursion of link accelerations at qdd = 0, G from the CoM
 * Jacobians (eq. 31), and qdd by a Cholesky solve. Variable names and value references
 * come from the generated rvm1_variables.h; nothing here holds mutable global state.
 *
 * One file of over 400 lines on purpose: kinematics, dynamics, RK4 and the parameter
 * checks share static helpers the compiler inlines into the hot path (forward_dynamics
 * runs four times per substep); the two test entry points at the end reuse them.
 */
#include "model.h"
#include "rvm1_variables.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#if defined _WIN32 || defined __CYGWIN__
#define RVM1_TEST_EXPORT __declspec(dllexport)
#else
#define RVM1_TEST_EXPORT __attribute__((visibility("default")))
#endif

#define rvm1_test_terms RVM1_NAME(rvm1_test_terms)
#define rvm1_test_outputs RVM1_NAME(rvm1_test_outputs)

/* Steps longer than this many substeps are refused rather than left to run for hours. */
#define RVM1_MAX_SUBSTEPS 1000000.0

static const char *const LINK_NAMES[RVM1_NJ] = {"waist", "upper_arm", "forearm", "wrist", "hand"};

typedef struct {
    double R[RVM1_NJ][3][3]; /* link rotations in F */
    double o[RVM1_NJ][3];    /* link frame origins in F [m] */
    double c[RVM1_NJ][3];    /* link CoMs in F [m] */
} Frames;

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

static int all_finite(const double *x, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

/* Eigenvalues of a symmetric 3x3 matrix by cyclic Jacobi rotations, sorted ascending. */
static void eigvals_sym3(const double A_in[3][3], double ev[3])
{
    double A[3][3];
    int sweep, p, q, k;
    memcpy(A, A_in, sizeof A);
    for (sweep = 0; sweep < 50; sweep++) {
        double off = A[0][1] * A[0][1] + A[0][2] * A[0][2] + A[1][2] * A[1][2];
        double diag = A[0][0] * A[0][0] + A[1][1] * A[1][1] + A[2][2] * A[2][2];
        if (off <= 1e-36 * diag || off == 0.0) break;
        for (p = 0; p < 2; p++) {
            for (q = p + 1; q < 3; q++) {
                double theta, t, c, s;
                if (A[p][q] == 0.0) continue;
                theta = (A[q][q] - A[p][p]) / (2.0 * A[p][q]);
                t = (theta >= 0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
                c = 1.0 / sqrt(t * t + 1.0);
                s = t * c;
                for (k = 0; k < 3; k++) { /* A <- A J */
                    double akp = A[k][p], akq = A[k][q];
                    A[k][p] = c * akp - s * akq;
                    A[k][q] = s * akp + c * akq;
                }
                for (k = 0; k < 3; k++) { /* A <- J^T A */
                    double apk = A[p][k], aqk = A[q][k];
                    A[p][k] = c * apk - s * aqk;
                    A[q][k] = s * apk + c * aqk;
                }
            }
        }
    }
    ev[0] = A[0][0];
    ev[1] = A[1][1];
    ev[2] = A[2][2];
    for (p = 0; p < 2; p++)
        for (q = p + 1; q < 3; q++)
            if (ev[q] < ev[p]) { double t = ev[p]; ev[p] = ev[q]; ev[q] = t; }
}

/* -------------------------------------------------------------------- kinematics */

static void frames(const Rvm1Params *p, const double q[RVM1_NJ], Frames *f)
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

static void axis(const Frames *f, int j, double z[3])
{
    z[0] = f->R[j][0][2];
    z[1] = f->R[j][1][2];
    z[2] = f->R[j][2][2];
}

/* I_i^F = R_i I_i R_i^T (eq. 40). */
static void world_inertia(const Rvm1Params *p, const Frames *f, int i, double IF[3][3])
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
static void terms(const Rvm1Params *p, const Frames *f, const double qd[RVM1_NJ],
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
static void gravity_of_frames(const Rvm1Params *p, const Frames *f, double G[RVM1_NJ])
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

/* qdd from M qdd = tau - h by Cholesky; returns 0, or -1 if M is not positive definite. */
static int forward_dynamics(const Rvm1Params *p, const double q[RVM1_NJ], const double qd[RVM1_NJ],
                            const double tau[RVM1_NJ], double qdd[RVM1_NJ], double G_out[RVM1_NJ])
{
    Frames f;
    double M[RVM1_NJ][RVM1_NJ], Cqd[RVM1_NJ], G[RVM1_NJ], b[RVM1_NJ];
    int i;
    frames(p, q, &f);
    terms(p, &f, qd, M, Cqd, G);
    for (i = 0; i < RVM1_NJ; i++) {
        double h = Cqd[i] + G[i];
        if (p->has_friction) h += p->fv[i] * qd[i] + p->fc[i] * tanh(qd[i] / p->v_coulomb);
        b[i] = tau[i] - h;
    }
    if (cholesky_solve((const double(*)[RVM1_NJ])M, b, qdd)) return -1;
    if (G_out) memcpy(G_out, G, sizeof G);
    return 0;
}

/* One classical RK4 step of length h with tau held (rvm1.integrate.rk4_step). */
static int rk4_step(const Rvm1Params *p, double q[RVM1_NJ], double qd[RVM1_NJ],
                    const double tau[RVM1_NJ], double h)
{
    double k1v[RVM1_NJ], k2v[RVM1_NJ], k3v[RVM1_NJ], k4v[RVM1_NJ];
    double k2q[RVM1_NJ], k3q[RVM1_NJ], k4q[RVM1_NJ];
    double qa[RVM1_NJ], va[RVM1_NJ];
    double hh = 0.5 * h, h6 = h / 6.0;
    int i;
    if (forward_dynamics(p, q, qd, tau, k1v, NULL)) return -1;
    for (i = 0; i < RVM1_NJ; i++) {
        qa[i] = q[i] + hh * qd[i];
        va[i] = qd[i] + hh * k1v[i];
    }
    memcpy(k2q, va, sizeof k2q);
    if (forward_dynamics(p, qa, va, tau, k2v, NULL)) return -1;
    for (i = 0; i < RVM1_NJ; i++) {
        qa[i] = q[i] + hh * k2q[i];
        va[i] = qd[i] + hh * k2v[i];
    }
    memcpy(k3q, va, sizeof k3q);
    if (forward_dynamics(p, qa, va, tau, k3v, NULL)) return -1;
    for (i = 0; i < RVM1_NJ; i++) {
        qa[i] = q[i] + h * k3q[i];
        va[i] = qd[i] + h * k3v[i];
    }
    memcpy(k4q, va, sizeof k4q);
    if (forward_dynamics(p, qa, va, tau, k4v, NULL)) return -1;
    for (i = 0; i < RVM1_NJ; i++) {
        q[i] = q[i] + h6 * (qd[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]);
        qd[i] = qd[i] + h6 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
    }
    return 0;
}

/* ------------------------------------------------------------ parameters <-> table */

static void read_params(const double *v, Rvm1Params *p)
{
    int i, k;
    memset(p, 0, sizeof *p);
    p->a23 = v[VR_a23];
    p->a34 = v[VR_a34];
    p->S5 = v[VR_S5];
    p->p_z = v[VR_p_z];
    for (k = 0; k < 3; k++) p->g[k] = v[VR_g[k]];
    for (i = 0; i < RVM1_NJ; i++) {
        p->mass[i] = v[VR_m[i]];
        for (k = 0; k < 3; k++) p->com[i][k] = v[VR_com[i][k]];
        p->inertia[i][0][0] = v[VR_Ixx[i]];
        p->inertia[i][1][1] = v[VR_Iyy[i]];
        p->inertia[i][2][2] = v[VR_Izz[i]];
        p->inertia[i][0][1] = p->inertia[i][1][0] = v[VR_Ixy[i]];
        p->inertia[i][0][2] = p->inertia[i][2][0] = v[VR_Ixz[i]];
        p->inertia[i][1][2] = p->inertia[i][2][1] = v[VR_Iyz[i]];
        p->fv[i] = v[VR_fv[i]];
        p->fc[i] = v[VR_fc[i]];
        if (p->fv[i] != 0.0 || p->fc[i] != 0.0) p->has_friction = 1;
    }
    p->v_coulomb = v[VR_v_coulomb];
    p->h_max = v[VR_h_max];
}

/* Payload point mass at the tool point merged into link 5 by the parallel-axis theorem
 * (rvm1.parameters.Robot._effective). */
static void merge_payload(Rvm1Params *p, double payload)
{
    const double tip[3] = {0.0, 0.0, p->p_z};
    double total, merged[3], d1[3], d2[3];
    int r, k;
    if (!(payload > 0.0)) return;
    total = p->mass[4] + payload;
    for (r = 0; r < 3; r++) merged[r] = (p->mass[4] * p->com[4][r] + payload * tip[r]) / total;
    for (r = 0; r < 3; r++) {
        d1[r] = p->com[4][r] - merged[r];
        d2[r] = tip[r] - merged[r];
    }
    for (r = 0; r < 3; r++)
        for (k = 0; k < 3; k++) {
            double e = (r == k) ? 1.0 : 0.0;
            p->inertia[4][r][k] += p->mass[4] * (dot(d1, d1) * e - d1[r] * d1[k])
                                   + payload * (dot(d2, d2) * e - d2[r] * d2[k]);
        }
    p->mass[4] = total;
    memcpy(p->com[4], merged, sizeof merged);
}

#define FAIL(...) do { snprintf(msg, len, __VA_ARGS__); return MODEL_BAD_INPUT; } while (0)

/* The checks of rvm1.parameters.validate, naming FMU variables instead of file fields. */
static int check_params(const double *v, char *msg, size_t len)
{
    const unsigned int geometry[4] = {VR_a23, VR_a34, VR_S5, VR_p_z};
    int i, k;
    for (k = 0; k < 4; k++) {
        double x = v[geometry[k]];
        if (!isfinite(x) || x < 0.0)
            FAIL("%s = %.17g: length must be a finite number >= 0 m", RVM1_NAMES[geometry[k]], x);
    }
    if (!(v[VR_a23] + v[VR_a34] > 0.0)) FAIL("a23, a34: a23 + a34 must be > 0 m");
    for (k = 0; k < 3; k++)
        if (!isfinite(v[VR_g[k]]))
            FAIL("%s = %.17g: gravity must be finite", RVM1_NAMES[VR_g[k]], v[VR_g[k]]);
    for (i = 0; i < RVM1_NJ; i++) {
        const unsigned int ivr[6] = {VR_Ixx[i], VR_Iyy[i], VR_Izz[i], VR_Ixy[i], VR_Ixz[i], VR_Iyz[i]};
        double I[3][3], ev[3], slack;
        char names[128];
        double mass = v[VR_m[i]];
        if (!isfinite(mass) || !(mass > 0.0))
            FAIL("%s = %.17g: mass of link %d (%s) must be a finite number > 0 kg",
                 RVM1_NAMES[VR_m[i]], mass, i + 1, LINK_NAMES[i]);
        for (k = 0; k < 3; k++)
            if (!isfinite(v[VR_com[i][k]]))
                FAIL("%s = %.17g: centre of mass must be finite", RVM1_NAMES[VR_com[i][k]],
                     v[VR_com[i][k]]);
        for (k = 0; k < 6; k++)
            if (!isfinite(v[ivr[k]]))
                FAIL("%s = %.17g: inertia entry must be finite", RVM1_NAMES[ivr[k]], v[ivr[k]]);
        I[0][0] = v[ivr[0]];
        I[1][1] = v[ivr[1]];
        I[2][2] = v[ivr[2]];
        I[0][1] = I[1][0] = v[ivr[3]];
        I[0][2] = I[2][0] = v[ivr[4]];
        I[1][2] = I[2][1] = v[ivr[5]];
        snprintf(names, sizeof names, "%s, %s, %s, %s, %s, %s", RVM1_NAMES[ivr[0]], RVM1_NAMES[ivr[1]],
                 RVM1_NAMES[ivr[2]], RVM1_NAMES[ivr[3]], RVM1_NAMES[ivr[4]], RVM1_NAMES[ivr[5]]);
        eigvals_sym3((const double(*)[3])I, ev);
        if (!(ev[0] > 0.0))
            FAIL("%s: inertia tensor of link %d (%s) is not positive definite "
                 "(principal moments %.6g, %.6g, %.6g kg.m2)", names, i + 1, LINK_NAMES[i],
                 ev[0], ev[1], ev[2]);
        /* a rigid body's principal moments obey I_a <= I_b + I_c */
        slack = 1e-12 * (ev[0] + ev[1] + ev[2]);
        if (ev[2] > ev[0] + ev[1] + slack)
            FAIL("%s: inertia tensor of link %d (%s) breaks the triangle inequality: "
                 "principal moments %.6g > %.6g + %.6g kg.m2", names, i + 1, LINK_NAMES[i],
                 ev[2], ev[0], ev[1]);
    }
    for (i = 0; i < RVM1_NJ; i++) {
        if (!isfinite(v[VR_fv[i]]) || v[VR_fv[i]] < 0.0)
            FAIL("%s = %.17g: viscous friction must be a finite number >= 0 N.m.s/rad",
                 RVM1_NAMES[VR_fv[i]], v[VR_fv[i]]);
        if (!isfinite(v[VR_fc[i]]) || v[VR_fc[i]] < 0.0)
            FAIL("%s = %.17g: Coulomb friction must be a finite number >= 0 N.m",
                 RVM1_NAMES[VR_fc[i]], v[VR_fc[i]]);
    }
    if (!isfinite(v[VR_v_coulomb]) || !(v[VR_v_coulomb] > 0.0))
        FAIL("v_coulomb = %.17g: must be a finite number > 0 rad/s", v[VR_v_coulomb]);
    if (!isfinite(v[VR_m_payload]) || v[VR_m_payload] < 0.0)
        FAIL("m_payload = %.17g: must be a finite number >= 0 kg", v[VR_m_payload]);
    if (!isfinite(v[VR_h_max]) || !(v[VR_h_max] > 0.0))
        FAIL("h_max = %.17g: must be a finite number > 0 s", v[VR_h_max]);
    for (i = 0; i < RVM1_NJ; i++) {
        if (!isfinite(v[VR_q0[i]]))
            FAIL("%s = %.17g: initial angle must be finite", RVM1_NAMES[VR_q0[i]], v[VR_q0[i]]);
        if (!isfinite(v[VR_qd0[i]]))
            FAIL("%s = %.17g: initial velocity must be finite", RVM1_NAMES[VR_qd0[i]], v[VR_qd0[i]]);
    }
    return 0;
}

static int build_params(const double *values, Rvm1Params *p, char *msg, size_t len)
{
    if (check_params(values, msg, len)) return -1;
    read_params(values, p);
    merge_payload(p, values[VR_m_payload]);
    return 0;
}

/* -------------------------------------------------------------------------- hooks */

int model_setup(ModelData *m, const double *values, char *msg, size_t len)
{
    ModelData next;
    int i;
    if (build_params(values, &next.p, msg, len)) return -1;
    for (i = 0; i < RVM1_NJ; i++) {
        next.q[i] = values[VR_q0[i]];
        next.qd[i] = values[VR_qd0[i]];
    }
    *m = next;
    return 0;
}

static int read_inputs(const double *values, double tau[RVM1_NJ], char *msg, size_t len)
{
    int i;
    for (i = 0; i < RVM1_NJ; i++) {
        tau[i] = values[VR_tau[i]];
        if (!isfinite(tau[i]))
            FAIL("input %s = %.17g is not finite; the state was left unchanged", RVM1_NAMES[VR_tau[i]],
                 tau[i]);
    }
    return 0;
}

int model_outputs(const ModelData *m, double *values, char *msg, size_t len)
{
    const Rvm1Params *p = &m->p;
    double G[RVM1_NJ], tool[3], rpy[3];
    const double (*R)[3];
    Frames f;
    int i;
    (void)msg;
    (void)len;
    frames(p, m->q, &f);
    gravity_of_frames(p, &f, G);
    R = (const double(*)[3])f.R[4];
    for (i = 0; i < 3; i++) tool[i] = f.o[4][i] + R[i][2] * p->p_z;
    rpy[0] = atan2(R[2][1], R[2][2]);
    /* not hypot(): glibc >= 2.35 links it as hypot@GLIBC_2.35, above the binary's glibc
     * 2.17 baseline; the entries of a rotation matrix cannot overflow the plain form */
    rpy[1] = atan2(-R[2][0], sqrt(R[0][0] * R[0][0] + R[1][0] * R[1][0]));
    rpy[2] = atan2(R[1][0], R[0][0]);
    for (i = 0; i < RVM1_NJ; i++) {
        values[VR_q[i]] = m->q[i];
        values[VR_qd[i]] = m->qd[i];
        values[VR_G[i]] = G[i];
    }
    for (i = 0; i < 3; i++) {
        values[VR_p[i]] = tool[i];
        values[VR_rpy[i]] = rpy[i];
    }
    return MODEL_OK;
}

int model_qdd(const ModelData *m, double *values, char *msg, size_t len)
{
    double tau[RVM1_NJ], qdd[RVM1_NJ];
    int i;
    if (read_inputs(values, tau, msg, len)) return -1;
    if (forward_dynamics(&m->p, m->q, m->qd, tau, qdd, NULL) || !all_finite(qdd, RVM1_NJ))
        FAIL("qdd: forward dynamics failed at the current state (mass matrix not positive definite "
             "or non-finite result)");
    for (i = 0; i < RVM1_NJ; i++) values[VR_qdd[i]] = qdd[i];
    return 0;
}

int model_step(ModelData *m, const double *values, double h, char *msg, size_t len)
{
    double tau[RVM1_NJ], q[RVM1_NJ], qd[RVM1_NJ], n, dt;
    long k, steps;
    int i;
    if (!isfinite(h) || !(h > 0.0)) FAIL("communication step size must be a finite number > 0 s, got %.17g", h);
    if (read_inputs(values, tau, msg, len)) return -1;
    /* rvm1.integrate.substeps: the 1e-9 slack keeps h == h_max at one substep */
    n = ceil(h / m->p.h_max * (1.0 - 1e-9));
    if (n < 1.0) n = 1.0;
    if (!(n <= RVM1_MAX_SUBSTEPS))
        FAIL("communication step size %.17g s needs %.3g RK4 substeps of h_max = %.17g s (limit %.0f); "
             "use shorter steps or a larger h_max", h, n, m->p.h_max, RVM1_MAX_SUBSTEPS);
    steps = (long)n;
    dt = h / n;
    memcpy(q, m->q, sizeof q);
    memcpy(qd, m->qd, sizeof qd);
    for (k = 0; k < steps; k++) {
        if (rk4_step(&m->p, q, qd, tau, dt) || !all_finite(q, RVM1_NJ) || !all_finite(qd, RVM1_NJ))
        {
            snprintf(msg, len, "the state became non-finite during the step (substep %ld of %ld, tau = "
                 "[%.6g, %.6g, %.6g, %.6g, %.6g] N.m); the state was left at the start of the step",
                 k + 1, steps, tau[0], tau[1], tau[2], tau[3], tau[4]);
            return MODEL_DIVERGED;
        }
    }
    for (i = 0; i < RVM1_NJ; i++) {
        m->q[i] = q[i];
        m->qd[i] = qd[i];
    }
    return 0;
}

/* ---------------------------------------------------- model terms of a parameter set */

int model_params(Rvm1Params *p, const double *values, char *msg, size_t len)
{
    Rvm1Params next;
    if (build_params(values, &next, msg, len)) return MODEL_BAD_INPUT;
    *p = next;
    return MODEL_OK;
}

void model_gravity(const Rvm1Params *p, const double q[RVM1_NJ], double G[RVM1_NJ])
{
    Frames f;
    frames(p, q, &f);
    gravity_of_frames(p, &f, G);
}

void model_mass_matrix(const Rvm1Params *p, const double q[RVM1_NJ], double M[RVM1_NJ * RVM1_NJ])
{
    const double zero[RVM1_NJ] = {0.0, 0.0, 0.0, 0.0, 0.0};
    double Mm[RVM1_NJ][RVM1_NJ], Cqd[RVM1_NJ], G[RVM1_NJ];
    Frames f;
    frames(p, q, &f);
    terms(p, &f, zero, Mm, Cqd, G);
    memcpy(M, Mm, sizeof Mm);
}

int model_solve_mass(const Rvm1Params *p, const double q[RVM1_NJ], const double b[RVM1_NJ],
                     double x[RVM1_NJ])
{
    const double zero[RVM1_NJ] = {0.0, 0.0, 0.0, 0.0, 0.0};
    double M[RVM1_NJ][RVM1_NJ], Cqd[RVM1_NJ], G[RVM1_NJ], rhs[RVM1_NJ];
    Frames f;
    frames(p, q, &f);
    terms(p, &f, zero, M, Cqd, G);
    memcpy(rhs, b, sizeof rhs);
    return cholesky_solve((const double(*)[RVM1_NJ])M, rhs, x) ? MODEL_BAD_INPUT : MODEL_OK;
}

void model_inverse_dynamics(const Rvm1Params *p, const double q[RVM1_NJ], const double qd[RVM1_NJ],
                            const double qdd[RVM1_NJ], double tau[RVM1_NJ])
{
    double M[RVM1_NJ][RVM1_NJ], Cqd[RVM1_NJ], G[RVM1_NJ];
    Frames f;
    int i, k;
    frames(p, q, &f);
    terms(p, &f, qd, M, Cqd, G);
    for (i = 0; i < RVM1_NJ; i++) {
        double acc = 0.0;
        for (k = 0; k < RVM1_NJ; k++) acc += M[i][k] * qdd[k];
        acc += Cqd[i] + G[i];
        if (p->has_friction) acc += p->fv[i] * qd[i] + p->fc[i] * tanh(qd[i] / p->v_coulomb);
        tau[i] = acc;
    }
}

/* ------------------------------------------------------------- test entry point */

/* M(q), C(q, qd) qd and G(q) for parameter values indexed by value reference (all
 * RVM1_N_VARIABLES entries; only parameters are read). For tests through ctypes.
 * Returns 0, or -1 if the parameters are invalid (message in msg if msg != NULL). */
RVM1_TEST_EXPORT int rvm1_test_terms(const double *values, const double *q, const double *qd,
                                     double *M, double *Cqd, double *G, char *msg, size_t len)
{
    Rvm1Params p;
    Frames f;
    double Mm[RVM1_NJ][RVM1_NJ];
    char scratch[256];
    if (msg == NULL) {
        msg = scratch;
        len = sizeof scratch;
    }
    if (build_params(values, &p, msg, len)) return -1;
    frames(&p, q, &f);
    terms(&p, &f, qd, Mm, Cqd, G);
    memcpy(M, Mm, sizeof Mm);
    return 0;
}

/* Every output (q, qd, qdd, p, rpy, G) at the state q, qd: model_outputs on parameters and
 * inputs read from values (all RVM1_N_VARIABLES entries, indexed by value reference),
 * outputs written back into values. For tests through ctypes. Returns 0, or -1 if the
 * parameters or inputs are invalid (message in msg if msg != NULL). */
RVM1_TEST_EXPORT int rvm1_test_outputs(double *values, const double *q, const double *qd, char *msg,
                                       size_t len)
{
    ModelData m;
    char scratch[256];
    int i;
    if (msg == NULL) {
        msg = scratch;
        len = sizeof scratch;
    }
    if (build_params(values, &m.p, msg, len)) return -1;
    for (i = 0; i < RVM1_NJ; i++) {
        m.q[i] = q[i];
        m.qd[i] = qd[i];
    }
    if (model_outputs(&m, values, msg, len)) return -1;
    return model_qdd(&m, values, msg, len);
}
