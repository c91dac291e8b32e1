/* FMI-version-independent core of the native FMU (see fmu_core.h).
 *
 * Over 400 lines on purpose: the call-sequence table, value access, logging and the FMU
 * state functions share the instance's private helpers (fail, update_outputs,
 * valid_data); split up, they would need a private header for nothing else. */
#include "fmu_core.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define STATE_MAGIC 0x524d3153u /* "RM1S" */
#define MESSAGE_SIZE 1024

/* An FMU state: the data first (the host's pointer is a pointer to it), then the link. */
typedef struct {
    FmuData d;
    FmuStateLink link;
} FmuState;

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
    char message[MESSAGE_SIZE];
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

static FmuStatus fail(const FmuInstance *inst, const char *fn, const char *message)
{
    fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: %s", fn, message);
    return FMU_ERROR;
}

static void reset_data(FmuData *d)
{
    memset(d, 0, sizeof *d);
    d->magic = STATE_MAGIC;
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
        fail(&probe, fn, "instanceName must be a non-empty string");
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
        fail(&probe, fn, "out of memory");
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

static FmuState *state_of(FmuStateLink *link)
{
    return (FmuState *)(void *)((char *)link - offsetof(FmuState, link));
}

/* A new FMU state of inst, linked into its list; NULL when out of memory. */
static FmuData *new_state(FmuInstance *inst)
{
    FmuState *s = (FmuState *)malloc(sizeof *s);
    if (s == NULL) return NULL;
    s->link.next = inst->states.next;
    s->link.prev = &inst->states;
    inst->states.next->prev = &s->link;
    inst->states.next = &s->link;
    return &s->d;
}

static void free_state(FmuData *d)
{
    FmuState *s = (FmuState *)(void *)d;
    s->link.prev->next = s->link.next;
    s->link.next->prev = s->link.prev;
    free(s);
}

void fmu_free(FmuInstance *inst)
{
    if (inst == NULL) return;
    /* FMI 2.0 and 3.0: freeing the instance frees all it allocated, states included */
    while (inst->states.next != &inst->states) free_state(&state_of(inst->states.next)->d);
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
    return fail(inst, fn, "not supported by this FMU");
}

FmuStatus fmu_set_debug_logging(FmuInstance *inst, const char *fn, int on, size_t n,
                                const char *const categories[])
{
    int mask = 0, k;
    size_t i;
    if (fmu_check(inst, fn, CALL_SET_DEBUG_LOGGING)) return FMU_ERROR;
    if (n > 0 && categories == NULL) return fail(inst, fn, "categories is NULL");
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
    if (!isfinite(start_time)) return fail(inst, fn, "startTime must be finite");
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
    char msg[MESSAGE_SIZE];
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
enum { OUTPUTS_STALE = 0, OUTPUTS_NO_QDD = 1, OUTPUTS_ALL = 2 };

/* Bring the outputs up to date with the state and inputs (lazily: only when read; qdd,
 * a full forward dynamics, only when qdd itself is read). */
static FmuStatus update_outputs(FmuInstance *inst, const char *fn, int want_qdd)
{
    char msg[MESSAGE_SIZE];
    int need = want_qdd ? OUTPUTS_ALL : OUTPUTS_NO_QDD;
    if (inst->d.outputs_valid >= need) return FMU_OK;
    if (inst->d.outputs_valid == OUTPUTS_STALE) {
        if (inst->d.mode == ST_INIT) {
            /* parameters may still change: outputs follow the current q0, qd0, ... */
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
        inst->d.outputs_valid = OUTPUTS_NO_QDD;
    }
    if (want_qdd) {
        if (model_qdd(&inst->d.model, inst->d.values, msg, sizeof msg) != MODEL_OK) {
            /* only qdd depends on the inputs: the other outputs stay readable */
            fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: qdd[1]..qdd[%d] (they depend on the inputs) "
                    "cannot be computed: %s; the outputs that do not depend on the inputs "
                    "stay readable", fn, RVM1_NJ, msg);
            return FMU_ERROR;
        }
        inst->d.outputs_valid = OUTPUTS_ALL;
    }
    return FMU_OK;
}

static int is_qdd(unsigned int vr)
{
    int i;
    for (i = 0; i < RVM1_NJ; i++)
        if (vr == VR_qdd[i]) return 1;
    return 0;
}

static FmuStatus check_refs(FmuInstance *inst, const char *fn, const unsigned int vr[], size_t nvr,
                            const void *value)
{
    size_t i;
    if (nvr > 0 && (vr == NULL || value == NULL))
        return fail(inst, fn, "valueReferences or values is NULL");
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
        int want_outputs = 0, want_qdd = 0;
        for (i = 0; i < nvr; i++)
            if (vr[i] != RVM1_VR_TIME && RVM1_CAUSALITY[vr[i]] == RVM1_OUTPUT) {
                want_outputs = 1;
                want_qdd |= is_qdd(vr[i]);
            }
        if (want_outputs && update_outputs(inst, fn, want_qdd)) return FMU_ERROR;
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
    if (vr == NULL) return fail(inst, fn, "valueReferences is NULL");
    fmu_log(inst, FMU_ERROR, LOG_ERROR,
            "%s: unknown value reference %u: this FMU has Float64 (Real) variables only", fn, vr[0]);
    return FMU_ERROR;
}

FmuStatus fmu_do_step(FmuInstance *inst, const char *fn, double t, double h)
{
    char msg[MESSAGE_SIZE];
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
    rc = model_step(&inst->d.model, inst->d.values, h, msg, sizeof msg);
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

/* ---------------------------------------------------------------------- FMU states */

static int valid_data(const FmuData *d)
{
    return d->magic == STATE_MAGIC && d->n_variables == RVM1_N_VARIABLES
           && memchr(d->token, '\0', sizeof d->token) != NULL && strcmp(d->token, RVM1_TOKEN) == 0
           && (d->mode == ST_INSTANTIATED || d->mode == ST_INIT || d->mode == ST_STEP
               || d->mode == ST_TERMINATED || d->mode == ST_ERROR || d->mode == ST_EVENT
               || d->mode == ST_CONT);
}

FmuStatus fmu_get_state(FmuInstance *inst, const char *fn, void **state)
{
    FmuData *copy;
    if (fmu_check(inst, fn, CALL_FMU_STATE)) return FMU_ERROR;
    if (state == NULL) return fail(inst, fn, "FMUState pointer is NULL");
    copy = (FmuData *)*state;
    if (copy != NULL && !valid_data(copy))
        return fail(inst, fn, "*FMUState is not NULL and not an FMU state of this FMU");
    if (copy == NULL && (copy = new_state(inst)) == NULL)
        return fail(inst, fn, "out of memory");
    *copy = inst->d;
    *state = copy;
    return FMU_OK;
}

FmuStatus fmu_set_state(FmuInstance *inst, const char *fn, const void *state)
{
    if (fmu_check(inst, fn, CALL_FMU_STATE)) return FMU_ERROR;
    if (state == NULL || !valid_data((const FmuData *)state))
        return fail(inst, fn, "not an FMU state of this FMU");
    inst->d = *(const FmuData *)state;
    return FMU_OK;
}

FmuStatus fmu_free_state(FmuInstance *inst, const char *fn, void **state)
{
    if (fmu_check(inst, fn, CALL_FMU_STATE)) return FMU_ERROR;
    if (state == NULL) return fail(inst, fn, "FMUState pointer is NULL");
    if (*state != NULL && !valid_data((const FmuData *)*state))
        return fail(inst, fn, "not an FMU state of this FMU");
    if (*state != NULL) free_state((FmuData *)*state);
    *state = NULL;
    return FMU_OK;
}

FmuStatus fmu_serialized_size(FmuInstance *inst, const char *fn, const void *state, size_t *size)
{
    if (fmu_check(inst, fn, CALL_FMU_STATE)) return FMU_ERROR;
    if (state == NULL || size == NULL) return fail(inst, fn, "FMUState or size is NULL");
    *size = sizeof(FmuData);
    return FMU_OK;
}

FmuStatus fmu_serialize(FmuInstance *inst, const char *fn, const void *state, unsigned char *bytes,
                        size_t size)
{
    if (fmu_check(inst, fn, CALL_FMU_STATE)) return FMU_ERROR;
    if (state == NULL || bytes == NULL || !valid_data((const FmuData *)state))
        return fail(inst, fn, "not an FMU state of this FMU, or no buffer");
    if (size < sizeof(FmuData)) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: buffer of %lu bytes is too small (need %lu)", fn,
                (unsigned long)size, (unsigned long)sizeof(FmuData));
        return FMU_ERROR;
    }
    memcpy(bytes, state, sizeof(FmuData));
    return FMU_OK;
}

FmuStatus fmu_deserialize(FmuInstance *inst, const char *fn, const unsigned char *bytes, size_t size,
                          void **state)
{
    FmuData data;
    if (fmu_check(inst, fn, CALL_FMU_STATE)) return FMU_ERROR;
    if (bytes == NULL || state == NULL) return fail(inst, fn, "serializedState or FMUState is NULL");
    if (size != sizeof(FmuData)) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR,
                "%s: serialized state has %lu bytes, expected %lu (not a state of this FMU build)", fn,
                (unsigned long)size, (unsigned long)sizeof(FmuData));
        return FMU_ERROR;
    }
    memcpy(&data, bytes, sizeof data);
    if (!valid_data(&data))
        return fail(inst, fn, "serialized state is corrupt or from another FMU (magic, size or token differ)");
    /* always a new state (FMI 2.0 and 3.0): *state is an output here */
    if ((*state = new_state(inst)) == NULL) return fail(inst, fn, "out of memory");
    memcpy(*state, &data, sizeof data);
    return FMU_OK;
}

