/* FMI 2.0 entry points over the shared core (fmu_core.c): co-simulation, and for the plant
 * model exchange and directional derivatives too (FMU_HAS_MODEL_EXCHANGE). */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_core.h"

#define INST ((FmuInstance *)c)
#define STATUS(x) ((fmi2Status)(x))

/* FMI 2.0 loggers take a printf format: double every '%' so the text arrives verbatim. */
static void emit2(const FmuInstance *inst, FmuStatus status, const char *category, const char *message)
{
    char escaped[2048];
    size_t i, k = 0;
    fmi2CallbackLogger logger = (fmi2CallbackLogger)inst->host_fn;
    if (logger == NULL) return;
    for (i = 0; message[i] != '\0' && k + 2 < sizeof escaped; i++) {
        if (message[i] == '%') escaped[k++] = '%';
        escaped[k++] = message[i];
    }
    escaped[k] = '\0';
    logger((fmi2ComponentEnvironment)inst->host_env, inst->name, (fmi2Status)status, category, escaped);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    return STATUS(fmu_set_debug_logging(INST, "fmi2SetDebugLogging", loggingOn, nCategories, categories));
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    FmuInstance *inst;
    (void)fmuResourceLocation; /* the model needs no resources */
    (void)visible;
    if (functions == NULL) return NULL;
    inst = fmu_instantiate(instanceName, fmuGUID, emit2, functions->componentEnvironment,
                           (void (*)(void))functions->logger, loggingOn, "fmi2Instantiate");
    if (inst != NULL && fmuType != fmi2CoSimulation && !(FMU_HAS_MODEL_EXCHANGE && fmuType == fmi2ModelExchange)) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR, FMU_HAS_MODEL_EXCHANGE
                ? "fmi2Instantiate: fmuType %d is neither fmi2ModelExchange nor fmi2CoSimulation"
                : "fmi2Instantiate: fmuType %d: this FMU supports co-simulation only (fmi2CoSimulation)",
                (int)fmuType);
        fmu_free(inst);
        return NULL;
    }
    if (inst != NULL) inst->model_exchange = fmuType == fmi2ModelExchange;
    return inst;
}

