/* Mixer: a small FMI 2.0 co-simulation FMU in C for tests/test_compiled_loop.py.
 *
 * Real inputs u0, u1; Real parameters ident, fail_at, end_at and log_at (s); Real outputs y0 and
 * y1, computed by each fmi2DoStep from the instance's ident, the step's end and the inputs
 * it holds (so a value the master set, skipped or fetched differently changes them), and
 * sets, steps and gets: how many fmi2SetReal, fmi2DoStep and fmi2GetReal calls on u0, u1,
 * y0 or y1 it had before that step (so a call the master made or skipped shows as well). A
 * step starting at or after fail_at returns fmi2Error; one at or after end_at returns
 * fmi2Discard with fmi2Terminated true (a request to end the simulation).
 * Build: cc -shared -fPIC -o Mixer.so mixer.c
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "../fmi2_min.h"
#define GUID "{6f1d2c3b-5a4e-4b7f-9c8d-0e1f2a3b4c5d}"

/* value references: Real 0 u0, 1 u1, 2 ident, 3 fail_at, 4 end_at, 5 log_at, 6 y0, 7 y1, 8 sets,
 * 9 steps, 10 gets */
enum { VR_U0, VR_U1, VR_IDENT, VR_FAIL, VR_END, VR_LOG, VR_Y0, VR_Y1, VR_SETS, VR_STEPS, VR_GETS, N_VR };

typedef struct {
    fmi2CallbackFunctions cb;
    char name[64];
    fmi2Real v[N_VR];
    fmi2Real time, sets, steps, gets;          /* time: reached (s), fmi2LastSuccessfulTime */
    fmi2Boolean terminated, logged;
} Instance;

#define FMI2_TERMINATED_STATUS
#include "../fmi2_common.h"

static void instance_defaults(Instance *inst)
{
    inst->v[VR_FAIL] = 1e9;
    inst->v[VR_END] = 1e9;
    inst->v[VR_LOG] = 1e9;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                                      fmi2Boolean stopDefined, fmi2Real stop)
{
    (void)c; (void)tolDefined; (void)tol; (void)start; (void)stopDefined; (void)stop;
    return fmi2OK;
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2Error; }

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[])
{
    Instance *inst = c;
    int exchanged = 0;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VR)
            return fmi2Error;
        value[i] = inst->v[vr[i]];
        exchanged |= vr[i] == VR_Y0 || vr[i] == VR_Y1;
    }
    inst->gets += exchanged;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[])
{
    Instance *inst = c;
    int exchanged = 0;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] > VR_LOG)
            return fmi2Error;
        inst->v[vr[i]] = value[i];
        exchanged |= vr[i] == VR_U0 || vr[i] == VR_U1;
    }
    inst->sets += exchanged;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
{
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}

EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
{
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    Instance *inst = c;
    (void)noSetPrior;
    if (t >= inst->v[VR_LOG] && !inst->logged) {
        inst->logged = 1;
        if (inst->cb.logger)
            inst->cb.logger(inst->cb.componentEnvironment, inst->name, fmi2OK, "logAll", "log_at reached");
    }
    if (t >= inst->v[VR_FAIL])
        return fmi2Error;
    if (inst->terminated || t >= inst->v[VR_END]) {
        inst->terminated = 1;
        return fmi2Discard;
    }
    double base = inst->v[VR_IDENT] * 1e6 + round((t + h) * 1e6) + 1e-3 * (inst->v[VR_U0] + 2.0 * inst->v[VR_U1]);
    inst->v[VR_Y0] = base;
    inst->v[VR_Y1] = base + 0.5 + h;
    inst->steps += 1;
    inst->time = t + h;
    inst->v[VR_SETS] = inst->sets;
    inst->v[VR_STEPS] = inst->steps;
    inst->v[VR_GETS] = inst->gets;
    return fmi2OK;
}
