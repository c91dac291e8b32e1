/* The live report page's closed loop (docs/live_page.md): compiled with the native
 * library's sources (native_api.c, loop.c, control.c, model.c) into one WebAssembly
 * module that the page embeds. The page drives rvm1_loop_set_gains and rvm1_loop_run of
 * native_api.c, the loop `rvm1 run` takes; only the plant differs: instead of a plant
 * FMU reached through its FMI functions, the model linked in (as the closed-loop FMU
 * links it, component.c), read with model_outputs and stepped with model_step, the
 * calls the plant FMU's getReal and doStep make. So the page's run is `rvm1 run`'s.
 *
 * Not part of the native library or of any FMU (rvm1.wasm_build compiles it).
 */
#include "loop.h"
#include "rvm1_variables.h"

#include <string.h>

#define RVM1_API __attribute__((visibility("default")))

/* The plant: the model's instance data and its variable table (parameters by value
 * reference, tau written by each step, outputs by each read). */
typedef struct {
    ModelData m;
    double values[RVM1_N_VARIABLES];
} Rvm1WebPlant;

/* The columns of the plant's output row y: q, qd, the tool point p, G. */
enum { WEB_Q = 0, WEB_QD = 5, WEB_P = 10, WEB_G = 13, WEB_NY = 18 };

RVM1_API size_t rvm1_web_plant_size(void) { return sizeof(Rvm1WebPlant); }

/* The layout of y: cols[0..4] = n_out and the first column of q, qd, p, G. */
RVM1_API void rvm1_web_layout(int *cols)
{
    cols[0] = WEB_NY;
    cols[1] = WEB_Q;
    cols[2] = WEB_QD;
    cols[3] = WEB_P;
    cols[4] = WEB_G;
}

static int web_read(void *ctx, double *y, char *msg, size_t len)
{
    Rvm1WebPlant *P = ctx;
    int i, rc = model_outputs(&P->m, P->values, msg, len);
    if (rc != MODEL_OK) return rc;
    for (i = 0; i < RVM1_NJ; i++) {
        y[WEB_Q + i] = P->values[VR_q[i]];
        y[WEB_QD + i] = P->values[VR_qd[i]];
        y[WEB_G + i] = P->values[VR_G[i]];
    }
    for (i = 0; i < 3; i++) y[WEB_P + i] = P->values[VR_p[i]];
    return MODEL_OK;
}

static int web_step(void *ctx, const double *tau, double t, double h, char *msg, size_t len)
{
    Rvm1WebPlant *P = ctx;
    int i;
    for (i = 0; i < RVM1_NJ; i++) P->values[VR_tau[i]] = tau[i];
    return model_step(&P->m, P->values, t, h, msg, len);
}

/* The plant of loop L: the model of the parameter values (RVM1_N_VARIABLES entries by
 * value reference, q0 and qd0 the start), at rest at q0. Returns MODEL_OK, or
 * MODEL_BAD_INPUT with msg naming the parameter (nothing set). */
RVM1_API int rvm1_web_set_plant(Rvm1Loop *L, Rvm1WebPlant *P, const double *values, char *msg, size_t len)
{
    int rc;
    memcpy(P->values, values, sizeof P->values);
    if ((rc = model_setup(&P->m, P->values, msg, len)) != MODEL_OK) return rc;
    L->plant.ctx = P;
    L->plant.read = web_read;
    L->plant.step = web_step;
    L->plant.q_col = WEB_Q;
    L->plant.qd_col = WEB_QD;
    L->plant.g_col = WEB_G;
    return MODEL_OK;
}
