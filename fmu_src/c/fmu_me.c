/* Model exchange and directional / adjoint derivatives of the native FMU's core
 * (fmu_core.h), for a model whose fmu_variables.h defines RVM1_MODEL_EXCHANGE and its
 * states (FMU_STATE_VR, FMU_DERIVATIVE_VR, FMU_INPUT_VR); without it every function here
 * refuses as unsupported. */
#include "fmu_core.h"

#include <math.h>
#include <string.h>

#ifdef RVM1_MODEL_EXCHANGE

FmuStatus fmu_me_call(FmuInstance *inst, const char *fn, FmuCall call)
{
    if (fmu_check(inst, fn, call)) return FMU_ERROR;
    if (call == CALL_ENTER_CONTINUOUS) inst->d.mode = ST_CONT;
    if (call == CALL_ENTER_EVENT) inst->d.mode = ST_EVENT;
    return FMU_OK;
}

FmuStatus fmu_set_time(FmuInstance *inst, const char *fn, double t)
{
    if (fmu_check(inst, fn, CALL_SET_TIME)) return FMU_ERROR;
    if (!isfinite(t)) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: time must be finite, got %.17g s", fn, t);
        return FMU_ERROR;
    }
    inst->d.time = t; /* the dynamics are autonomous: outputs stay valid */
    return FMU_OK;
}

static FmuStatus check_states(FmuInstance *inst, const char *fn, const void *x, size_t nx)
{
    if (nx != FMU_NX) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: nx = %lu, but the FMU has %d continuous states", fn,
                (unsigned long)nx, FMU_NX);
        return FMU_ERROR;
    }
    if (x == NULL) return fmu_fail(inst, fn, "the state array is NULL");
    return FMU_OK;
}

FmuStatus fmu_set_states(FmuInstance *inst, const char *fn, const double x[], size_t nx)
{
    int i;
    if (fmu_check(inst, fn, CALL_SET_STATES) || check_states(inst, fn, x, nx)) return FMU_ERROR;
    for (i = 0; i < FMU_NX; i++)
        if (!isfinite(x[i])) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: x[%d] (%s) = %.17g is not finite; the states "
                    "were left unchanged", fn, i, RVM1_NAMES[FMU_STATE_VR[i]], x[i]);
            return FMU_ERROR;
        }
    model_set_states(&inst->d.model, x);
    inst->d.outputs_valid = 0;
    return FMU_OK;
}

/* out[i] = the output FMU_STATE_VR[i] (the states) or FMU_DERIVATIVE_VR[i] (their derivatives). */
static FmuStatus read_outputs(FmuInstance *inst, const char *fn, double out[], size_t nx,
                              const unsigned int vr[FMU_NX])
{
    int i, lazy = 0;
    if (fmu_check(inst, fn, CALL_GET_STATES) || check_states(inst, fn, out, nx)) return FMU_ERROR;
    for (i = 0; i < FMU_NX; i++) lazy |= RVM1_LAZY[vr[i]];
    if (fmu_update_outputs(inst, fn, lazy)) return FMU_ERROR;
    for (i = 0; i < FMU_NX; i++) out[i] = inst->d.values[vr[i]];
    return FMU_OK;
}

FmuStatus fmu_get_states(FmuInstance *inst, const char *fn, double x[], size_t nx)
{
    return read_outputs(inst, fn, x, nx, FMU_STATE_VR);
}

FmuStatus fmu_get_state_derivatives(FmuInstance *inst, const char *fn, double dx[], size_t nx)
{
    return read_outputs(inst, fn, dx, nx, FMU_DERIVATIVE_VR);
}

FmuStatus fmu_get_nominals(FmuInstance *inst, const char *fn, double x[], size_t nx)
{
    int i;
    if (fmu_check(inst, fn, CALL_GET_NOMINALS) || check_states(inst, fn, x, nx)) return FMU_ERROR;
    for (i = 0; i < FMU_NX; i++) x[i] = 1.0; /* states of order one (the plant's: 1 rad, 1 rad/s) */
    return FMU_OK;
}

FmuStatus fmu_get_event_indicators(FmuInstance *inst, const char *fn, size_t n)
{
    if (fmu_check(inst, fn, CALL_GET_STATES)) return FMU_ERROR;
    if (n != 0) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: %lu event indicators asked for; the FMU has none", fn,
                (unsigned long)n);
        return FMU_ERROR;
    }
    return FMU_OK;
}

/* Seeds over the knowns: the states x (FMU_STATE_VR), then the inputs (FMU_INPUT_VR). */
#define N_SEED (FMU_NX + FMU_NU)

/* Seed slot of a known value reference; -1 if it is neither a state nor an input. */
static int known_slot(unsigned int vr)
{
    int i;
    for (i = 0; i < FMU_NX; i++)
        if (vr == FMU_STATE_VR[i]) return i;
    for (i = 0; i < FMU_NU; i++)
        if (vr == FMU_INPUT_VR[i]) return FMU_NX + i;
    return -1;
}

/* dvalues = d(every output)/d(knowns) . seed (seed by known_slot). */
static FmuStatus directional(FmuInstance *inst, const char *fn, const double seed[N_SEED],
                             double dvalues[RVM1_N_VARIABLES])
{
    char msg[FMU_MESSAGE_SIZE];
    if (model_directional(&inst->d.model, inst->d.values, seed, dvalues, msg, sizeof msg) != MODEL_OK) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: %s", fn, msg);
        return FMU_ERROR;
    }
    return FMU_OK;
}

