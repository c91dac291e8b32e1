/* RV-M1 parameters: the FMU's parameter values -> Rvm1Params (C99, libm only).
 *
 * model_params reads the parameters of the variable table (rvm1_variables.h, by value
 * reference), checks them as rvm1.parameters.validate does, naming FMU variables instead
 * of file fields, and merges the payload into link 5 (rvm1.parameters.Robot._effective).
 * The dynamics (model_dynamics.c) take the result as it is.
 */
#include "model.h"
#include "rvm1_variables.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static const char *const LINK_NAMES[RVM1_NJ] = {"waist", "upper_arm", "forearm", "wrist", "hand"};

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
    double total, merged[3], d1[3], d2[3], n1, n2;
    int r, k;
    if (!(payload > 0.0)) return;
    total = p->mass[4] + payload;
    for (r = 0; r < 3; r++) merged[r] = (p->mass[4] * p->com[4][r] + payload * tip[r]) / total;
    for (r = 0; r < 3; r++) {
        d1[r] = p->com[4][r] - merged[r];
        d2[r] = tip[r] - merged[r];
    }
    n1 = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2];
    n2 = d2[0] * d2[0] + d2[1] * d2[1] + d2[2] * d2[2];
    for (r = 0; r < 3; r++)
        for (k = 0; k < 3; k++) {
            double e = (r == k) ? 1.0 : 0.0;
            p->inertia[4][r][k] += p->mass[4] * (n1 * e - d1[r] * d1[k]) + payload * (n2 * e - d2[r] * d2[k]);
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

int model_params(Rvm1Params *p, const double *values, char *msg, size_t len)
{
    Rvm1Params next;
    if (check_params(values, msg, len)) return MODEL_BAD_INPUT;
    read_params(values, &next);
    merge_payload(&next, values[VR_m_payload]);
    *p = next;
    return MODEL_OK;
}
