/* FMI-version-independent core of the native FMU (see fmu_core.h): the instance, its
 * call-sequence table, logging, value access by value reference and doStep; the FMU
 * states are fmu_state.c's, model exchange and the derivatives fmu_me.c's. Of the model
 * the core knows its table (fmu_variables.h: names, causalities, start values, the
 * outputs computed only when read) and its hooks, nothing else. */
#include "fmu_core.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *const CATEGORY_NAMES[] = {"logStatusError", "logStatusWarning", "logCalls"};
#define N_CATEGORIES ((int)(sizeof CATEGORY_NAMES / sizeof CATEGORY_NAMES[0]))

/* Call-sequence table: the states each call is allowed in (FMI 2.0 section 4.2.4 and
 * FMI 3.0 section 4.2, co-simulation). Every call checks its entry in fmu_check. */
static const int ALLOWED[N_CALLS] = {
    [CALL_SET_DEBUG_LOGGING] = ST_ANY,
    [CALL_SETUP_EXPERIMENT] = ST_INSTANTIATED,
    [CALL_ENTER_INIT] = ST_INSTANTIATED,
    [CALL_EXIT_INIT] = ST_INIT,
    [CALL_TERMINATE] = ST_STEP | ST_EVENT | ST_CONT | ST_ERROR,
    [CALL_RESET] = ST_ANY,
    [CALL_GET_REAL] = ST_INIT | ST_STEP | ST_EVENT | ST_CONT | ST_TERMINATED | ST_ERROR,
    [CALL_SET_REAL] = ST_INSTANTIATED | ST_INIT | ST_STEP | ST_EVENT | ST_CONT,
    [CALL_OTHER_TYPE] = ST_ANY,
    [CALL_DO_STEP] = ST_STEP,
    [CALL_FMU_STATE] = ST_ANY,
    [CALL_GET_STATUS] = ST_ANY,
    /* model exchange (FMI 2.0 section 3.2.3, FMI 3.0 section 3.2) */
    [CALL_NEW_DISCRETE_STATES] = ST_EVENT,
    [CALL_ENTER_CONTINUOUS] = ST_EVENT,
    [CALL_ENTER_EVENT] = ST_EVENT | ST_CONT,
    [CALL_COMPLETED_STEP] = ST_CONT,
    [CALL_SET_TIME] = ST_EVENT | ST_CONT,
    [CALL_SET_STATES] = ST_EVENT | ST_CONT,
    [CALL_GET_STATES] = ST_INIT | ST_EVENT | ST_CONT | ST_TERMINATED | ST_ERROR,
    [CALL_GET_NOMINALS] = ST_ANY,
    [CALL_DERIVATIVE] = ST_INIT | ST_STEP | ST_EVENT | ST_CONT | ST_TERMINATED | ST_ERROR,
};

static const char *mode_name(int mode)
{
    switch (mode) {
    case ST_INSTANTIATED: return "Instantiated";
    case ST_INIT: return "Initialization Mode";
    case ST_STEP: return "Step Mode";
    case ST_TERMINATED: return "Terminated";
    case ST_ERROR: return "Error";
    case ST_EVENT: return "Event Mode";
    case ST_CONT: return "Continuous-Time Mode";
    default: return "unknown";
    }
}

void fmu_log(const FmuInstance *inst, FmuStatus status, int category, const char *fmt, ...)
{
    char message[FMU_MESSAGE_SIZE];
    const char *name = "logCalls";
    va_list args;
    int k;
    if (inst == NULL || inst->emit == NULL) return;
    /* errors and warnings are always reported; other categories only when switched on */
    if (status < FMU_WARNING && !(inst->log_mask & category)) return;
    for (k = 0; k < N_CATEGORIES; k++)
        if (category == (1 << k)) name = CATEGORY_NAMES[k];
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    inst->emit(inst, status, name, message);
}

FmuStatus fmu_fail(const FmuInstance *inst, const char *fn, const char *message)
{
    fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: %s", fn, message);
    return FMU_ERROR;
}

static void reset_data(FmuData *d)
{
    memset(d, 0, sizeof *d);
    d->magic = FMU_STATE_MAGIC;
    d->n_variables = RVM1_N_VARIABLES;
    strncpy(d->token, RVM1_TOKEN, sizeof d->token - 1);
    d->mode = ST_INSTANTIATED;
    memcpy(d->values, RVM1_START, sizeof d->values);
}

