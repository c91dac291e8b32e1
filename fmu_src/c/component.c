/* Component FMUs of the controlled arm (see component.h): the model hooks of fmu_core.c
 * for a reference table, a controller of control.h, the arm and/or a model's dynamics.
 *
 * The closed loop takes the sampled loop's step of loop.h (the one the fast loop of `rvm1
 * run` takes) with the arm linked in as its plant: the arm's q, qd and G(q) at t_k, the
 * reference row k, tau_k = output(u_k), the arm stepped over [t_k, t_k + CMP_STEP] with
 * tau_k held, the controller updated with u_k; so the closed-loop FMU reproduces `rvm1
 * run`. A controller FMU evaluates the same controller on its inputs.
 */
#define RVM1_COMPONENT_IMPL /* fmu_variables.h: no renaming of ModelData and the hooks here */
#include "fmu_variables.h"
#include "component_config.h"
#include "loop.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#define FAIL(...) do { snprintf(msg, len, __VA_ARGS__); return MODEL_BAD_INPUT; } while (0)

/* Samples one doStep may take: a longer step is refused rather than left to run for
 * hours (as the plant's RK4 substeps are, model.c). */
#define CMP_MAX_SAMPLES 1000000.0

/* The controller with its pointers into d (a copied FMU state must not point elsewhere). */
static Rvm1Controller bound(const ComponentData *d)
{
    Rvm1Controller c = d->ctrl;
    ComponentData *w = (ComponentData *)d; /* x and work are written by update only */
    switch (c.kind) {
    case RVM1_CTRL_LTI:
        c.c.lti.A = d->A;
        c.c.lti.B = d->B;
        c.c.lti.C = d->C;
        c.c.lti.D = d->D;
        c.c.lti.in_index = CMP_LTI_IN;
        c.c.lti.out_index = CMP_LTI_OUT;
        c.c.lti.x = w->x;
        c.c.lti.work = w->work;
        break;
    case RVM1_CTRL_PID_GRAVITY: c.c.pid.model = &d->model; break;
    case RVM1_CTRL_COMPUTED_TORQUE: c.c.ct.model = &d->model; break;
    case RVM1_CTRL_STATE_FEEDBACK: c.c.sf.model = &d->model; break;
    default: break; /* refused by setup_controller: no instance holds another kind */
    }
    return c;
}

static void read_vector(const double *values, const int *vr, int n, double *out)
{
    int i;
    for (i = 0; i < n; i++) out[i] = vr[i] >= 0 ? values[vr[i]] : 0.0;
}

/* A parameter set in the plant table's layout from the variables map[] points to. */
static int params_from(Rvm1Params *p, const double *values, const int *map, char *msg, size_t len)
{
    double pv[CMP_PLANT_N];
    int j;
    for (j = 0; j < CMP_PLANT_N; j++) pv[j] = map[j] >= 0 ? values[map[j]] : CMP_PLANT_START[j];
    return model_params(p, pv, msg, len);
}

/* 1 if every matrix entry is finite, else 0 with a message naming the first bad parameter. */
static int finite_params(const double *x, const int *vr, int n, char *msg, size_t len)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i])) {
            snprintf(msg, len, "%s = %.17g: must be finite", RVM1_NAMES[vr[i]], x[i]);
            return 0;
        }
    return 1;
}

