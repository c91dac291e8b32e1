/* RV-M1 plant model: the hooks of the plant FMU (model.h) over the dynamics (C99, libm only).
 *
 * The FMU's side of the model: parameters from the variable table (model_params.c), the
 * state q, qd with the terms of the dynamics at it (model_dynamics.c), the outputs, the
 * lazily read qdd and the RK4 substeps of a communication step, and the two test entry
 * points. Variable names and value references come from the generated rvm1_variables.h;
 * nothing here holds mutable global state.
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

#define FAIL(...) do { snprintf(msg, len, __VA_ARGS__); return MODEL_BAD_INPUT; } while (0)

static int all_finite(const double *x, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

int model_setup(ModelData *m, const double *values, char *msg, size_t len)
{
    ModelData next;
    int i;
    if (model_params(&next.p, values, msg, len) != MODEL_OK) return MODEL_BAD_INPUT;
    for (i = 0; i < RVM1_NJ; i++) {
        next.q[i] = values[VR_q0[i]];
        next.qd[i] = values[VR_qd0[i]];
    }
    model_terms_at(&next.p, next.q, next.qd, &next.at);
    *m = next;
    return MODEL_OK;
}

void model_set_states(ModelData *m, const double x[RVM1_NX])
{
    memcpy(m->q, x, sizeof m->q);
    memcpy(m->qd, x + RVM1_NJ, sizeof m->qd);
    model_terms_at(&m->p, m->q, m->qd, &m->at);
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
    return MODEL_OK;
}

int model_outputs(const ModelData *m, double *values, char *msg, size_t len)
{
    const Rvm1Frames *f = &m->at.f;
    const double (*R)[3] = (const double(*)[3])f->R[4];
    int i;
    (void)msg;
    (void)len;
    for (i = 0; i < 3; i++) values[VR_p[i]] = f->o[4][i] + R[i][2] * m->p.p_z;
    values[VR_rpy[0]] = atan2(R[2][1], R[2][2]);
    /* not hypot(): glibc >= 2.35 links it as hypot@GLIBC_2.35, above the binary's glibc
     * 2.17 baseline; the entries of a rotation matrix cannot overflow the plain form */
    values[VR_rpy[1]] = atan2(-R[2][0], sqrt(R[0][0] * R[0][0] + R[1][0] * R[1][0]));
    values[VR_rpy[2]] = atan2(R[1][0], R[0][0]);
    for (i = 0; i < RVM1_NJ; i++) {
        values[VR_q[i]] = m->q[i];
        values[VR_qd[i]] = m->qd[i];
        values[VR_G[i]] = m->at.G[i];
    }
    return MODEL_OK;
}

int model_lazy_outputs(const ModelData *m, double *values, char *msg, size_t len)
{
    double tau[RVM1_NJ], qdd[RVM1_NJ];
    char why[512];
    int i;
    if (read_inputs(values, tau, why, sizeof why) == MODEL_OK) {
        if (model_forward(&m->p, &m->at, m->qd, tau, qdd) == MODEL_OK && all_finite(qdd, RVM1_NJ)) {
            for (i = 0; i < RVM1_NJ; i++) values[VR_qdd[i]] = qdd[i];
            return MODEL_OK;
        }
        snprintf(why, sizeof why, "forward dynamics failed at the current state (mass matrix not "
                 "positive definite or non-finite result)");
    }
    FAIL("qdd[1]..qdd[%d] (they depend on the inputs) cannot be computed: %s", RVM1_NJ, why);
}

int model_step(ModelData *m, const double *values, double t, double h, char *msg, size_t len)
{
    double tau[RVM1_NJ], q0[RVM1_NJ], qd0[RVM1_NJ], n, dt;
    long k, steps;
    (void)t;
    if (!isfinite(h) || !(h > 0.0)) FAIL("communication step size must be a finite number > 0 s, got %.17g", h);
    if (read_inputs(values, tau, msg, len)) return MODEL_BAD_INPUT;
    /* rvm1.integrate.substeps: the 1e-9 slack keeps h == h_max at one substep */
    n = ceil(h / m->p.h_max * (1.0 - 1e-9));
    if (n < 1.0) n = 1.0;
    if (!(n <= RVM1_MAX_SUBSTEPS))
        FAIL("communication step size %.17g s needs %.3g RK4 substeps of h_max = %.17g s (limit %.0f); "
             "use shorter steps or a larger h_max", h, n, m->p.h_max, RVM1_MAX_SUBSTEPS);
    steps = (long)n;
    dt = h / n;
    /* all or nothing: a failed substep puts back the state of the start of the step */
    memcpy(q0, m->q, sizeof q0);
    memcpy(qd0, m->qd, sizeof qd0);
    for (k = 0; k < steps; k++) {
        if (model_rk4(&m->p, m->q, m->qd, &m->at, tau, dt) != MODEL_OK || !all_finite(m->q, RVM1_NJ)
            || !all_finite(m->qd, RVM1_NJ)) {
            snprintf(msg, len, "the state became non-finite during the step (substep %ld of %ld, tau = "
                 "[%.6g, %.6g, %.6g, %.6g, %.6g] N.m); the state was left at the start of the step",
                 k + 1, steps, tau[0], tau[1], tau[2], tau[3], tau[4]);
            memcpy(m->q, q0, sizeof q0);
            memcpy(m->qd, qd0, sizeof qd0);
            model_terms_at(&m->p, m->q, m->qd, &m->at);
            return MODEL_DIVERGED;
        }
    }
    return MODEL_OK;
}

/* ------------------------------------------------------------- test entry points */

/* M(q), C(q, qd) qd and G(q) for parameter values indexed by value reference (all
 * RVM1_N_VARIABLES entries; only parameters are read). For tests through ctypes.
 * Returns 0, or -1 if the parameters are invalid (message in msg if msg != NULL). */
RVM1_TEST_EXPORT int rvm1_test_terms(const double *values, const double *q, const double *qd,
                                     double *M, double *Cqd, double *G, char *msg, size_t len)
{
    Rvm1Params p;
    Rvm1Terms at;
    char scratch[256];
    if (msg == NULL) {
        msg = scratch;
        len = sizeof scratch;
    }
    if (model_params(&p, values, msg, len) != MODEL_OK) return -1;
    model_terms_at(&p, q, qd, &at);
    memcpy(M, at.M, sizeof at.M);
    memcpy(Cqd, at.Cqd, sizeof at.Cqd);
    memcpy(G, at.G, sizeof at.G);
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
    double x[RVM1_NX];
    char scratch[256];
    if (msg == NULL) {
        msg = scratch;
        len = sizeof scratch;
    }
    if (model_params(&m.p, values, msg, len) != MODEL_OK) return -1;
    memcpy(x, q, RVM1_NJ * sizeof *x);
    memcpy(x + RVM1_NJ, qd, RVM1_NJ * sizeof *x);
    model_set_states(&m, x);
    if (model_outputs(&m, values, msg, len)) return -1;
    return model_lazy_outputs(&m, values, msg, len) == MODEL_OK ? 0 : -1;
}
