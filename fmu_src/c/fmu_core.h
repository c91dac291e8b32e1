/* FMI-version-independent core of the native FMU: one instance, its call-sequence state
 * machine, value access by value reference, logging (fmu_core.c), FMU states
 * (fmu_state.c), model exchange and derivatives (fmu_me.c). fmi2_glue.c and fmi3_glue.c
 * map the FMI 2.0 and FMI 3.0 entry points onto these functions. The model is its
 * variable table and its hooks (model_setup, model_outputs, model_lazy_outputs,
 * model_step; for model exchange model_set_states and model_directional), both from
 * fmu_variables.h: the plant's (model.h) or a component's (component.h) alike. No global
 * mutable state: everything lives in the instance, so instances are independent and may
 * run in different threads.
 */
#ifndef RVM1_FMU_CORE_H
#define RVM1_FMU_CORE_H

#include <stddef.h>

/* Generated per FMU: the variable table (RVM1_N_VARIABLES, RVM1_NAMES, RVM1_CAUSALITY,
 * RVM1_START, RVM1_LAZY: the outputs model_lazy_outputs computes, only when one of them
 * is read) and the model hooks. For the plant it includes model.h and rvm1_variables.h
 * and lists the continuous states; a component FMU (reference, controller, model, closed
 * loop; component.h) maps ModelData and the model_* hooks onto its own. */
#include "fmu_variables.h"

/* Same numbers as fmi2Status and fmi3Status (OK, Warning, Discard, Error, Fatal). */
typedef enum { FMU_OK = 0, FMU_WARNING = 1, FMU_DISCARD = 2, FMU_ERROR = 3, FMU_FATAL = 4 } FmuStatus;

/* Call-sequence states (bit flags, so a function lists the states it is allowed in). */
enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT = 1 << 1,
    ST_STEP = 1 << 2,
    ST_TERMINATED = 1 << 3,
    ST_ERROR = 1 << 4,
    ST_EVENT = 1 << 5, /* model exchange: Event Mode */
    ST_CONT = 1 << 6,  /* model exchange: Continuous-Time Mode */
    ST_ANY = (1 << 7) - 1
};

/* A model whose fmu_variables.h defines RVM1_MODEL_EXCHANGE (the plant) also offers model
 * exchange and directional derivatives: its fmu_variables.h lists the FMU_NX continuous
 * states (FMU_STATE_VR), their derivatives (FMU_DERIVATIVE_VR, outputs) and the FMU_NU
 * inputs (FMU_INPUT_VR) by value reference. For the other FMUs the ME and derivative
 * functions below refuse as unsupported. */
#ifdef RVM1_MODEL_EXCHANGE
#define FMU_HAS_MODEL_EXCHANGE 1
#else
#define FMU_HAS_MODEL_EXCHANGE 0
#define FMU_NX 0
#endif

/* The core's FMI calls, each with one entry in the call-sequence table of fmu_core.c
 * (the states it is allowed in, in the manner of the Reference FMUs' state masks). */
typedef enum {
    CALL_SET_DEBUG_LOGGING,
    CALL_SETUP_EXPERIMENT,
    CALL_ENTER_INIT,
    CALL_EXIT_INIT,
    CALL_TERMINATE,
    CALL_RESET,
    CALL_GET_REAL,
    CALL_SET_REAL,
    CALL_OTHER_TYPE, /* get/set of Integer, Boolean, String ...: refused by value reference */
    CALL_DO_STEP,
    CALL_FMU_STATE,  /* get, set, free, serialize, deserialize an FMU state */
    CALL_GET_STATUS,
    CALL_NEW_DISCRETE_STATES, /* model exchange from here on */
    CALL_ENTER_CONTINUOUS,
    CALL_ENTER_EVENT,
    CALL_COMPLETED_STEP,
    CALL_SET_TIME,
    CALL_SET_STATES,
    CALL_GET_STATES,     /* continuous states and their derivatives */
    CALL_GET_NOMINALS,
    CALL_DERIVATIVE,     /* directional and adjoint derivatives (ME and CS) */
    N_CALLS
} FmuCall;

/* Log categories (bit flags); names as in the modelDescription's LogCategories. */
enum { LOG_ERROR = 1 << 0, LOG_WARNING = 1 << 1, LOG_CALLS = 1 << 2, LOG_ALL = (1 << 3) - 1 };