static int setup_controller(ComponentData *d, const double *values, char *msg, size_t len)
{
    Rvm1Controller *c = &d->ctrl;
    char inner[512];
    int i;
    memset(c, 0, sizeof *c);
    c->kind = (Rvm1CtrlKind)CMP_CONTROLLER;
    if (CMP_CTRL_MODEL && params_from(&d->model, values, CMP_MODEL_VR, inner, sizeof inner))
        FAIL("controller model parameters (model.*): %s", inner);
    if (c->kind == RVM1_CTRL_LTI) {
        c->c.lti.nx = CMP_LTI_NX;
        c->c.lti.nv = CMP_LTI_NV;
        c->c.lti.ny = CMP_LTI_NY;
        read_vector(values, CMP_LTI_A_VR, CMP_LTI_NX * CMP_LTI_NX, d->A);
        read_vector(values, CMP_LTI_B_VR, CMP_LTI_NX * CMP_LTI_NV, d->B);
        read_vector(values, CMP_LTI_C_VR, CMP_LTI_NY * CMP_LTI_NX, d->C);
        read_vector(values, CMP_LTI_D_VR, CMP_LTI_NY * CMP_LTI_NV, d->D);
        if (!finite_params(d->A, CMP_LTI_A_VR, CMP_LTI_NX * CMP_LTI_NX, msg, len)
            || !finite_params(d->B, CMP_LTI_B_VR, CMP_LTI_NX * CMP_LTI_NV, msg, len)
            || !finite_params(d->C, CMP_LTI_C_VR, CMP_LTI_NY * CMP_LTI_NX, msg, len)
            || !finite_params(d->D, CMP_LTI_D_VR, CMP_LTI_NY * CMP_LTI_NV, msg, len))
            return MODEL_BAD_INPUT;
        memset(d->x, 0, sizeof d->x);
    } else if (c->kind == RVM1_CTRL_PID_GRAVITY) {
        Rvm1PidGravity *p = &c->c.pid;
        read_vector(values, CMP_KP_VR, RVM1_NJ, p->Kp);
        read_vector(values, CMP_KI_VR, RVM1_NJ, p->Ki);
        read_vector(values, CMP_KD_VR, RVM1_NJ, p->Kd);
        read_vector(values, CMP_LIMIT_VR, RVM1_NJ, p->limit);
        for (i = 0; i < RVM1_NJ; i++)
            if (CMP_LIMIT_VR[i] >= 0 && !(p->limit[i] >= 0.0))
                FAIL("%s = %.17g: must be a number >= 0 N.m", RVM1_NAMES[CMP_LIMIT_VR[i]], p->limit[i]);
        p->integral = CMP_INTEGRAL;
        p->gravity = (Rvm1GravitySource)CMP_GRAVITY;
        p->h = CMP_STEP;
    } else if (c->kind == RVM1_CTRL_COMPUTED_TORQUE) {
        read_vector(values, CMP_KP_VR, RVM1_NJ, c->c.ct.Kp);
        read_vector(values, CMP_KD_VR, RVM1_NJ, c->c.ct.Kd);
    } else {
        FAIL("controller law %d has no component form (CMP_CONTROLLER of this build)", (int)CMP_CONTROLLER);
    }
    return MODEL_OK;
}

int component_setup(ComponentData *d, const double *values, char *msg, size_t len)
{
    ComponentData next;
    char inner[512];
    int j;
    memset(&next, 0, sizeof next);
    for (j = 0; j < CMP_PLANT_N; j++) {
        int vr = CMP_PLANT_VR[j];
        next.pv[j] = (vr >= 0 && RVM1_CAUSALITY[vr] == RVM1_PARAMETER) ? values[vr] : CMP_PLANT_START[j];
    }
    if (CMP_PLANT && model_setup(&next.plant, next.pv, msg, len)) return MODEL_BAD_INPUT;
    if (CMP_DYNAMICS && model_params(&next.model, next.pv, inner, sizeof inner))
        FAIL("model parameters: %s", inner);
    if (CMP_CONTROLLER >= 0 && setup_controller(&next, values, msg, len)) return MODEL_BAD_INPUT;
    *d = next;
    return MODEL_OK;
}

/* Reference row of sample k (held after the last one); NULL for k < 0 (a corrupt FMU state). */
static const double *reference_row(long k)
{
    if (k < 0) return NULL;
    return CMP_REF[k < CMP_REF_ROWS ? k : CMP_REF_ROWS - 1];
}

/* The arm as the loop's plant (loop.h): y = q, qd, G; ctx is the ComponentData. */
enum { ARM_Q = 0, ARM_QD = RVM1_NJ, ARM_G = 2 * RVM1_NJ, ARM_NY = 3 * RVM1_NJ };

