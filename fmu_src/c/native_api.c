/* The rvm1_* API of the native library loaded by rvm1.native (ctypes): model terms of a
 * parameter set, vectorised over samples, and the native closed loop (plant, controller
 * and reference stepped in C). Built from the same model.c and control.c as the FMUs;
 * only the functions below are exported (the library is compiled -fvisibility=hidden).
 *
 * The closed loop is rvm1.scenarios.loop._loop in C: at sample k it takes the plant
 * outputs (model_outputs, as the FMU's getReal), builds the controller input vector of
 * control.h from them and the reference row k, evaluates tau_k, steps the plant with
 * model_step (the FMU's doStep: the same RK4 substeps), and updates the controller. The
 * divergence check runs on the same blocks of samples as the Python loop, so both stop
 * at the same sample with the same verdict.
 */
#include "control.h"
#include "rvm1_variables.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#if defined _WIN32 || defined __CYGWIN__
#define RVM1_API __declspec(dllexport)
#else
#define RVM1_API __attribute__((visibility("default")))
#endif

/* Samples per divergence check (rvm1.scenarios.loop: block). */
#define RVM1_BLOCK 64
/* Reference row: q_ref, qd_ref, qdd_ref. */
#define REF_COLS (3 * RVM1_NJ)
#define MAX_OUT 64

/* ------------------------------------------------------------------ model terms */

RVM1_API size_t rvm1_params_size(void) { return sizeof(Rvm1Params); }

RVM1_API int rvm1_n_variables(void) { return RVM1_N_VARIABLES; }

/* Build the parameters p from values (RVM1_N_VARIABLES entries by value reference). */
RVM1_API int rvm1_params_init(Rvm1Params *p, const double *values, char *msg, size_t len)
{
    return model_params(p, values, msg, len);
}

/* G at n configurations q (n x 5, row-major) into G (n x 5). */
RVM1_API void rvm1_gravity(const Rvm1Params *p, long n, const double *q, double *G)
{
    long k;
    for (k = 0; k < n; k++) model_gravity(p, q + k * RVM1_NJ, G + k * RVM1_NJ);
}

/* M at n configurations into M (n x 5 x 5). */
RVM1_API void rvm1_mass_matrix(const Rvm1Params *p, long n, const double *q, double *M)
{
    long k;
    for (k = 0; k < n; k++) model_mass_matrix(p, q + k * RVM1_NJ, M + k * RVM1_NJ * RVM1_NJ);
}

/* Inverse dynamics at n states into tau (n x 5). */
RVM1_API void rvm1_inverse_dynamics(const Rvm1Params *p, long n, const double *q, const double *qd,
                                    const double *qdd, double *tau)
{
    long k;
    for (k = 0; k < n; k++)
        model_inverse_dynamics(p, q + k * RVM1_NJ, qd + k * RVM1_NJ, qdd + k * RVM1_NJ,
                               tau + k * RVM1_NJ);
}

/* One sample on fixed buffers (rvm1.native.NativeModel's per-step kernels). A single
 * pointer argument: each ctypes argument costs the interpreter about 40 ns, as much as a
 * third of G itself. */
typedef struct {
    const Rvm1Params *p;
    const double *q, *qd, *qdd;
    double *out;
} Rvm1OneSample;

RVM1_API void rvm1_gravity_one(const Rvm1OneSample *s) { model_gravity(s->p, s->q, s->out); }

RVM1_API void rvm1_inverse_dynamics_one(const Rvm1OneSample *s)
{
    model_inverse_dynamics(s->p, s->q, s->qd, s->qdd, s->out);
}

/* ------------------------------------------------------------------ closed loop */

/* One closed loop's state between calls of rvm1_loop_run (caller-allocated,
 * rvm1_loop_size() bytes; the controller's arrays stay caller-owned). */
typedef struct {
    ModelData plant;
    double values[RVM1_N_VARIABLES];
    double u[RVM1_CTRL_NU];
    Rvm1Controller ctrl;
} Rvm1Loop;

RVM1_API size_t rvm1_loop_size(void) { return sizeof(Rvm1Loop); }

/* Set up the plant from values (the FMU's start values by value reference, as the
 * runner sets them before initialisation). The controller is set by one rvm1_loop_set_*. */
RVM1_API int rvm1_loop_init(Rvm1Loop *L, const double *values, char *msg, size_t len)
{
    memset(L, 0, sizeof *L);
    memcpy(L->values, values, sizeof L->values);
    return model_setup(&L->plant, L->values, msg, len);
}

RVM1_API void rvm1_loop_set_lti(Rvm1Loop *L, int nx, int nv, int ny, const double *A, const double *B,
                                const double *C, const double *D, const int *in_index,
                                const int *out_index, double *x, double *work)
{
    Rvm1Lti *c = &L->ctrl.c.lti;
    L->ctrl.kind = RVM1_CTRL_LTI;
    c->nx = nx;
    c->nv = nv;
    c->ny = ny;
    c->A = A;
    c->B = B;
    c->C = C;
    c->D = D;
    c->in_index = in_index;
    c->out_index = out_index;
    c->x = x;
    c->work = work;
}

/* gains: Kp, Ki, Kd, limit (4 x 5). */
RVM1_API void rvm1_loop_set_pid(Rvm1Loop *L, const double *gains, int integral, int gravity,
                                const Rvm1Params *model, double h)
{
    Rvm1PidGravity *c = &L->ctrl.c.pid;
    L->ctrl.kind = RVM1_CTRL_PID_GRAVITY;
    memcpy(c->Kp, gains, sizeof c->Kp);
    memcpy(c->Ki, gains + RVM1_NJ, sizeof c->Ki);
    memcpy(c->Kd, gains + 2 * RVM1_NJ, sizeof c->Kd);
    memcpy(c->limit, gains + 3 * RVM1_NJ, sizeof c->limit);
    c->integral = integral;
    c->gravity = (Rvm1GravitySource)gravity;
    c->model = model;
    c->h = h;
    memset(c->z, 0, sizeof c->z);
}