/* --------------------------------------------------- model exchange and derivatives */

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
    if (nx != RVM1_NX) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: nx = %lu, but the FMU has %d continuous states "
                "(q[1..%d], qd[1..%d])", fn, (unsigned long)nx, RVM1_NX, RVM1_NJ, RVM1_NJ);
        return FMU_ERROR;
    }
    if (x == NULL) return fail(inst, fn, "the state array is NULL");
    return FMU_OK;
}

FmuStatus fmu_set_states(FmuInstance *inst, const char *fn, const double x[], size_t nx)
{
    int i;
    if (fmu_check(inst, fn, CALL_SET_STATES) || check_states(inst, fn, x, nx)) return FMU_ERROR;
    for (i = 0; i < RVM1_NX; i++)
        if (!isfinite(x[i])) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: x[%d] (%s) = %.17g is not finite; the states "
                    "were left unchanged", fn, i, RVM1_NAMES[i < RVM1_NJ ? VR_q[i] : VR_qd[i - RVM1_NJ]],
                    x[i]);
            return FMU_ERROR;
        }
    for (i = 0; i < RVM1_NJ; i++) {
        inst->d.model.q[i] = x[i];
        inst->d.model.qd[i] = x[RVM1_NJ + i];
    }
    inst->d.outputs_valid = 0;
    return FMU_OK;
}