static int arm_read(void *ctx, double *y, char *msg, size_t len)
{
    const ComponentData *d = ctx;
    (void)msg;
    (void)len;
    memcpy(y + ARM_Q, d->plant.q, RVM1_NJ * sizeof *y);
    memcpy(y + ARM_QD, d->plant.qd, RVM1_NJ * sizeof *y);
    if (CMP_READS_G && CMP_G_FROM_MODEL) model_gravity(&d->model, d->plant.q, y + ARM_G);
    if (CMP_READS_G && !CMP_G_FROM_MODEL) memcpy(y + ARM_G, d->plant.at.G, RVM1_NJ * sizeof *y);
    return MODEL_OK;
}

static int arm_step(void *ctx, const double *tau, double t, double h, char *msg, size_t len)
{
    ComponentData *d = ctx;
    int i;
    for (i = 0; i < RVM1_NJ; i++) d->pv[CMP_PLANT_TAU[i]] = tau[i];
    return model_step(&d->plant, d->pv, t, h, msg, len);
}

static Rvm1LoopPlant arm_plant(const ComponentData *d)
{
    Rvm1LoopPlant plant = {NULL, arm_read, arm_step, ARM_Q, ARM_QD, CMP_READS_G ? ARM_G : -1};
    plant.ctx = (void *)d; /* arm_read only reads; arm_step gets the instance's own copy */
    return plant;
}

/* Sample k of the closed loop (loop.h); the last = 1: tau_k only. */
static int loop_sample(ComponentData *d, int last, double *tau, char *msg, size_t len)
{
    const double *row = reference_row(d->k);
    Rvm1Controller c = bound(d);
    Rvm1LoopPlant plant = arm_plant(d);
    double y[ARM_NY];
    char inner[512];
    int plant_rc = MODEL_OK, rc;
    if (row == NULL) FAIL("sample counter %ld is negative (an FMU state that is not this FMU's)", d->k);
    rc = rvm1_loop_sample(&c, &plant, row, d->k * CMP_STEP, CMP_STEP, last, y, tau, &plant_rc, inner,
                          sizeof inner);
    if (rc != RVM1_LOOP_OK) {
        snprintf(msg, len, "sample %ld (t = %.17g s): %s", d->k, d->k * CMP_STEP, inner);
        return rc == RVM1_LOOP_STEP_FAILED ? plant_rc : MODEL_BAD_INPUT;
    }
    d->ctrl = c;
    return MODEL_OK;
}

/* The controller FMU's input u (rvm1.controllers.signals.INPUTS layout): its inputs. */
static void controller_input(const double *values, double u[RVM1_CTRL_NU])
{
    read_vector(values, CMP_CTRL_IN_VR, RVM1_CTRL_NU, u);
}