FmuInstance *fmu_instantiate(const char *name, const char *token, FmuEmit *emit, void *host_env,
                             void (*host_fn)(void), int logging_on, const char *fn)
{
    FmuInstance probe, *inst;
    size_t n;
    /* a stack instance lets the refusals below reach the importer's logger */
    memset(&probe, 0, sizeof probe);
    probe.name = (char *)(name ? name : "?");
    probe.emit = emit;
    probe.host_env = host_env;
    probe.host_fn = host_fn;
    if (name == NULL || name[0] == '\0') {
        fmu_fail(&probe, fn, "instanceName must be a non-empty string");
        return NULL;
    }
    if (token == NULL || strcmp(token, RVM1_TOKEN) != 0) {
        fmu_log(&probe, FMU_ERROR, LOG_ERROR,
                "%s: instantiation token/GUID '%s' does not match this FMU's '%s' "
                "(modelDescription.xml and binary are from different builds)",
                fn, token ? token : "(null)", RVM1_TOKEN);
        return NULL;
    }
    inst = (FmuInstance *)calloc(1, sizeof *inst);
    n = strlen(name) + 1;
    if (inst == NULL || (inst->name = (char *)malloc(n)) == NULL) {
        free(inst);
        fmu_fail(&probe, fn, "out of memory");
        return NULL;
    }
    memcpy(inst->name, name, n);
    inst->emit = emit;
    inst->host_env = host_env;
    inst->host_fn = host_fn;
    inst->log_mask = logging_on ? LOG_ALL : (LOG_ERROR | LOG_WARNING);
    inst->states.next = inst->states.prev = &inst->states;
    reset_data(&inst->d);
    fmu_log(inst, FMU_OK, LOG_CALLS, "%s: instance '%s' created", fn, name);
    return inst;
}

void fmu_free(FmuInstance *inst)
{
    if (inst == NULL) return;
    /* FMI 2.0 and 3.0: freeing the instance frees all it allocated, the FMU states the
     * host did not free included (each a block that starts with its link, fmu_state.c) */
    while (inst->states.next != &inst->states) {
        FmuStateLink *state = inst->states.next;
        inst->states.next = state->next;
        free(state);
    }
    free(inst->name);
    free(inst);
}

FmuStatus fmu_check(FmuInstance *inst, const char *fn, FmuCall call)
{
    if (inst == NULL) return FMU_ERROR; /* nothing to log to */
    if ((unsigned)call >= N_CALLS || !(inst->d.mode & ALLOWED[call])) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: illegal call sequence: not allowed in state %s",
                fn, mode_name(inst->d.mode));
        return FMU_ERROR;
    }
    fmu_log(inst, FMU_OK, LOG_CALLS, "%s", fn);
    return FMU_OK;
}

FmuStatus fmu_unsupported(FmuInstance *inst, const char *fn)
{
    if (inst == NULL) return FMU_ERROR;
    return fmu_fail(inst, fn, "not supported by this FMU");
}

FmuStatus fmu_set_debug_logging(FmuInstance *inst, const char *fn, int on, size_t n,
                                const char *const categories[])
{
    int mask = 0, k;
    size_t i;
    if (fmu_check(inst, fn, CALL_SET_DEBUG_LOGGING)) return FMU_ERROR;
    if (n > 0 && categories == NULL) return fmu_fail(inst, fn, "categories is NULL");
    for (i = 0; i < n; i++) {
        int found = 0;
        for (k = 0; k < N_CATEGORIES; k++)
            if (categories[i] && strcmp(categories[i], CATEGORY_NAMES[k]) == 0) {
                mask |= 1 << k;
                found = 1;
            }
        if (!found) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR,
                    "%s: unknown log category '%s' (known: logStatusError, logStatusWarning, logCalls)",
                    fn, categories[i] ? categories[i] : "(null)");
            return FMU_ERROR;
        }
    }
    if (n == 0) mask = LOG_ALL;
    inst->log_mask = on ? (LOG_ERROR | LOG_WARNING | mask) : (LOG_ERROR | LOG_WARNING);
    return FMU_OK;
}