/* The state vector is the outputs q, qd, and its derivative the outputs qd, qdd. */
static FmuStatus read_pairs(FmuInstance *inst, const char *fn, double out[], size_t nx,
                            const unsigned int *first, const unsigned int *second, int want_qdd)
{
    int i;
    if (fmu_check(inst, fn, CALL_GET_STATES) || check_states(inst, fn, out, nx)) return FMU_ERROR;
    if (update_outputs(inst, fn, want_qdd)) return FMU_ERROR;
    for (i = 0; i < RVM1_NJ; i++) {
        out[i] = inst->d.values[first[i]];
        out[RVM1_NJ + i] = inst->d.values[second[i]];
    }
    return FMU_OK;
}

FmuStatus fmu_get_states(FmuInstance *inst, const char *fn, double x[], size_t nx)
{
    return read_pairs(inst, fn, x, nx, VR_q, VR_qd, 0);
}

FmuStatus fmu_get_state_derivatives(FmuInstance *inst, const char *fn, double dx[], size_t nx)
{
    return read_pairs(inst, fn, dx, nx, VR_qd, VR_qdd, 1);
}

FmuStatus fmu_get_nominals(FmuInstance *inst, const char *fn, double x[], size_t nx)
{
    int i;
    if (fmu_check(inst, fn, CALL_GET_NOMINALS) || check_states(inst, fn, x, nx)) return FMU_ERROR;
    for (i = 0; i < RVM1_NX; i++) x[i] = 1.0; /* 1 rad, 1 rad/s: joint motions are of that order */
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

/* Seed slot of a known: 0..4 q, 5..9 qd, 10..14 tau; -1 if it is none of them. */
static int known_slot(unsigned int vr)
{
    int i;
    for (i = 0; i < RVM1_NJ; i++) {
        if (vr == VR_q[i]) return i;
        if (vr == VR_qd[i]) return RVM1_NJ + i;
        if (vr == VR_tau[i]) return 2 * RVM1_NJ + i;
    }
    return -1;
}

/* dvalues = d(every output)/d(q, qd, tau) . seed (seed by known_slot). */
static FmuStatus directional(FmuInstance *inst, const char *fn, const double seed[3 * RVM1_NJ],
                             double dvalues[RVM1_N_VARIABLES])
{
    char msg[MESSAGE_SIZE];
    if (model_directional(&inst->d.model, inst->d.values, seed, seed + RVM1_NJ, seed + 2 * RVM1_NJ,
                          dvalues, msg, sizeof msg) != MODEL_OK) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: %s", fn, msg);
        return FMU_ERROR;
    }
    return FMU_OK;
}

static FmuStatus undefined_derivative(FmuInstance *inst, const char *fn, unsigned int vr)
{
    fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: the derivative of %s is not defined at this state "
            "(roll and yaw at pitch = +-90 deg)", fn, RVM1_NAMES[vr]);
    return FMU_ERROR;
}

FmuStatus fmu_get_derivative(FmuInstance *inst, const char *fn, const unsigned int unknowns[],
                             size_t nunknowns, const unsigned int knowns[], size_t nknowns,
                             const double seed[], size_t nseed, double sens[], size_t nsens, int adjoint)
{
    double dvalues[RVM1_N_VARIABLES], s[3 * RVM1_NJ];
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
        return fail(inst, fn, "unknowns, knowns, seed or sensitivity is NULL");
    for (i = 0; i < nunknowns; i++)
        if (unknowns[i] >= RVM1_N_VARIABLES || RVM1_CAUSALITY[unknowns[i]] != RVM1_OUTPUT) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: unknown value reference %u is not an output "
                    "(the derivatives q, qd, qdd are outputs)", fn, unknowns[i]);
            return FMU_ERROR;
        }
    for (k = 0; k < nknowns; k++)
        if (known_slot(knowns[k]) < 0) {
            fmu_log(inst, FMU_ERROR, LOG_ERROR, "%s: known value reference %u is not a state "
                    "(q[i], qd[i]) or an input (tau[i])", fn, knowns[k]);
            return FMU_ERROR;
        }
    /* the model data follow q0, qd0 during initialization */
    if (update_outputs(inst, fn, 0)) return FMU_ERROR;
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
