/* One call per communication step for a loop driven from Python over any FMU.
 *
 * The Python loop (rvm1.scenarios.loop) sets the plant's inputs, steps it and reads its
 * outputs every step: three FMI calls. Each ctypes call costs a few tenths of a
 * microsecond of the interpreter, about as much as the FMI function's own work, so the
 * three are made here, through the FMU's own function pointers, in one ctypes call.
 * Nothing here knows the rvm1 plant: it works for any FMI 2.0 or 3.0 co-simulation FMU.
 * Part of the native library (rvm1.native), not of the FMUs.
 */

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#if defined(_WIN32)
#define RVM1_API __declspec(dllexport)
#else
#define RVM1_API __attribute__((visibility("default")))
#endif

typedef int (*Fmi2SetReal)(void *, const unsigned int *, size_t, const double *);
typedef int (*Fmi2GetReal)(void *, const unsigned int *, size_t, double *);
typedef int (*Fmi2DoStep)(void *, double, double, int);
typedef int (*Fmi3SetFloat64)(void *, const uint32_t *, size_t, const double *, size_t);
typedef int (*Fmi3GetFloat64)(void *, const uint32_t *, size_t, double *, size_t);
typedef int (*Fmi3DoStep)(void *, double, double, bool, bool *, bool *, bool *, double *);

/* The FMI 2.0 calls of one instance (filled by rvm1.scenarios.host.RealIO). */
typedef struct {
    void *instance;
    Fmi2SetReal set;
    Fmi2DoStep step;
    Fmi2GetReal get;
    const unsigned int *vr_in;
    size_t n_in;
    const unsigned int *vr_out;
    size_t n_out;
} Rvm1Fmi2Exchange;

typedef struct {
    void *instance;
    Fmi3SetFloat64 set;
    Fmi3DoStep step;
    Fmi3GetFloat64 get;
    const uint32_t *vr_in;
    size_t n_in;
    const uint32_t *vr_out;
    size_t n_out;
    bool flags[3];             /* eventHandlingNeeded, terminateSimulation, earlyReturn */
    double last_successful_time;
} Rvm1Fmi3Exchange;

/* Status above which a call failed (fmi2Warning = fmi3Warning = 1). */
#define WARNING 1

/* Set the inputs to in[], step from t over h, read the outputs into out[].
 * Returns 0, or which call failed (1 set, 2 doStep, 3 get) with its status in *status. */
RVM1_API int rvm1_fmi2_set_step_get(const Rvm1Fmi2Exchange *x, const double *in, double t,
                                    double h, double *out, int *status)
{
    if ((*status = x->set(x->instance, x->vr_in, x->n_in, in)) > WARNING) return 1;
    if ((*status = x->step(x->instance, t, h, 1)) > WARNING) return 2;
    if ((*status = x->get(x->instance, x->vr_out, x->n_out, out)) > WARNING) return 3;
    return 0;
}

RVM1_API int rvm1_fmi3_set_step_get(Rvm1Fmi3Exchange *x, const double *in, double t, double h,
                                    double *out, int *status)
{
    if ((*status = x->set(x->instance, x->vr_in, x->n_in, in, x->n_in)) > WARNING) return 1;
    if ((*status = x->step(x->instance, t, h, true, &x->flags[0], &x->flags[1], &x->flags[2],
                           &x->last_successful_time)) > WARNING)
        return 2;
    if ((*status = x->get(x->instance, x->vr_out, x->n_out, out, x->n_out)) > WARNING) return 3;
    return 0;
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
    return copied(r, out, rvm1_fmi2_set_step_get((const Rvm1Fmi2Exchange *)r->exchange,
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