FmuStatus fmu_setup_experiment(FmuInstance *inst, const char *fn, double start_time)
{
    if (fmu_check(inst, fn, CALL_SETUP_EXPERIMENT)) return FMU_ERROR;
    if (!isfinite(start_time)) return fmu_fail(inst, fn, "startTime must be finite");
    inst->d.time = start_time;
    return FMU_OK;
}

FmuStatus fmu_enter_init(FmuInstance *inst, const char *fn)
{
    if (fmu_check(inst, fn, CALL_ENTER_INIT)) return FMU_ERROR;
    inst->d.mode = ST_INIT;
    inst->d.outputs_valid = 0;
    return FMU_OK;
}

FmuStatus fmu_exit_init(FmuInstance *inst, const char *fn)
{
    char msg[FMU_MESSAGE_SIZE];
    if (fmu_check(inst, fn, CALL_EXIT_INIT)) return FMU_ERROR;
    if (model_setup(&inst->d.model, inst->d.values, msg, sizeof msg) != MODEL_OK) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: invalid parameter: %s", fn, msg);
        return FMU_ERROR;
    }
    /* model exchange leaves initialization into Event Mode, co-simulation into Step Mode */
    inst->d.mode = inst->model_exchange ? ST_EVENT : ST_STEP;
    inst->d.outputs_valid = 0;
    return FMU_OK;
}

FmuStatus fmu_terminate(FmuInstance *inst, const char *fn)
{
    if (fmu_check(inst, fn, CALL_TERMINATE)) return FMU_ERROR;
    inst->d.mode = ST_TERMINATED;
    return FMU_OK;
}

FmuStatus fmu_reset(FmuInstance *inst, const char *fn)
{
    if (fmu_check(inst, fn, CALL_RESET)) return FMU_ERROR;
    reset_data(&inst->d);
    return FMU_OK;
}

/* Outputs cached for the current state and inputs (FmuData.outputs_valid). */
enum { OUTPUTS_STALE = 0, OUTPUTS_EAGER = 1, OUTPUTS_ALL = 2 };

FmuStatus fmu_update_outputs(FmuInstance *inst, const char *fn, int lazy)
{
    char msg[FMU_MESSAGE_SIZE];
    int need = lazy ? OUTPUTS_ALL : OUTPUTS_EAGER;
    if (inst->d.outputs_valid >= need) return FMU_OK;
    if (inst->d.outputs_valid == OUTPUTS_STALE) {
        if (inst->d.mode == ST_INIT) {
            /* parameters may still change: outputs follow the current start values */
            if (model_setup(&inst->d.model, inst->d.values, msg, sizeof msg) != MODEL_OK) {
                fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: cannot compute outputs: invalid parameter: %s",
                        fn, msg);
                return FMU_ERROR;
            }
        }
        if (model_outputs(&inst->d.model, inst->d.values, msg, sizeof msg) != MODEL_OK) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: cannot compute outputs: %s", fn, msg);
            return FMU_ERROR;
        }
        inst->d.outputs_valid = OUTPUTS_EAGER;
    }
    if (lazy) {
        if (model_lazy_outputs(&inst->d.model, inst->d.values, msg, sizeof msg) != MODEL_OK) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: %s; the other outputs stay readable", fn, msg);
            return FMU_ERROR;
        }
        inst->d.outputs_valid = OUTPUTS_ALL;
    }
    return FMU_OK;
}

static FmuStatus check_refs(FmuInstance *inst, const char *fn, const unsigned int vr[], size_t nvr,
                            const void *value)
{
    size_t i;
    if (nvr > 0 && (vr == NULL || value == NULL))
        return fmu_fail(inst, fn, "valueReferences or values is NULL");
    for (i = 0; i < nvr; i++)
        if (vr[i] >= RVM1_N_VARIABLES && vr[i] != RVM1_VR_TIME) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: unknown value reference %u (valid: 0..%d, the last being time)", fn,
                    vr[i], RVM1_N_VARIABLES);
            return FMU_ERROR;
        }
    return FMU_OK;
}

