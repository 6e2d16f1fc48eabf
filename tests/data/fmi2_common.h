/* The FMI 2.0 co-simulation functions that the test FMUs in C (tests/data/feedstop,
 * tests/data/crashfmu) make alike: version and platform, debug logging, instantiate and
 * free through the host's allocator, the mode changes that do nothing, the Boolean and
 * String accessors of FMUs that have no such variables, and the status queries other than
 * fmi2GetBooleanStatus (fmi2LastSuccessfulTime is the instance's `time`); with
 * FMI2_TERMINATED_STATUS defined, fmi2GetBooleanStatus too: fmi2Terminated is the
 * instance's `fmi2Boolean terminated`.
 *
 * Include after "fmi2_min.h" and after defining GUID and the Instance struct, whose
 * members include `fmi2CallbackFunctions cb`, `char name[64]` and `fmi2Real time`; the
 * FMU defines `static void instance_defaults(Instance *inst)`, called on a new, zeroed
 * instance to set its parameters' start values.
 */
#ifndef FMI2_COMMON_H
#define FMI2_COMMON_H

static void instance_defaults(Instance *inst);

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[])
{
    (void)c; (void)on; (void)n; (void)categories;
    return fmi2OK;
}

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                     fmi2Boolean loggingOn)
{
    Instance *inst;
    (void)resources; (void)visible; (void)loggingOn;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, GUID) != 0 || !functions)
        return NULL;
    inst = functions->allocateMemory ? functions->allocateMemory(1, sizeof(Instance)) : calloc(1, sizeof(Instance));
    if (!inst)
        return NULL;
    memcpy(&inst->cb, functions, sizeof(fmi2CallbackFunctions));
    strncpy(inst->name, name ? name : "", sizeof(inst->name) - 1);
    instance_defaults(inst);
    return inst;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Instance *inst = c;
    if (!inst)
        return;
    if (inst->cb.freeMemory)
        inst->cb.freeMemory(inst);
    else
        free(inst);
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }

/* no Boolean or String variables */
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
{
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}

EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
{
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}

EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}

EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{
    (void)c; (void)vr; (void)v;
    return n ? fmi2Error : fmi2OK;
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *inst = c;
    if (s != fmi2LastSuccessfulTime)
        return fmi2Discard;
    *value = inst->time;
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

#ifdef FMI2_TERMINATED_STATUS
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    Instance *inst = c;
    if (s != fmi2Terminated)
        return fmi2Discard;
    *value = inst->terminated;
    return fmi2OK;
}
#endif

#endif