void fmi2FreeInstance(fmi2Component c) { fmu_free(INST); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined; /* fixed-step RK4: the step follows h_max, not a tolerance */
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    return STATUS(fmu_setup_experiment(INST, "fmi2SetupExperiment", startTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return STATUS(fmu_enter_init(INST, "fmi2EnterInitializationMode"));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return STATUS(fmu_exit_init(INST, "fmi2ExitInitializationMode"));
}

fmi2Status fmi2Terminate(fmi2Component c) { return STATUS(fmu_terminate(INST, "fmi2Terminate")); }

fmi2Status fmi2Reset(fmi2Component c) { return STATUS(fmu_reset(INST, "fmi2Reset")); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    return STATUS(fmu_get_real(INST, "fmi2GetReal", vr, nvr, value));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    return STATUS(fmu_set_real(INST, "fmi2SetReal", vr, nvr, value));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    (void)value;
    return STATUS(fmu_no_such_type(INST, "fmi2GetInteger", vr, nvr));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    (void)value;
    return STATUS(fmu_no_such_type(INST, "fmi2GetBoolean", vr, nvr));
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    (void)value;
    return STATUS(fmu_no_such_type(INST, "fmi2GetString", vr, nvr));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    (void)value;
    return STATUS(fmu_no_such_type(INST, "fmi2SetInteger", vr, nvr));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    (void)value;
    return STATUS(fmu_no_such_type(INST, "fmi2SetBoolean", vr, nvr));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    (void)value;
    return STATUS(fmu_no_such_type(INST, "fmi2SetString", vr, nvr));
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    return STATUS(fmu_get_state(INST, "fmi2GetFMUstate", FMUstate));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    return STATUS(fmu_set_state(INST, "fmi2SetFMUstate", FMUstate));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    return STATUS(fmu_free_state(INST, "fmi2FreeFMUstate", FMUstate));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    return STATUS(fmu_serialized_size(INST, "fmi2SerializedFMUstateSize", FMUstate, size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size)
{
    return STATUS(fmu_serialize(INST, "fmi2SerializeFMUstate", FMUstate, (unsigned char *)serializedState,
                                size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    return STATUS(fmu_deserialize(INST, "fmi2DeSerializeFMUstate", (const unsigned char *)serializedState,
                                  size, FMUstate));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    return STATUS(fmu_get_derivative(INST, "fmi2GetDirectionalDerivative", vUnknown_ref, nUnknown, vKnown_ref,
                                     nKnown, dvKnown, nKnown, dvUnknown, nUnknown, 0));
}

/* Model exchange: no events, no event indicators (numberOfEventIndicators = 0). */
fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    return STATUS(fmu_me_call(INST, "fmi2EnterEventMode", CALL_ENTER_EVENT));
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo)
{
    FmuStatus status = fmu_me_call(INST, "fmi2NewDiscreteStates", CALL_NEW_DISCRETE_STATES);
    if (status == FMU_OK && eventInfo != NULL) {
        eventInfo->newDiscreteStatesNeeded = fmi2False;
        eventInfo->terminateSimulation = fmi2False;
        eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
        eventInfo->valuesOfContinuousStatesChanged = fmi2False;
        eventInfo->nextEventTimeDefined = fmi2False;
        eventInfo->nextEventTime = 0.0;
    }
    return STATUS(status);
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    return STATUS(fmu_me_call(INST, "fmi2EnterContinuousTimeMode", CALL_ENTER_CONTINUOUS));
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    FmuStatus status = fmu_me_call(INST, "fmi2CompletedIntegratorStep", CALL_COMPLETED_STEP);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (status == FMU_OK && enterEventMode != NULL) *enterEventMode = fmi2False;
    if (status == FMU_OK && terminateSimulation != NULL) *terminateSimulation = fmi2False;
    return STATUS(status);
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { return STATUS(fmu_set_time(INST, "fmi2SetTime", time)); }

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    return STATUS(fmu_set_states(INST, "fmi2SetContinuousStates", x, nx));
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    return STATUS(fmu_get_state_derivatives(INST, "fmi2GetDerivatives", derivatives, nx));
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    (void)eventIndicators;
    return STATUS(fmu_get_event_indicators(INST, "fmi2GetEventIndicators", ni));
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    return STATUS(fmu_get_states(INST, "fmi2GetContinuousStates", x, nx));
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    return STATUS(fmu_get_nominals(INST, "fmi2GetNominalsOfContinuousStates", x_nominal, nx));
}

/* Co-simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value; /* canInterpolateInputs = false */
    return STATUS(fmu_unsupported(INST, "fmi2SetRealInputDerivatives"));
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value; /* maxOutputDerivativeOrder = 0 */
    return STATUS(fmu_unsupported(INST, "fmi2GetRealOutputDerivatives"));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint; /* the state is small: nothing to release */
    return STATUS(fmu_do_step(INST, "fmi2DoStep", currentCommunicationPoint, communicationStepSize));
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    return STATUS(fmu_unsupported(INST, "fmi2CancelStep (doStep is synchronous)"));
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s, (void)value;
    return STATUS(fmu_unsupported(INST, "fmi2GetStatus (doStep is synchronous)"));
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    if (fmu_check(INST, "fmi2GetRealStatus", CALL_GET_STATUS)) return fmi2Error;
    if (s != fmi2LastSuccessfulTime || value == NULL)
        return STATUS(fmu_unsupported(INST, "fmi2GetRealStatus (only fmi2LastSuccessfulTime)"));
    *value = INST->d.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s, (void)value;
    return STATUS(fmu_unsupported(INST, "fmi2GetIntegerStatus"));
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    (void)s, (void)value;
    return STATUS(fmu_unsupported(INST, "fmi2GetBooleanStatus"));
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s, (void)value;
    return STATUS(fmu_unsupported(INST, "fmi2GetStringStatus"));
}