FmuStatus fmu_get_real(FmuInstance *inst, const char *fn, const unsigned int vr[], size_t nvr,
                       double value[])
{
    size_t i;
    if (fmu_check(inst, fn, CALL_GET_REAL)) return FMU_ERROR;
    if (check_refs(inst, fn, vr, nvr, value)) return FMU_ERROR;
    {
        int want_outputs = 0, want_lazy = 0;
        for (i = 0; i < nvr; i++)
            if (vr[i] != RVM1_VR_TIME && RVM1_CAUSALITY[vr[i]] == RVM1_OUTPUT) {
                want_outputs = 1;
                want_lazy |= RVM1_LAZY[vr[i]];
            }
        if (want_outputs && fmu_update_outputs(inst, fn, want_lazy)) return FMU_ERROR;
    }
    for (i = 0; i < nvr; i++) value[i] = vr[i] == RVM1_VR_TIME ? inst->d.time : inst->d.values[vr[i]];
    return FMU_OK;
}

FmuStatus fmu_set_real(FmuInstance *inst, const char *fn, const unsigned int vr[], size_t nvr,
                       const double value[])
{
    size_t i;
    if (fmu_check(inst, fn, CALL_SET_REAL)) return FMU_ERROR;
    if (check_refs(inst, fn, vr, nvr, value)) return FMU_ERROR;
    /* all or nothing: check every reference before changing any value */
    for (i = 0; i < nvr; i++) {
        int causality;
        if (vr[i] == RVM1_VR_TIME) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: the independent variable time (value reference %u) "
                    "cannot be set", fn, vr[i]);
            return FMU_ERROR;
        }
        causality = RVM1_CAUSALITY[vr[i]];
        if (causality == RVM1_OUTPUT) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: %s (value reference %u) is an output and cannot be set",
                    fn, RVM1_NAMES[vr[i]], vr[i]);
            return FMU_ERROR;
        }
        if (causality == RVM1_PARAMETER && (inst->d.mode & (ST_STEP | ST_EVENT | ST_CONT))) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR,
                    "%s: %s (value reference %u) is a fixed parameter and cannot be set after "
                    "initialization", fn, RVM1_NAMES[vr[i]], vr[i]);
            return FMU_ERROR;
        }
    }
    for (i = 0; i < nvr; i++) inst->d.values[vr[i]] = value[i];
    if (nvr > 0) inst->d.outputs_valid = 0;
    return FMU_OK;
}

FmuStatus fmu_no_such_type(FmuInstance *inst, const char *fn, const unsigned int vr[], size_t nvr)
{
    if (fmu_check(inst, fn, CALL_OTHER_TYPE)) return FMU_ERROR;
    if (nvr == 0) return FMU_OK;
    if (vr == NULL) return fmu_fail(inst, fn, "valueReferences is NULL");
    fmu_log(inst, FMU_ERROR, LOG_ERROR,
            "%s: unknown value reference %u: this FMU has Float64 (Real) variables only", fn, vr[0]);
    return FMU_ERROR;
}

FmuStatus fmu_do_step(FmuInstance *inst, const char *fn, double t, double h)
{
    char msg[FMU_MESSAGE_SIZE];
    double tol;
    int rc;
    if (fmu_check(inst, fn, CALL_DO_STEP)) return FMU_ERROR;
    if (!isfinite(h) || !(h > 0.0)) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR,
                "%s: communicationStepSize must be a finite number > 0 s, got %.17g", fn, h);
        return FMU_ERROR;
    }
    tol = 1e-9 * (fabs(inst->d.time) > 1.0 ? fabs(inst->d.time) : 1.0);
    if (!isfinite(t) || fabs(t - inst->d.time) > tol) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR,
                "%s: currentCommunicationPoint %.17g s does not match the FMU's time %.17g s", fn, t,
                inst->d.time);
        return FMU_ERROR;
    }
    rc = model_step(&inst->d.model, inst->d.values, t, h, msg, sizeof msg);
    if (rc == MODEL_DIVERGED) {
        /* FMI semantics of Error: only get, reset, set FMU state, terminate or free now */
        inst->d.mode = ST_ERROR;
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: at t = %.17g s: %s", fn, t, msg);
        return FMU_ERROR;
    }
    if (rc != MODEL_OK) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: at t = %.17g s: %s", fn, t, msg);
        return FMU_ERROR;
    }
    inst->d.time = t + h;
    inst->d.outputs_valid = 0;
    return FMU_OK;
}