/* internal names, prefixed (see model.h) */
#define fmu_check RVM1_NAME(fmu_check)
#define fmu_deserialize RVM1_NAME(fmu_deserialize)
#define fmu_do_step RVM1_NAME(fmu_do_step)
#define fmu_enter_init RVM1_NAME(fmu_enter_init)
#define fmu_exit_init RVM1_NAME(fmu_exit_init)
#define fmu_free RVM1_NAME(fmu_free)
#define fmu_free_state RVM1_NAME(fmu_free_state)
#define fmu_get_real RVM1_NAME(fmu_get_real)
#define fmu_get_state RVM1_NAME(fmu_get_state)
#define fmu_instantiate RVM1_NAME(fmu_instantiate)
#define fmu_log RVM1_NAME(fmu_log)
#define fmu_no_such_type RVM1_NAME(fmu_no_such_type)
#define fmu_reset RVM1_NAME(fmu_reset)
#define fmu_serialize RVM1_NAME(fmu_serialize)
#define fmu_serialized_size RVM1_NAME(fmu_serialized_size)
#define fmu_set_debug_logging RVM1_NAME(fmu_set_debug_logging)
#define fmu_set_real RVM1_NAME(fmu_set_real)
#define fmu_set_state RVM1_NAME(fmu_set_state)
#define fmu_setup_experiment RVM1_NAME(fmu_setup_experiment)
#define fmu_terminate RVM1_NAME(fmu_terminate)
#define fmu_unsupported RVM1_NAME(fmu_unsupported)
#define fmu_me_call RVM1_NAME(fmu_me_call)
#define fmu_set_time RVM1_NAME(fmu_set_time)
#define fmu_set_states RVM1_NAME(fmu_set_states)
#define fmu_get_states RVM1_NAME(fmu_get_states)
#define fmu_get_state_derivatives RVM1_NAME(fmu_get_state_derivatives)
#define fmu_get_nominals RVM1_NAME(fmu_get_nominals)
#define fmu_get_event_indicators RVM1_NAME(fmu_get_event_indicators)
#define fmu_get_derivative RVM1_NAME(fmu_get_derivative)
#define fmu_fail RVM1_NAME(fmu_fail)
#define fmu_update_outputs RVM1_NAME(fmu_update_outputs)

struct FmuInstance;
/* Hands a formatted message to the importer's logger (written per FMI version). */
typedef void FmuEmit(const struct FmuInstance *inst, FmuStatus status, const char *category,
                     const char *message);

#define FMU_STATE_MAGIC 0x524d3153u /* "RM1S": first word of every FmuData */
#define FMU_MESSAGE_SIZE 1024

/* Everything an FMU state must capture; plain data, copied and serialised as bytes. */
typedef struct {
    unsigned int magic;
    unsigned int n_variables;
    char token[64];
    int mode;
    int outputs_valid;
    double time;
    double values[RVM1_N_VARIABLES];
    ModelData model;
} FmuData;

/* Links the FMU states an instance handed out, so fmu_free frees those the host did not. */
typedef struct FmuStateLink {
    struct FmuStateLink *prev, *next;
} FmuStateLink;

typedef struct FmuInstance {
    char *name;
    FmuEmit *emit;
    void *host_env;
    void (*host_fn)(void);
    int log_mask;
    int model_exchange;  /* instantiated for model exchange (else co-simulation) */
    FmuStateLink states; /* circular list head of the live FMU states */
    FmuData d;
} FmuInstance;

RVM1_INTERNAL FmuInstance *fmu_instantiate(const char *name, const char *token, FmuEmit *emit, void *host_env,
                             void (*host_fn)(void), int logging_on, const char *fn);
RVM1_INTERNAL void fmu_free(FmuInstance *inst);

RVM1_INTERNAL void fmu_log(const FmuInstance *inst, FmuStatus status, int category, const char *fmt, ...)
#if defined __GNUC__
    __attribute__((format(printf, 4, 5)))
#endif
    ;
/* FMU_OK if inst is in a state the call-sequence table allows for call, else logs and
 * returns FMU_ERROR. */
RVM1_INTERNAL FmuStatus fmu_check(FmuInstance *inst, const char *fn, FmuCall call);
RVM1_INTERNAL FmuStatus fmu_unsupported(FmuInstance *inst, const char *fn);
RVM1_INTERNAL FmuStatus fmu_set_debug_logging(FmuInstance *inst, const char *fn, int on, size_t n,
                                const char *const categories[]);

RVM1_INTERNAL FmuStatus fmu_setup_experiment(FmuInstance *inst, const char *fn, double start_time);
RVM1_INTERNAL FmuStatus fmu_enter_init(FmuInstance *inst, const char *fn);
RVM1_INTERNAL FmuStatus fmu_exit_init(FmuInstance *inst, const char *fn);
RVM1_INTERNAL FmuStatus fmu_terminate(FmuInstance *inst, const char *fn);
RVM1_INTERNAL FmuStatus fmu_reset(FmuInstance *inst, const char *fn);

