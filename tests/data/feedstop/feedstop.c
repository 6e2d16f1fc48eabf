/* FeedStop: a small FMI 2.0 co-simulation FMU in C for tests/test_general_master.py.
 *
 * Real input u; Real parameters k (gain) and end_time (s); Real outputs y = k u, computed
 * from the current input on every fmi2GetReal (direct feedthrough: the master's initial
 * exchange shows in y at t = 0) and s, the integral of u with u held over each step;
 * Integer output n (completed steps) and Enumeration output parity (1 even, 2 odd).
 * The first fmi2DoStep starting at or after end_time does nothing and returns fmi2Discard;
 * fmi2GetBooleanStatus(fmi2Terminated) is then true and fmi2GetRealStatus
 * (fmi2LastSuccessfulTime) the time reached: the FMU asks to end the simulation there.
 *
 * The FMI 2.0 headers are not needed: the few types below are declared as the FMI 2.0
 * standard defines them (tests/data/fmi2_min.h), and the functions it shares with
 * tests/data/crashfmu are in tests/data/fmi2_common.h. Build: cc -shared -fPIC -o FeedStop.so feedstop.c
 */
#include <stdlib.h>
#include <string.h>

#include "../fmi2_min.h"
#define GUID "{3b8e6a41-9d2c-4f7e-8a15-6c0d2e9f4b73}"

/* value references: Real 0 u, 1 k, 2 end_time, 3 y, 4 s; Integer 0 n, 1 parity */
enum { VR_U = 0, VR_K = 1, VR_END = 2, VR_Y = 3, VR_S = 4 };
enum { VR_N = 0, VR_PARITY = 1 };

typedef struct {
    fmi2CallbackFunctions cb;
    char name[64];
    fmi2Real time, u, k, end_time, s;
    fmi2Integer n;
    fmi2Boolean terminated;
} Instance;

#define FMI2_TERMINATED_STATUS
#include "../fmi2_common.h"

static void instance_defaults(Instance *inst)
{
    inst->k = 2.0;
    inst->end_time = 1e9;
}

static void log_ok(Instance *inst, const char *message)
{
    if (inst->cb.logger)
        inst->cb.logger(inst->cb.componentEnvironment, inst->name, fmi2OK, "logAll", message);
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                                      fmi2Boolean stopDefined, fmi2Real stop)
{
    Instance *inst = c;
    (void)tolDefined; (void)tol; (void)stopDefined; (void)stop;
    inst->time = start;
    return fmi2OK;
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *inst = c;
    inst->time = inst->u = inst->s = 0.0;
    inst->n = 0;
    inst->terminated = 0;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[])
{
    Instance *inst = c;
    size_t i;
    for (i = 0; i < n; i++) {
        switch (vr[i]) {
        case VR_U: value[i] = inst->u; break;
        case VR_K: value[i] = inst->k; break;
        case VR_END: value[i] = inst->end_time; break;
        case VR_Y: value[i] = inst->k * inst->u; break;
        case VR_S: value[i] = inst->s; break;
        default: return fmi2Error;
        }
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[])
{
    Instance *inst = c;
    size_t i;
    for (i = 0; i < n; i++) {
        switch (vr[i]) {
        case VR_U: inst->u = value[i]; break;
        case VR_K: inst->k = value[i]; break;
        case VR_END: inst->end_time = value[i]; break;
        default: return fmi2Error;
        }
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[])
{
    Instance *inst = c;
    size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] == VR_N)
            value[i] = inst->n;
        else if (vr[i] == VR_PARITY)
            value[i] = inst->n % 2 ? 2 : 1;
        else
            return fmi2Error;
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
{
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;       /* outputs only */
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    Instance *inst = c;
    (void)noSetPrior;
    if (inst->terminated || t >= inst->end_time) {
        if (!inst->terminated)
            log_ok(inst, "end_time reached: asking the master to end the simulation");
        inst->terminated = 1;
        return fmi2Discard;
    }
    inst->s += inst->u * h;
    inst->n += 1;
    inst->time = t + h;
    return fmi2OK;
}