static int finite(const double *x, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

int component_outputs(const ComponentData *d, double *values, char *msg, size_t len)
{
    double u[RVM1_CTRL_NU], tau[RVM1_NJ] = {0.0};
    int i, j;
    if (CMP_REFERENCE) {
        const double *row = reference_row(d->k);
        for (i = 0; i < 3 * RVM1_NJ; i++)
            if (CMP_REF_OUT_VR[i] >= 0) values[CMP_REF_OUT_VR[i]] = row[i];
    }
    if (CMP_CONTROLLER >= 0 && CMP_PLANT) {
        ComponentData now = *d; /* output changes no state */
        int rc = loop_sample(&now, 1, tau, msg, len);
        if (rc != MODEL_OK) return rc;
        for (i = 0; i < RVM1_NJ; i++) values[CMP_TAU_VR[i]] = tau[i];
    } else if (CMP_CONTROLLER >= 0) {
        Rvm1Controller c = bound(d);
        controller_input(values, u);
        if (!finite(u, RVM1_CTRL_NU)) FAIL("an input of the controller is not finite");
        if (rvm1_ctrl_output(&c, u, tau)) FAIL("controller kind %d has no C form", (int)c.kind);
        for (i = 0; i < RVM1_NJ; i++) values[CMP_TAU_VR[i]] = tau[i];
    }
    if (CMP_PLANT) {
        double pv[CMP_PLANT_N];
        memcpy(pv, d->pv, sizeof pv);
        for (i = 0; i < RVM1_NJ; i++) pv[CMP_PLANT_TAU[i]] = tau[i];
        if (model_outputs(&d->plant, pv, msg, len)) return MODEL_BAD_INPUT;
        for (j = 0; j < CMP_PLANT_N; j++) {
            int vr = CMP_PLANT_VR[j];
            if (vr >= 0 && RVM1_CAUSALITY[vr] == RVM1_OUTPUT) values[vr] = pv[j];
        }
        if (reference_row(d->k) == NULL) FAIL("sample counter %ld is negative (an FMU state that is not this FMU's)", d->k);
        for (i = 0; i < RVM1_NJ; i++) values[CMP_E_VR[i]] = reference_row(d->k)[i] - d->plant.q[i];
    }
    if (CMP_DYNAMICS) {
        double in[3 * RVM1_NJ], G[RVM1_NJ], tid[RVM1_NJ];
        read_vector(values, CMP_DYN_IN_VR, 3 * RVM1_NJ, in);
        if (!finite(in, 3 * RVM1_NJ)) FAIL("an input q, qd or qdd is not finite");
        model_gravity(&d->model, in, G);
        model_inverse_dynamics(&d->model, in, in + RVM1_NJ, in + 2 * RVM1_NJ, tid);
        for (i = 0; i < RVM1_NJ; i++) {
            values[CMP_DYN_G_VR[i]] = G[i];
            values[CMP_DYN_TAU_VR[i]] = tid[i];
        }
    }
    return MODEL_OK;
}

/* The lazy outputs (RVM1_LAZY of the table): the arm's qdd (a forward dynamics) only when
 * it is read, as in the plant FMU; called after component_outputs, so values holds this
 * sample's tau. */
int component_lazy_outputs(const ComponentData *d, double *values, char *msg, size_t len)
{
    double pv[CMP_PLANT_N];
    int i;
    if (!CMP_PLANT) return MODEL_OK;
    memcpy(pv, d->pv, sizeof pv);
    for (i = 0; i < RVM1_NJ; i++) pv[CMP_PLANT_TAU[i]] = values[CMP_TAU_VR[i]];
    if (model_lazy_outputs(&d->plant, pv, msg, len)) return MODEL_BAD_INPUT;
    for (i = 0; i < RVM1_NJ; i++) values[CMP_QDD_VR[i]] = pv[CMP_PLANT_QDD[i]];
    return MODEL_OK;
}

int component_step(ComponentData *d, const double *values, double t, double h, char *msg,
                   size_t len)
{
    ComponentData next = *d; /* all or nothing: a failed sample leaves d as it was */
    double m = h / CMP_STEP, u[RVM1_CTRL_NU], tau[RVM1_NJ];
    long s, samples;
    int rc;
    if (d->k < 0) FAIL("sample counter %ld is negative (an FMU state that is not this FMU's)", d->k);
    if (!(fabs(t / CMP_STEP - (double)d->k) < 0.5))
        FAIL("sample counter %ld is not the sample of the time t = %.17g s (sample %.17g): an FMU "
             "state that is not this FMU's", d->k, t, t / CMP_STEP);
    if (!isfinite(h) || !(h > 0.0) || fabs(m - floor(m + 0.5)) > 1e-6 || m < 0.5)
        FAIL("communication step size %.17g s must be a whole multiple of the sample period %.17g s",
             h, (double)CMP_STEP);
    if (!(m <= CMP_MAX_SAMPLES))
        FAIL("communication step size %.17g s is %.3g samples of %.17g s (limit %.0f); use shorter steps",
             h, m, (double)CMP_STEP, CMP_MAX_SAMPLES);
    samples = (long)floor(m + 0.5);
    for (s = 0; s < samples; s++) {
        if (CMP_CONTROLLER >= 0 && CMP_PLANT) {
            if ((rc = loop_sample(&next, 0, tau, msg, len)) != MODEL_OK) return rc;
        } else if (CMP_CONTROLLER >= 0) {
            Rvm1Controller c = bound(&next);
            controller_input(values, u);
            if (!finite(u, RVM1_CTRL_NU)) FAIL("an input of the controller is not finite");
            if (rvm1_ctrl_update(&c, u)) FAIL("controller kind %d has no C form", (int)c.kind);
            next.ctrl = c;
        }
        next.k++;
    }
    *d = next;
    return MODEL_OK;
}
