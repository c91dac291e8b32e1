/* A plain C importer of the pythonfmu plant FMU, for faults that only a C host shows.
 *
 * usage: pythonfmu_host BINARY GUID RESOURCE_URI N_INSTANCES
 * Instantiates N instances (each: setup, initialize, 10 steps of 1 ms, terminate, free),
 * then returns from main, so the process exit runs pythonfmu's interpreter shutdown.
 * Exit status 0 and "done" on stdout when every call returned fmi2OK; run it with
 * LD_PRELOAD=libpython3.x.so, as C hosts that embed Python do (tests/test_faults.py). */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"
#include "host_logger.h"


static int fail(const char *what, long instance)
{
    fprintf(stderr, "%s failed (instance %ld)\n", what, instance);
    return 1;
}

/* through a void * lvalue: ISO C has no object-to-function pointer cast (as in fmi2_host.c) */
#define SYM(type, name) \
    type *name;         \
    *(void **)&name = dlsym(lib, #name)

int main(int argc, char **argv)
{
    static const fmi2ValueReference VR_TAU[5] = {0, 1, 2, 3, 4};
    static const double TAU[5] = {0.0, 0.0, 0.0, 0.0, 0.0};
    void *lib;
    long i, k, n;
    if (argc != 5) {
        fprintf(stderr, "usage: %s BINARY GUID RESOURCE_URI N_INSTANCES\n", argv[0]);
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "dlopen %s: %s\n", argv[1], dlerror());
        return 2;
    }
    {
        SYM(fmi2InstantiateTYPE, fmi2Instantiate);
        SYM(fmi2FreeInstanceTYPE, fmi2FreeInstance);
        SYM(fmi2SetupExperimentTYPE, fmi2SetupExperiment);
        SYM(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode);
        SYM(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode);
        SYM(fmi2SetRealTYPE, fmi2SetReal);
        SYM(fmi2DoStepTYPE, fmi2DoStep);
        SYM(fmi2TerminateTYPE, fmi2Terminate);
        n = atol(argv[4]);
        for (i = 0; i < n; i++) {
            fmi2Component c = fmi2Instantiate("plant", fmi2CoSimulation, argv[2], argv[3], &CALLBACKS,
                                              fmi2False, fmi2False);
            if (c == NULL) return fail("fmi2Instantiate", i);
            if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK
                || fmi2EnterInitializationMode(c) != fmi2OK || fmi2ExitInitializationMode(c) != fmi2OK)
                return fail("initialization", i);
            for (k = 0; k < 10; k++)
                if (fmi2SetReal(c, VR_TAU, 5, TAU) != fmi2OK || fmi2DoStep(c, k * 1e-3, 1e-3, fmi2True) != fmi2OK)
                    return fail("step", i);
            if (fmi2Terminate(c) != fmi2OK) return fail("fmi2Terminate", i);
            fmi2FreeInstance(c);
        }
    }
    printf("done\n");
    fflush(stdout);
    return 0;
}
