/* FMI 3.0 entry points over the shared core (fmu_core.c): co-simulation, and for the plant
 * model exchange and directional and adjoint derivatives too (FMU_HAS_MODEL_EXCHANGE).
 *
 * Just over 400 lines: FMI 3.0 has one entry point per variable type and per mode, each
 * a few lines mapping onto the core; they are listed in the order of fmi3Functions.h. */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_core.h"

#define INST ((FmuInstance *)instance)
#define STATUS(x) ((fmi3Status)(x))

static void emit3(const FmuInstance *inst, FmuStatus status, const char *category, const char *message)
{
    fmi3LogMessageCallback log = (fmi3LogMessageCallback)inst->host_fn;
    if (log != NULL) log((fmi3InstanceEnvironment)inst->host_env, (fmi3Status)status, category, message);
}

/* Every variable is a Float64 scalar: one value per value reference. */
static FmuStatus check_counts(FmuInstance *inst, const char *fn, size_t nvr, size_t nvalues)
{
    if (inst == NULL) return FMU_ERROR;
    if (nvr != nvalues) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR,
                "%s: nValues = %lu differs from nValueReferences = %lu (all variables are scalars)", fn,
                (unsigned long)nvalues, (unsigned long)nvr);
        return FMU_ERROR;
    }
    return FMU_OK;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    return STATUS(fmu_set_debug_logging(INST, "fmi3SetDebugLogging", loggingOn, nCategories, categories));
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    FmuInstance *inst;
    (void)resourcePath, (void)visible;
    if (!FMU_HAS_MODEL_EXCHANGE) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
        return NULL;
    }
    inst = fmu_instantiate(instanceName, instantiationToken, emit3, instanceEnvironment,
                           (void (*)(void))logMessage, loggingOn, "fmi3InstantiateModelExchange");
    if (inst != NULL) inst->model_exchange = 1;
    return inst;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    FmuInstance *inst;
    (void)resourcePath, (void)visible, (void)requiredIntermediateVariables, (void)intermediateUpdate;
    (void)earlyReturnAllowed; /* the FMU never returns early */
    inst = fmu_instantiate(instanceName, instantiationToken, emit3, instanceEnvironment,
                           (void (*)(void))logMessage, loggingOn, "fmi3InstantiateCoSimulation");
    if (inst != NULL && (eventModeUsed || nRequiredIntermediateVariables > 0)) {
        fmu_log(inst, FMU_ERROR, LOG_ERROR,
                "fmi3InstantiateCoSimulation: event mode and intermediate variables are not supported "
                "(hasEventMode = false, providesIntermediateUpdate = false)");
        fmu_free(inst);
        return NULL;
    }
    return inst;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: this FMU supports co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { fmu_free(INST); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    if (fmu_setup_experiment(INST, "fmi3EnterInitializationMode", startTime)) return fmi3Error;
    return STATUS(fmu_enter_init(INST, "fmi3EnterInitializationMode"));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    return STATUS(fmu_exit_init(INST, "fmi3ExitInitializationMode"));
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    /* model exchange only: the co-simulation FMU has hasEventMode = false */
    if (INST && !INST->model_exchange) return STATUS(fmu_unsupported(INST, "fmi3EnterEventMode"));
    return STATUS(fmu_me_call(INST, "fmi3EnterEventMode", CALL_ENTER_EVENT));
}

fmi3Status fmi3Terminate(fmi3Instance instance) { return STATUS(fmu_terminate(INST, "fmi3Terminate")); }

fmi3Status fmi3Reset(fmi3Instance instance) { return STATUS(fmu_reset(INST, "fmi3Reset")); }

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    if (check_counts(INST, "fmi3GetFloat64", nValueReferences, nValues)) return fmi3Error;
    return STATUS(fmu_get_real(INST, "fmi3GetFloat64", valueReferences, nValueReferences, values));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    if (check_counts(INST, "fmi3SetFloat64", nValueReferences, nValues)) return fmi3Error;
    return STATUS(fmu_set_real(INST, "fmi3SetFloat64", valueReferences, nValueReferences, values));
}

