/* FMI-version-independent core of the native FMU: one instance, its call-sequence state
 * machine, value access by value reference, logging and FMU states. fmi2_glue.c and
 * fmi3_glue.c map the FMI 2.0 and FMI 3.0 entry points onto these functions; the model
 * itself is behind the hooks of model.h. No global mutable state: everything lives in
 * the instance, so instances are independent and may run in different threads.
 */
#ifndef RVM1_FMU_CORE_H
#define RVM1_FMU_CORE_H

#include <stddef.h>

#include "model.h"
#include "rvm1_variables.h"

/* Same numbers as fmi2Status and fmi3Status (OK, Warning, Discard, Error, Fatal). */
typedef enum { FMU_OK = 0, FMU_WARNING = 1, FMU_DISCARD = 2, FMU_ERROR = 3, FMU_FATAL = 4 } FmuStatus;

/* Call-sequence states (bit flags, so a function lists the states it is allowed in). */
enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INIT = 1 << 1,
    ST_STEP = 1 << 2,
    ST_TERMINATED = 1 << 3,
    ST_ERROR = 1 << 4,
    ST_ANY = (1 << 5) - 1
};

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
    N_CALLS
} FmuCall;

/* Log categories (bit flags); names as in the modelDescription's LogCategories. */
enum { LOG_ERROR = 1 << 0, LOG_WARNING = 1 << 1, LOG_CALLS = 1 << 2, LOG_ALL = (1 << 3) - 1 };

struct FmuInstance;
/* Hands a formatted message to the importer's logger (written per FMI version). */
typedef void FmuEmit(const struct FmuInstance *inst, FmuStatus status, const char *category,
                     const char *message);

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

typedef struct FmuInstance {
    char *name;
    FmuEmit *emit;
    void *host_env;
    void (*host_fn)(void);
    int log_mask;
    FmuData d;
} FmuInstance;

FmuInstance *fmu_instantiate(const char *name, const char *token, FmuEmit *emit, void *host_env,
                             void (*host_fn)(void), int logging_on, const char *fn);
void fmu_free(FmuInstance *inst);

void fmu_log(const FmuInstance *inst, FmuStatus status, int category, const char *fmt, ...)
#if defined __GNUC__
    __attribute__((format(printf, 4, 5)))
#endif
    ;
/* FMU_OK if inst is in a state the call-sequence table allows for call, else logs and
 * returns FMU_ERROR. */
FmuStatus fmu_check(FmuInstance *inst, const char *fn, FmuCall call);
FmuStatus fmu_unsupported(FmuInstance *inst, const char *fn);
FmuStatus fmu_set_debug_logging(FmuInstance *inst, const char *fn, int on, size_t n,
                                const char *const categories[]);

FmuStatus fmu_setup_experiment(FmuInstance *inst, const char *fn, double start_time);
FmuStatus fmu_enter_init(FmuInstance *inst, const char *fn);
FmuStatus fmu_exit_init(FmuInstance *inst, const char *fn);
FmuStatus fmu_terminate(FmuInstance *inst, const char *fn);
FmuStatus fmu_reset(FmuInstance *inst, const char *fn);

FmuStatus fmu_get_real(FmuInstance *inst, const char *fn, const unsigned int vr[], size_t nvr,
                       double value[]);
FmuStatus fmu_set_real(FmuInstance *inst, const char *fn, const unsigned int vr[], size_t nvr,
                       const double value[]);
/* Refuses any value reference: the FMU has Float64 variables only. */
FmuStatus fmu_no_such_type(FmuInstance *inst, const char *fn, const unsigned int vr[], size_t nvr);

FmuStatus fmu_do_step(FmuInstance *inst, const char *fn, double t, double h);

FmuStatus fmu_get_state(FmuInstance *inst, const char *fn, void **state);
FmuStatus fmu_set_state(FmuInstance *inst, const char *fn, const void *state);
FmuStatus fmu_free_state(FmuInstance *inst, const char *fn, void **state);
FmuStatus fmu_serialized_size(FmuInstance *inst, const char *fn, const void *state, size_t *size);
FmuStatus fmu_serialize(FmuInstance *inst, const char *fn, const void *state, unsigned char *bytes,
                        size_t size);
FmuStatus fmu_deserialize(FmuInstance *inst, const char *fn, const unsigned char *bytes, size_t size,
                          void **state);

#endif
