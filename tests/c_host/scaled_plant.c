/* A plant FMU "from elsewhere": an FMI 2.0 co-simulation binary that forwards every call to
 * another FMU's binary (inner.so, beside this library in binaries/<platform>/) and scales
 * the torque inputs it sets by SCALE. Same modelDescription, different binary: a run that
 * closes its loop on the FMU a user names must see the difference.
 *
 * Compile-time settings (tests/plant_wrapper.py): TAU_VRS, the value references of the
 * torque inputs as a brace list read from the modelDescription; SCALE.
 */
#define _GNU_SOURCE /* dladdr */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static const fmi2ValueReference tau_vrs[] = TAU_VRS;
#define N_TAU (sizeof tau_vrs / sizeof tau_vrs[0])

/* The inner binary's function name, loaded on first use (NULL if it cannot be). */
static void *symbol(const char *name)
{
    static void *inner;
    if (inner == NULL) {
        Dl_info self;
        char path[4096], *slash;
        if (!dladdr((void *)symbol, &self) || strlen(self.dli_fname) + 16 > sizeof path) return NULL;
        strcpy(path, self.dli_fname);
        slash = strrchr(path, '/');
        strcpy(slash ? slash + 1 : path, "inner.so");
        inner = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (inner == NULL) return NULL;
    }
    return dlsym(inner, name);
}

/* Call the inner binary's function of the same name (a missing one: fmi2Error). */
#define FORWARD(name, ...)                              \
    do {                                                \
        name##TYPE *f;                                  \
        *(void **)&f = symbol(#name);                   \
        if (f == NULL) return fmi2Error;                \
        return f(__VA_ARGS__);                          \
    } while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *callbacks, fmi2Boolean visible,
                              fmi2Boolean logging)
{
    fmi2InstantiateTYPE *f;
    *(void **)&f = symbol("fmi2Instantiate");
    return f ? f(name, type, guid, resources, callbacks, visible, logging) : NULL;
}

void fmi2FreeInstance(fmi2Component c)
{
    fmi2FreeInstanceTYPE *f;
    *(void **)&f = symbol("fmi2FreeInstance");
    if (f) f(c);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    fmi2Real *scaled = malloc((nvr ? nvr : 1) * sizeof *scaled);
    fmi2SetRealTYPE *f;
    fmi2Status status;
    size_t i, j;
    *(void **)&f = symbol("fmi2SetReal");
    if (f == NULL || scaled == NULL) {
        free(scaled);
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        scaled[i] = value[i];
        for (j = 0; j < N_TAU; j++)
            if (vr[i] == tau_vrs[j]) scaled[i] = value[i] * SCALE;
    }
    status = f(c, vr, nvr, scaled);
    free(scaled);
    return status;
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{ FORWARD(fmi2SetDebugLogging, c, on, n, cat); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_on, fmi2Real tol, fmi2Real t0,
                               fmi2Boolean stop_on, fmi2Real t1)
{ FORWARD(fmi2SetupExperiment, c, tol_on, tol, t0, stop_on, t1); }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { FORWARD(fmi2EnterInitializationMode, c); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { FORWARD(fmi2ExitInitializationMode, c); }
fmi2Status fmi2Terminate(fmi2Component c) { FORWARD(fmi2Terminate, c); }
fmi2Status fmi2Reset(fmi2Component c) { FORWARD(fmi2Reset, c); }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{ FORWARD(fmi2GetReal, c, vr, n, v); }
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
{ FORWARD(fmi2GetInteger, c, vr, n, v); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
{ FORWARD(fmi2GetBoolean, c, vr, n, v); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{ FORWARD(fmi2GetString, c, vr, n, v); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
{ FORWARD(fmi2SetInteger, c, vr, n, v); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
{ FORWARD(fmi2SetBoolean, c, vr, n, v); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{ FORWARD(fmi2SetString, c, vr, n, v); }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { FORWARD(fmi2GetFMUstate, c, s); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { FORWARD(fmi2SetFMUstate, c, s); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { FORWARD(fmi2FreeFMUstate, c, s); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n)
{ FORWARD(fmi2SerializedFMUstateSize, c, s, n); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{ FORWARD(fmi2SerializeFMUstate, c, s, b, n); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
{ FORWARD(fmi2DeSerializeFMUstate, c, b, n, s); }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[])
{ FORWARD(fmi2GetDirectionalDerivative, c, u, nu, z, nz, dv, dz); }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real v[])
{ FORWARD(fmi2SetRealInputDerivatives, c, vr, n, order, v); }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real v[])
{ FORWARD(fmi2GetRealOutputDerivatives, c, vr, n, order, v); }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior)
{ FORWARD(fmi2DoStep, c, t, h, no_prior); }
fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD(fmi2CancelStep, c); }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{ FORWARD(fmi2GetStatus, c, k, v); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{ FORWARD(fmi2GetRealStatus, c, k, v); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{ FORWARD(fmi2GetIntegerStatus, c, k, v); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{ FORWARD(fmi2GetBooleanStatus, c, k, v); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{ FORWARD(fmi2GetStringStatus, c, k, v); }
