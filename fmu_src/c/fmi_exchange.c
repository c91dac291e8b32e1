/* FMI calls through an FMU's own function pointers (fmi_exchange.h): the plant of the
 * fast loop (native_api.c), and one call per communication step for a loop driven from
 * Python over any FMU.
 *
 * The Python loop (rvm1.scenarios.loop) sets the plant's inputs, steps it and reads its
 * outputs every step: three FMI calls. Each ctypes call costs a few tenths of a
 * microsecond of the interpreter, about as much as the FMI function's own work, so the
 * three are made here in one ctypes call.
 */

#include "fmi_exchange.h"

#include <stdio.h>

#if defined(_WIN32)
#define RVM1_API __declspec(dllexport)
#else
#define RVM1_API __attribute__((visibility("default")))
#endif

/* Status above which a call failed (fmi2Warning = fmi3Warning = 1). */
#define WARNING 1

/* One plant read and step of each FMI version (loop.h: read, step). */
static int fmi2_read(void *ctx, double *y, char *msg, size_t len)
{
    Rvm1Fmi2Exchange *x = ctx;
    if ((x->status = x->get(x->instance, x->vr_out, x->n_out, y)) <= WARNING) return 0;
    snprintf(msg, len, "fmi2GetReal returned status %d", x->status);
    return RVM1_FMI_GET;
}

static int fmi2_step(void *ctx, const double *tau, double t, double h, char *msg, size_t len)
{
    Rvm1Fmi2Exchange *x = ctx;
    if ((x->status = x->set(x->instance, x->vr_in, x->n_in, tau)) > WARNING) {
        snprintf(msg, len, "fmi2SetReal returned status %d", x->status);
        return RVM1_FMI_SET;
    }
    if ((x->status = x->step(x->instance, t, h, 1)) > WARNING) {
        snprintf(msg, len, "fmi2DoStep returned status %d", x->status);
        return RVM1_FMI_DO_STEP;
    }
    return 0;
}

static int fmi3_read(void *ctx, double *y, char *msg, size_t len)
{
    Rvm1Fmi3Exchange *x = ctx;
    if ((x->status = x->get(x->instance, x->vr_out, x->n_out, y, x->n_out)) <= WARNING) return 0;
    snprintf(msg, len, "fmi3GetFloat64 returned status %d", x->status);
    return RVM1_FMI_GET;
}

static int fmi3_step(void *ctx, const double *tau, double t, double h, char *msg, size_t len)
{
    Rvm1Fmi3Exchange *x = ctx;
    if ((x->status = x->set(x->instance, x->vr_in, x->n_in, tau, x->n_in)) > WARNING) {
        snprintf(msg, len, "fmi3SetFloat64 returned status %d", x->status);
        return RVM1_FMI_SET;
    }
    x->status = x->step(x->instance, t, h, true, &x->flags[0], &x->flags[1], &x->flags[2],
                        &x->last_successful_time);
    if (x->status > WARNING || x->flags[1] || x->flags[2]) {
        snprintf(msg, len, "fmi3DoStep returned status %d%s%s", x->status,
                 x->flags[1] ? ", terminateSimulation" : "", x->flags[2] ? ", earlyReturn" : "");
        return RVM1_FMI_DO_STEP;
    }
    return 0;
}

/* Set the inputs to in[], step from t over h, read the outputs into out[].
 * Returns 0, or which call failed (1 set, 2 doStep, 3 get) with its status in *status. */
RVM1_API int rvm1_fmi2_set_step_get(Rvm1Fmi2Exchange *x, const double *in, double t, double h,
                                    double *out, int *status)
{
    int rc = fmi2_step(x, in, t, h, NULL, 0);
    if (rc == 0) rc = fmi2_read(x, out, NULL, 0);
    *status = x->status;
    return rc;
}

RVM1_API int rvm1_fmi3_set_step_get(Rvm1Fmi3Exchange *x, const double *in, double t, double h,
                                    double *out, int *status)
{
    int rc = fmi3_step(x, in, t, h, NULL, 0);
    if (rc == 0) rc = fmi3_read(x, out, NULL, 0);
    *status = x->status;
    return rc;
}

/* The tables of RealIO.bind: step k sets the inputs to row k of the input table, steps from
 * t over h, reads the outputs into row k + 1 of the output table and copies the columns
 * a controller reads before its reference inputs into place (rvm1.scenarios.loop_table).
 * The caller sets t and h before each call; k is the only argument besides the struct, as
 * ctypes passes a Python int without conversion, and each argument set from Python costs
 * about as much as a getReal. */
typedef struct {
    void *exchange;             /* Rvm1Fmi2Exchange or Rvm1Fmi3Exchange */
    const char *in_base;        /* row 0 of the input table */
    ptrdiff_t in_stride;        /* bytes per row */
    int n_in_rows;
    char *out_base;             /* the first output column of row 0 of the output table */
    ptrdiff_t out_stride;
    int n_out_rows;
    double t, h;
    int status;                 /* the failed call's status */
    int n_copies;               /* after the read: out[copy_dst[i]] = out[copy_src[i]], */
    const int *copy_dst;        /* columns counted from the first output column */
    const int *copy_src;
} Rvm1Rows;

static int copied(const Rvm1Rows *r, double *out, int rc)
{
    int i;
    if (rc == 0)
        for (i = 0; i < r->n_copies; i++) out[r->copy_dst[i]] = out[r->copy_src[i]];
    return rc;
}

/* Returns 0, the failed call (1 set, 2 doStep, 3 get, status in r->status), or -1 if row k
 * or k + 1 is outside its table. */
RVM1_API int rvm1_fmi2_step_row(Rvm1Rows *r, int k)
{
    double *out;
    if (k < 0 || k >= r->n_in_rows || k + 1 >= r->n_out_rows) return -1;
    out = (double *)(r->out_base + (k + 1) * r->out_stride);
    return copied(r, out, rvm1_fmi2_set_step_get((Rvm1Fmi2Exchange *)r->exchange,
                                                 (const double *)(r->in_base + k * r->in_stride),
                                                 r->t, r->h, out, &r->status));
}

RVM1_API int rvm1_fmi3_step_row(Rvm1Rows *r, int k)
{
    double *out;
    if (k < 0 || k >= r->n_in_rows || k + 1 >= r->n_out_rows) return -1;
    out = (double *)(r->out_base + (k + 1) * r->out_stride);
    return copied(r, out, rvm1_fmi3_set_step_get((Rvm1Fmi3Exchange *)r->exchange,
                                                 (const double *)(r->in_base + k * r->in_stride),
                                                 r->t, r->h, out, &r->status));
}

/* ------------------------------------------------------------------ loop plants */

void rvm1_fmi2_plant(Rvm1LoopPlant *plant, Rvm1Fmi2Exchange *x)
{
    plant->ctx = x;
    plant->read = fmi2_read;
    plant->step = fmi2_step;
}

void rvm1_fmi3_plant(Rvm1LoopPlant *plant, Rvm1Fmi3Exchange *x)
{
    plant->ctx = x;
    plant->read = fmi3_read;
    plant->step = fmi3_step;
}