RVM1_INTERNAL FmuStatus fmu_get_real(FmuInstance *inst, const char *fn, const unsigned int vr[], size_t nvr,
                       double value[]);
RVM1_INTERNAL FmuStatus fmu_set_real(FmuInstance *inst, const char *fn, const unsigned int vr[], size_t nvr,
                       const double value[]);
/* Refuses any value reference: the FMU has Float64 variables only. */
RVM1_INTERNAL FmuStatus fmu_no_such_type(FmuInstance *inst, const char *fn, const unsigned int vr[], size_t nvr);

RVM1_INTERNAL FmuStatus fmu_do_step(FmuInstance *inst, const char *fn, double t, double h);

/* Model exchange (FMI 2.0 section 3, FMI 3.0 section 3). The FMU has no events: new
 * discrete states report nothing to do, a completed integrator step never asks for event
 * mode; the calls only move through the modes. call is one of CALL_NEW_DISCRETE_STATES,
 * CALL_ENTER_CONTINUOUS, CALL_ENTER_EVENT, CALL_COMPLETED_STEP. */
RVM1_INTERNAL FmuStatus fmu_me_call(FmuInstance *inst, const char *fn, FmuCall call);
RVM1_INTERNAL FmuStatus fmu_set_time(FmuInstance *inst, const char *fn, double t);
/* x: the FMU_STATE_VR variables (the plant's q[1..5] [rad], qd[1..5] [rad/s]); nx must be
 * FMU_NX. */
RVM1_INTERNAL FmuStatus fmu_set_states(FmuInstance *inst, const char *fn, const double x[], size_t nx);
RVM1_INTERNAL FmuStatus fmu_get_states(FmuInstance *inst, const char *fn, double x[], size_t nx);
/* dx: the FMU_DERIVATIVE_VR outputs at the current state and inputs (the plant's qd, qdd). */
RVM1_INTERNAL FmuStatus fmu_get_state_derivatives(FmuInstance *inst, const char *fn, double dx[], size_t nx);
RVM1_INTERNAL FmuStatus fmu_get_nominals(FmuInstance *inst, const char *fn, double x[], size_t nx);
/* The FMU has no event indicators: only n = 0 is accepted. */
RVM1_INTERNAL FmuStatus fmu_get_event_indicators(FmuInstance *inst, const char *fn, size_t n);
/* Directional (adjoint = 0: sens = J seed, nseed = nknowns, nsens = nunknowns) or adjoint
 * (adjoint = 1: sens = J^T seed, nseed = nunknowns, nsens = nknowns) derivative of the
 * outputs `unknowns` with respect to the states and inputs `knowns` (value references of
 * FMU_STATE_VR or FMU_INPUT_VR). As exact as model_directional. */
RVM1_INTERNAL FmuStatus fmu_get_derivative(FmuInstance *inst, const char *fn, const unsigned int unknowns[],
                                           size_t nunknowns, const unsigned int knowns[], size_t nknowns,
                                           const double seed[], size_t nseed, double sens[], size_t nsens,
                                           int adjoint);

RVM1_INTERNAL FmuStatus fmu_get_state(FmuInstance *inst, const char *fn, void **state);
RVM1_INTERNAL FmuStatus fmu_set_state(FmuInstance *inst, const char *fn, const void *state);
RVM1_INTERNAL FmuStatus fmu_free_state(FmuInstance *inst, const char *fn, void **state);
RVM1_INTERNAL FmuStatus fmu_serialized_size(FmuInstance *inst, const char *fn, const void *state, size_t *size);
RVM1_INTERNAL FmuStatus fmu_serialize(FmuInstance *inst, const char *fn, const void *state, unsigned char *bytes,
                        size_t size);
RVM1_INTERNAL FmuStatus fmu_deserialize(FmuInstance *inst, const char *fn, const unsigned char *bytes, size_t size,
                          void **state);

/* Shared by the core's files. */
/* Logs "fn: message" as an error; returns FMU_ERROR. */
RVM1_INTERNAL FmuStatus fmu_fail(const FmuInstance *inst, const char *fn, const char *message);
/* Bring the outputs up to date with the state and inputs (only when read); lazy = 1:
 * also those of model_lazy_outputs. FMU_ERROR (logged) if the model fails. */
RVM1_INTERNAL FmuStatus fmu_update_outputs(FmuInstance *inst, const char *fn, int lazy);
/* Frees every FMU state inst handed out (fmu_free). */

#endif