static FmuStatus undefined_derivative(FmuInstance *inst, const char *fn, unsigned int vr)
{
    fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: the derivative of %s is not defined at this state "
            "(the model's value is not finite)", fn, RVM1_NAMES[vr]);
    return FMU_ERROR;
}

FmuStatus fmu_get_derivative(FmuInstance *inst, const char *fn, const unsigned int unknowns[],
                             size_t nunknowns, const unsigned int knowns[], size_t nknowns,
                             const double seed[], size_t nseed, double sens[], size_t nsens, int adjoint)
{
    double dvalues[RVM1_N_VARIABLES], s[N_SEED];
    size_t i, k;
    if (fmu_check(inst, fn, CALL_DERIVATIVE)) return FMU_ERROR;
    if (nseed != (adjoint ? nunknowns : nknowns) || nsens != (adjoint ? nknowns : nunknowns)) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: %lu seeds and %lu sensitivities for %lu unknowns "
                "and %lu knowns (all variables are scalars)", fn, (unsigned long)nseed,
                (unsigned long)nsens, (unsigned long)nunknowns, (unsigned long)nknowns);
        return FMU_ERROR;
    }
    if ((nunknowns > 0 && unknowns == NULL) || (nknowns > 0 && knowns == NULL)
        || (nseed > 0 && seed == NULL) || (nsens > 0 && sens == NULL))
        return fmu_fail(inst, fn, "unknowns, knowns, seed or sensitivity is NULL");
    for (i = 0; i < nunknowns; i++)
        if (unknowns[i] >= RVM1_N_VARIABLES || RVM1_CAUSALITY[unknowns[i]] != RVM1_OUTPUT) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: unknown value reference %u is not an output "
                    "(the state derivatives are outputs)", fn, unknowns[i]);
            return FMU_ERROR;
        }
    for (k = 0; k < nknowns; k++)
        if (known_slot(knowns[k]) < 0) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: known value reference %u is neither a "
                    "continuous state nor an input", fn, knowns[k]);
            return FMU_ERROR;
        }
    /* the model data follow the start values during initialization */
    if (fmu_update_outputs(inst, fn, 0)) return FMU_ERROR;
    if (!adjoint) {
        memset(s, 0, sizeof s);
        for (k = 0; k < nknowns; k++) s[known_slot(knowns[k])] += seed[k];
        if (directional(inst, fn, s, dvalues)) return FMU_ERROR;
        for (i = 0; i < nunknowns; i++) {
            if (!isfinite(dvalues[unknowns[i]])) return undefined_derivative(inst, fn, unknowns[i]);
            sens[i] = dvalues[unknowns[i]];
        }
        return FMU_OK;
    }
    /* adjoint: one forward pass per known, sens_k = sum_i seed_i dunknown_i/dknown_k */
    for (k = 0; k < nknowns; k++) {
        double acc = 0.0;
        memset(s, 0, sizeof s);
        s[known_slot(knowns[k])] = 1.0;
        if (directional(inst, fn, s, dvalues)) return FMU_ERROR;
        for (i = 0; i < nunknowns; i++) {
            if (!isfinite(dvalues[unknowns[i]])) return undefined_derivative(inst, fn, unknowns[i]);
            acc += seed[i] * dvalues[unknowns[i]];
        }
        sens[k] = acc;
    }
    return FMU_OK;
}

#else /* a component FMU: co-simulation only */

FmuStatus fmu_me_call(FmuInstance *inst, const char *fn, FmuCall call)
{
    (void)call;
    return fmu_unsupported(inst, fn);
}

FmuStatus fmu_set_time(FmuInstance *inst, const char *fn, double t)
{
    (void)t;
    return fmu_unsupported(inst, fn);
}

FmuStatus fmu_set_states(FmuInstance *inst, const char *fn, const double x[], size_t nx)
{
    (void)x, (void)nx;
    return fmu_unsupported(inst, fn);
}

FmuStatus fmu_get_states(FmuInstance *inst, const char *fn, double x[], size_t nx)
{
    (void)x, (void)nx;
    return fmu_unsupported(inst, fn);
}

FmuStatus fmu_get_state_derivatives(FmuInstance *inst, const char *fn, double dx[], size_t nx)
{
    (void)dx, (void)nx;
    return fmu_unsupported(inst, fn);
}

FmuStatus fmu_get_nominals(FmuInstance *inst, const char *fn, double x[], size_t nx)
{
    (void)x, (void)nx;
    return fmu_unsupported(inst, fn);
}

FmuStatus fmu_get_event_indicators(FmuInstance *inst, const char *fn, size_t n)
{
    (void)n;
    return fmu_unsupported(inst, fn);
}

FmuStatus fmu_get_derivative(FmuInstance *inst, const char *fn, const unsigned int unknowns[],
                             size_t nunknowns, const unsigned int knowns[], size_t nknowns,
                             const double seed[], size_t nseed, double sens[], size_t nsens, int adjoint)
{
    (void)unknowns, (void)nunknowns, (void)knowns, (void)nknowns, (void)seed, (void)nseed;
    (void)sens, (void)nsens, (void)adjoint;
    return fmu_unsupported(inst, fn);
}

#endif