/* The FMU has no variables of the other types: any value reference is unknown. */
#define NO_SUCH_TYPE(fn, qual, type)                                                                   \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference valueReferences[],                   \
                  size_t nValueReferences, qual type values[], size_t nValues)                         \
    {                                                                                                  \
        (void)values, (void)nValues;                                                                   \
        return STATUS(fmu_no_such_type(INST, #fn, valueReferences, nValueReferences));                 \
    }

NO_SUCH_TYPE(fmi3GetFloat32, , fmi3Float32)
NO_SUCH_TYPE(fmi3GetInt8, , fmi3Int8)
NO_SUCH_TYPE(fmi3GetUInt8, , fmi3UInt8)
NO_SUCH_TYPE(fmi3GetInt16, , fmi3Int16)
NO_SUCH_TYPE(fmi3GetUInt16, , fmi3UInt16)
NO_SUCH_TYPE(fmi3GetInt32, , fmi3Int32)
NO_SUCH_TYPE(fmi3GetUInt32, , fmi3UInt32)
NO_SUCH_TYPE(fmi3GetInt64, , fmi3Int64)
NO_SUCH_TYPE(fmi3GetUInt64, , fmi3UInt64)
NO_SUCH_TYPE(fmi3GetBoolean, , fmi3Boolean)
NO_SUCH_TYPE(fmi3GetString, , fmi3String)
NO_SUCH_TYPE(fmi3SetFloat32, const, fmi3Float32)
NO_SUCH_TYPE(fmi3SetInt8, const, fmi3Int8)
NO_SUCH_TYPE(fmi3SetUInt8, const, fmi3UInt8)
NO_SUCH_TYPE(fmi3SetInt16, const, fmi3Int16)
NO_SUCH_TYPE(fmi3SetUInt16, const, fmi3UInt16)
NO_SUCH_TYPE(fmi3SetInt32, const, fmi3Int32)
NO_SUCH_TYPE(fmi3SetUInt32, const, fmi3UInt32)
NO_SUCH_TYPE(fmi3SetInt64, const, fmi3Int64)
NO_SUCH_TYPE(fmi3SetUInt64, const, fmi3UInt64)
NO_SUCH_TYPE(fmi3SetBoolean, const, fmi3Boolean)
NO_SUCH_TYPE(fmi3SetString, const, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)valueSizes, (void)values, (void)nValues;
    return STATUS(fmu_no_such_type(INST, "fmi3GetBinary", valueReferences, nValueReferences));
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[],
                         size_t nValues)
{
    (void)valueSizes, (void)values, (void)nValues;
    return STATUS(fmu_no_such_type(INST, "fmi3SetBinary", valueReferences, nValueReferences));
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    (void)values;
    return STATUS(fmu_no_such_type(INST, "fmi3GetClock", valueReferences, nValueReferences));
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)values;
    return STATUS(fmu_no_such_type(INST, "fmi3SetClock", valueReferences, nValueReferences));
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference, (void)nDependencies; /* the ModelStructure lists them */
    return STATUS(fmu_unsupported(INST, "fmi3GetNumberOfVariableDependencies"));
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[], size_t nDependencies)
{
    (void)dependent, (void)elementIndicesOfDependent, (void)independents;
    (void)elementIndicesOfIndependents, (void)dependencyKinds, (void)nDependencies;
    return STATUS(fmu_unsupported(INST, "fmi3GetVariableDependencies"));
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return STATUS(fmu_get_state(INST, "fmi3GetFMUState", FMUState));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    return STATUS(fmu_set_state(INST, "fmi3SetFMUState", FMUState));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    return STATUS(fmu_free_state(INST, "fmi3FreeFMUState", FMUState));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    return STATUS(fmu_serialized_size(INST, "fmi3SerializedFMUStateSize", FMUState, size));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size)
{
    return STATUS(fmu_serialize(INST, "fmi3SerializeFMUState", FMUState, serializedState, size));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    return STATUS(fmu_deserialize(INST, "fmi3DeserializeFMUState", serializedState, size, FMUState));
}

#define DERIVATIVE(fn, adjoint)                                                                        \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,        \
                  const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, \
                  fmi3Float64 sensitivity[], size_t nSensitivity)                                      \
    {                                                                                                  \
        return STATUS(fmu_get_derivative(INST, #fn, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed,  \
                                         sensitivity, nSensitivity, adjoint));                         \
    }

