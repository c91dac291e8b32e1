/* Plain C importer of the native RV-M1 FMU's FMI 2.0 model exchange, no Python involved.
 *
 *   fmi2_me_host BINARY GUID STEPS H VR_QDD1 VR_MASS
 *
 * From the default start values with tau = (0.5, 2, 1, 0.3, 0.1) N.m, integrates STEPS
 * classical RK4 steps of H seconds on the ME interface (setTime, setContinuousStates,
 * getDerivatives), then prints
 *   x <q[1..5] qd[1..5]>               the final state
 *   J <10 x 15 row-major>              d(qd, qdd)/d(q, qd, tau) by directional derivatives
 * (qdd[1..5] have the value references VR_QDD1 .. VR_QDD1 + 4), then makes refused calls
 * (non-finite state, wrong nx, a parameter VR_MASS as known, a parameter set in
 * continuous-time mode), takes and restores an FMU state, terminates and frees.
 * Exit status 0 when every call returned what it should, 1 otherwise, 2 on usage errors.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "host_logger.h"

#define NX 10

static void *sym(void *lib, const char *name)
{
    void *p = dlsym(lib, name);
    if (p == NULL) {
        fprintf(stderr, "missing symbol %s\n", name);
        exit(2);
    }
    return p;
}

/* through void **: ISO C has no object-to-function pointer conversion (POSIX dlsym idiom) */
#define SYM(type, name) type *name; *(void **)&name = sym(lib, #name)
#define EXPECT(call, want)                                                                      \
    do {                                                                                        \
        fmi2Status got_ = (call);                                                               \
        if (got_ != (want)) {                                                                   \
            fprintf(stderr, "line %d: %s returned %d, expected %d\n", __LINE__, #call, (int)got_, \
                    (int)(want));                                                               \
            failures++;                                                                         \
        }                                                                                       \
    } while (0)