/* gains: Kp, Kd (2 x 5). */
RVM1_API void rvm1_loop_set_ct(Rvm1Loop *L, const double *gains, const Rvm1Params *model)
{
    Rvm1ComputedTorque *c = &L->ctrl.c.ct;
    L->ctrl.kind = RVM1_CTRL_COMPUTED_TORQUE;
    memcpy(c->Kp, gains, sizeof c->Kp);
    memcpy(c->Kd, gains + RVM1_NJ, sizeof c->Kd);
    c->model = model;
}

/* K: 5 x 10 row-major. */
RVM1_API void rvm1_loop_set_sf(Rvm1Loop *L, const double *K, int gravity, const Rvm1Params *model)
{
    Rvm1StateFeedback *c = &L->ctrl.c.sf;
    L->ctrl.kind = RVM1_CTRL_STATE_FEEDBACK;
    memcpy(c->K, K, sizeof c->K);
    c->gravity = (Rvm1GravitySource)gravity;
    c->model = model;
}

/* First (sample, joint) in samples [lo, hi) whose error |q_ref - q| is not <= limit, or
 * whose tau or qd is non-finite (rvm1.scenarios.loop._divergence); 1 if found. */
static int divergence(const double *ref, const double *Y, const double *TAU, int n_out,
                      const int *q_col, const int *qd_col, long lo, long hi, double limit,
                      long *stop, double *err_out)
{
    long k;
    int j;
    for (k = lo; k < hi; k++)
        for (j = 0; j < RVM1_NJ; j++) {
            double err = fabs(ref[k * REF_COLS + j] - Y[k * n_out + q_col[j]]);
            if (!(err <= limit) || !isfinite(TAU[k * RVM1_NJ + j]) || !isfinite(Y[k * n_out + qd_col[j]])) {
                stop[0] = k;
                stop[1] = j;
                *err_out = err;
                return 1;
            }
        }
    return 0;
}

/* Run samples k_begin .. k_end - 1 of a loop of n steps of h [s] (k_begin a multiple of
 * RVM1_BLOCK, k_end <= n + 1; the last sample k = n is recorded without a step).
 * ref: (n+1) x 15 (q_ref, qd_ref, qdd_ref); out_vr: the n_out plant outputs recorded in
 * Y ((n+1) x n_out), of which q_col/qd_col are the columns of q and qd; TAU: (n+1) x 5.
 * Returns 0 (samples done), 1 (diverged at stop = (sample, joint), |error| in *stop_err),
 * 2 (diverged, then the plant step failed: msg), -1 (the plant step failed, no
 * divergence: msg; samples up to stop[0] are recorded). */
RVM1_API int rvm1_loop_run(Rvm1Loop *L, const double *ref, long n, long k_begin, long k_end, double h,
                           double limit, const unsigned int *out_vr, int n_out, const int *q_col,
                           const int *qd_col, double *Y, double *TAU, long *stop, double *stop_err,
                           char *msg, size_t len)
{
    long k;
    int i;
    if (n_out > MAX_OUT || k_end > n + 1) {
        snprintf(msg, len, "rvm1_loop_run: bad arguments (n_out %d, k_end %ld, n %ld)", n_out, k_end, n);
        return -1;
    }
    for (k = k_begin; k < k_end; k++) {
        const double *r = ref + k * REF_COLS;
        double *row = Y + k * n_out, *tau = TAU + k * RVM1_NJ;
        int rc;
        model_outputs(&L->plant, L->values, msg, len);
        for (i = 0; i < n_out; i++) row[i] = L->values[out_vr[i]];
        for (i = 0; i < RVM1_NJ; i++) {
            L->u[RVM1_IN_Q_REF + i] = r[i];
            L->u[RVM1_IN_QD_REF + i] = r[RVM1_NJ + i];
            L->u[RVM1_IN_Q + i] = L->values[VR_q[i]];
            L->u[RVM1_IN_QD + i] = L->values[VR_qd[i]];
            L->u[RVM1_IN_QDD_REF + i] = r[2 * RVM1_NJ + i];
            L->u[RVM1_IN_G + i] = L->values[VR_G[i]];
        }
        rvm1_ctrl_output(&L->ctrl, L->u, tau);
        if (k == n) break;
        for (i = 0; i < RVM1_NJ; i++) L->values[VR_tau[i]] = tau[i];
        rc = model_step(&L->plant, L->values, h, msg, len);
        if (rc != MODEL_OK) {
            /* a blown-up state can make the plant fail: report it as divergence if it is one */
            long lo = (k / RVM1_BLOCK) * RVM1_BLOCK;
            if (divergence(ref, Y, TAU, n_out, q_col, qd_col, lo, k + 1, limit, stop, stop_err))
                return 2;
            stop[0] = k + 1;
            return -1;
        }
        rvm1_ctrl_update(&L->ctrl, L->u);
        if (k % RVM1_BLOCK == RVM1_BLOCK - 1 &&
            divergence(ref, Y, TAU, n_out, q_col, qd_col, k - RVM1_BLOCK + 1, k + 1, limit, stop,
                       stop_err))
            return 1;
    }
    if (k_end == n + 1 &&
        divergence(ref, Y, TAU, n_out, q_col, qd_col, (n / RVM1_BLOCK) * RVM1_BLOCK, n + 1, limit,
                   stop, stop_err))
        return 1;
    return 0;
}