DERIVATIVE(fmi3GetDirectionalDerivative, 0)
DERIVATIVE(fmi3GetAdjointDerivative, 1)

/* Functions without arguments beyond the instance that this FMU does not provide. */
#define UNSUPPORTED(fn) \
    fmi3Status fn(fmi3Instance instance) { return STATUS(fmu_unsupported(INST, #fn)); }

UNSUPPORTED(fmi3EnterConfigurationMode)
UNSUPPORTED(fmi3ExitConfigurationMode)
UNSUPPORTED(fmi3EvaluateDiscreteStates)

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    return STATUS(fmu_me_call(INST, "fmi3EnterContinuousTimeMode", CALL_ENTER_CONTINUOUS));
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences, (void)nValueReferences, (void)intervals, (void)qualifiers;
    return STATUS(fmu_unsupported(INST, "fmi3GetIntervalDecimal"));
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions, (void)qualifiers;
    return STATUS(fmu_unsupported(INST, "fmi3GetIntervalFraction"));
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    return STATUS(fmu_unsupported(INST, "fmi3GetShiftDecimal"));
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return STATUS(fmu_unsupported(INST, "fmi3GetShiftFraction"));
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences, (void)nValueReferences, (void)intervals;
    return STATUS(fmu_unsupported(INST, "fmi3SetIntervalDecimal"));
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return STATUS(fmu_unsupported(INST, "fmi3SetIntervalFraction"));
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    return STATUS(fmu_unsupported(INST, "fmi3SetShiftDecimal"));
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    return STATUS(fmu_unsupported(INST, "fmi3SetShiftFraction"));
}

/* Model exchange: no events, no event indicators, no discrete states. */
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime)
{
    FmuStatus status = fmu_me_call(INST, "fmi3UpdateDiscreteStates", CALL_NEW_DISCRETE_STATES);
    if (status != FMU_OK) return STATUS(status);
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    FmuStatus status = fmu_me_call(INST, "fmi3CompletedIntegratorStep", CALL_COMPLETED_STEP);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (status == FMU_OK && enterEventMode) *enterEventMode = fmi3False;
    if (status == FMU_OK && terminateSimulation) *terminateSimulation = fmi3False;
    return STATUS(status);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    return STATUS(fmu_set_time(INST, "fmi3SetTime", time));
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t n)
{
    return STATUS(fmu_set_states(INST, "fmi3SetContinuousStates", x, n));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t n)
{
    return STATUS(fmu_get_state_derivatives(INST, "fmi3GetContinuousStateDerivatives", derivatives, n));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t n)
{
    (void)eventIndicators;
    return STATUS(fmu_get_event_indicators(INST, "fmi3GetEventIndicators", n));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t n)
{
    return STATUS(fmu_get_states(INST, "fmi3GetContinuousStates", x, n));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t n)
{
    return STATUS(fmu_get_nominals(INST, "fmi3GetNominalsOfContinuousStates", nominals, n));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    if (!FMU_HAS_MODEL_EXCHANGE) return STATUS(fmu_unsupported(INST, "fmi3GetNumberOfEventIndicators"));
    if (fmu_check(INST, "fmi3GetNumberOfEventIndicators", CALL_GET_NOMINALS)) return fmi3Error;
    if (nEventIndicators == NULL) return fmi3Error;
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    if (!FMU_HAS_MODEL_EXCHANGE) return STATUS(fmu_unsupported(INST, "fmi3GetNumberOfContinuousStates"));
    if (fmu_check(INST, "fmi3GetNumberOfContinuousStates", CALL_GET_NOMINALS)) return fmi3Error;
    if (nContinuousStates == NULL) return fmi3Error;
    *nContinuousStates = FMU_NX;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    return STATUS(fmu_unsupported(INST, "fmi3EnterStepMode (hasEventMode = false)"));
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    return STATUS(fmu_unsupported(INST, "fmi3GetOutputDerivatives (maxOutputDerivativeOrder = 0)"));
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    FmuStatus status;
    (void)noSetFMUStatePriorToCurrentPoint;
    status = fmu_do_step(INST, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime && INST) *lastSuccessfulTime = INST->d.time;
    return STATUS(status);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference, (void)activationTime;
    return STATUS(fmu_unsupported(INST, "fmi3ActivateModelPartition"));
}