int main(int argc, char **argv)
{
    void *lib;
    fmi2Component c;
    fmi2EventInfo info;
    fmi2FMUstate state = NULL;
    const fmi2ValueReference tau_vr[5] = {0, 1, 2, 3, 4};
    const fmi2Real tau[5] = {0.5, 2.0, 1.0, 0.3, 0.1};
    fmi2ValueReference unknowns[NX], knowns[15], mass_vr, qdd_vr;
    double x[NX], k[4][NX], xa[NX], h, t = 0.0, bad[NX], J[NX][15], seed[15];
    long steps, n;
    int failures = 0, i, s;
    if (argc != 7) {
        fprintf(stderr, "usage: %s BINARY GUID STEPS H VR_QDD1 VR_MASS\n", argv[0]);
        return 2;
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "%s\n", dlerror());
        return 2;
    }
    steps = atol(argv[3]);
    h = atof(argv[4]);
    qdd_vr = (fmi2ValueReference)atol(argv[5]);
    mass_vr = (fmi2ValueReference)atol(argv[6]);
    {
        SYM(fmi2InstantiateTYPE, fmi2Instantiate);
        SYM(fmi2FreeInstanceTYPE, fmi2FreeInstance);
        SYM(fmi2SetupExperimentTYPE, fmi2SetupExperiment);
        SYM(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode);
        SYM(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode);
        SYM(fmi2NewDiscreteStatesTYPE, fmi2NewDiscreteStates);
        SYM(fmi2EnterContinuousTimeModeTYPE, fmi2EnterContinuousTimeMode);
        SYM(fmi2SetTimeTYPE, fmi2SetTime);
        SYM(fmi2SetContinuousStatesTYPE, fmi2SetContinuousStates);
        SYM(fmi2GetContinuousStatesTYPE, fmi2GetContinuousStates);
        SYM(fmi2GetDerivativesTYPE, fmi2GetDerivatives);
        SYM(fmi2CompletedIntegratorStepTYPE, fmi2CompletedIntegratorStep);
        SYM(fmi2GetDirectionalDerivativeTYPE, fmi2GetDirectionalDerivative);
        SYM(fmi2SetRealTYPE, fmi2SetReal);
        SYM(fmi2GetFMUstateTYPE, fmi2GetFMUstate);
        SYM(fmi2SetFMUstateTYPE, fmi2SetFMUstate);
        SYM(fmi2FreeFMUstateTYPE, fmi2FreeFMUstate);
        SYM(fmi2TerminateTYPE, fmi2Terminate);
        fmi2Boolean enter_event, terminate;

        c = fmi2Instantiate("me", fmi2ModelExchange, argv[2], "", &CALLBACKS, fmi2False, fmi2False);
        if (c == NULL) {
            fprintf(stderr, "instantiation failed\n");
            return 1;
        }
        EXPECT(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), fmi2OK);
        EXPECT(fmi2EnterInitializationMode(c), fmi2OK);
        EXPECT(fmi2SetReal(c, tau_vr, 5, tau), fmi2OK);
        EXPECT(fmi2ExitInitializationMode(c), fmi2OK);
        EXPECT(fmi2NewDiscreteStates(c, &info), fmi2OK);
        if (info.newDiscreteStatesNeeded || info.terminateSimulation || info.nextEventTimeDefined) failures++;
        EXPECT(fmi2EnterContinuousTimeMode(c), fmi2OK);
        EXPECT(fmi2GetContinuousStates(c, x, NX), fmi2OK);
        for (n = 0; n < steps; n++) {
            static const double stage[4] = {0.0, 0.5, 0.5, 1.0};
            for (s = 0; s < 4; s++) {
                for (i = 0; i < NX; i++) xa[i] = x[i] + (s ? stage[s] * h * k[s - 1][i] : 0.0);
                EXPECT(fmi2SetTime(c, t + stage[s] * h), fmi2OK);
                EXPECT(fmi2SetContinuousStates(c, xa, NX), fmi2OK);
                EXPECT(fmi2GetDerivatives(c, k[s], NX), fmi2OK);
            }
            for (i = 0; i < NX; i++) x[i] += h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
            t += h;
            EXPECT(fmi2SetTime(c, t), fmi2OK);
            EXPECT(fmi2SetContinuousStates(c, x, NX), fmi2OK);
            EXPECT(fmi2CompletedIntegratorStep(c, fmi2True, &enter_event, &terminate), fmi2OK);
            if (enter_event || terminate) failures++;
        }
        printf("x");
        for (i = 0; i < NX; i++) printf(" %.17g", x[i]);
        printf("\n");

        for (i = 0; i < 5; i++) {
            unknowns[i] = 10 + i;             /* qd: der(q) */
            unknowns[5 + i] = qdd_vr + i;     /* qdd: der(qd) */
        }
        for (i = 0; i < 15; i++) knowns[i] = (i < 10) ? 5 + i : i - 10; /* q, qd, tau */
        for (s = 0; s < 15; s++) {
            double col[NX];
            memset(seed, 0, sizeof seed);
            seed[s] = 1.0;
            EXPECT(fmi2GetDirectionalDerivative(c, unknowns, NX, knowns, 15, seed, col), fmi2OK);
            for (i = 0; i < NX; i++) J[i][s] = col[i];
        }
        printf("J");
        for (i = 0; i < NX; i++)
            for (s = 0; s < 15; s++) printf(" %.17g", J[i][s]);
        printf("\n");

        /* refused: nothing changes */
        for (i = 0; i < NX; i++) bad[i] = NAN;
        EXPECT(fmi2SetContinuousStates(c, bad, NX), fmi2Error);
        EXPECT(fmi2SetContinuousStates(c, x, NX - 1), fmi2Error);
        EXPECT(fmi2GetDerivatives(c, k[0], NX + 1), fmi2Error);
        {
            double one = 1.0, out = 0.0;
            EXPECT(fmi2GetDirectionalDerivative(c, unknowns, 1, &mass_vr, 1, &one, &out), fmi2Error);
            EXPECT(fmi2SetReal(c, &mass_vr, 1, &one), fmi2Error);
        }
        EXPECT(fmi2GetFMUstate(c, &state), fmi2OK);
        EXPECT(fmi2SetContinuousStates(c, k[0], NX), fmi2OK);
        EXPECT(fmi2SetFMUstate(c, state), fmi2OK);
        EXPECT(fmi2FreeFMUstate(c, &state), fmi2OK);
        EXPECT(fmi2GetContinuousStates(c, xa, NX), fmi2OK);
        if (memcmp(xa, x, sizeof x) != 0) {
            fprintf(stderr, "the restored FMU state differs\n");
            failures++;
        }
        EXPECT(fmi2Terminate(c), fmi2OK);
        fmi2FreeInstance(c);
    }
    dlclose(lib);
    return failures ? 1 : 0;
}
