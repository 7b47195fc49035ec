/*
 * Reference FMI 2.0 co-simulation FMU: valve-controlled double-acting cylinder
 * with its own load-sensing pump.  The physics is the hydraulic core
 * (hydraulics/_core/core.c), mapped onto the FMU variables in cylinder_instance.h,
 * which the FMI 3.0 entry points in hydraulic_cylinder_fmi3.c share; this file
 * holds only the FMI 2.0 API.  The reference circuit FMU compiles the same entry
 * points over its own instance logic (FMU_INSTANCE_HEADER, see
 * hydraulics/fmus/hydraulic_circuit/hydraulic_circuit.c).
 */
#include "fmi2_min.h"
#ifndef FMU_INSTANCE_HEADER
#define FMU_INSTANCE_HEADER "cylinder_instance.h"
#endif
#include FMU_INSTANCE_HEADER

typedef struct {
    Model m;
    char name[128];
    fmi2CallbackFunctions cb;
    int logging;
} Instance;

static void logmsg(Instance *inst, fmi2Status st, const char *cat, const char *msg) {
    if (inst && inst->cb.logger) inst->cb.logger(inst->cb.componentEnvironment, inst->name, st, cat, "%s", msg);
}


/* ---------------------------------------------------------------- FMI 2.0 */

FMI2_EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
FMI2_EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

FMI2_EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    if (!c) return fmi2Error;
    ((Instance *)c)->logging = on;
    return fmi2OK;
}

FMI2_EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                          fmi2String resourceLocation, const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *inst;
    if (fmuType != fmi2CoSimulation) return NULL;
    if (!guid || strcmp(guid, HC_GUID) != 0) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "error",
                              "GUID mismatch: expected %s", HC_GUID);
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof(Instance));
    if (!inst) return NULL;
    snprintf(inst->name, sizeof inst->name, "%s", instanceName ? instanceName : "instance");
    if (functions) memcpy((void *)&inst->cb, functions, sizeof inst->cb);
    inst->logging = loggingOn;
    model_defaults(&inst->m);
    return inst;
}

FMI2_EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }

FMI2_EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                                           fmi2Boolean stopDef, fmi2Real stop) {
    Instance *inst = (Instance *)c;
    if (!inst || inst->m.state != ST_INSTANTIATED) return fmi2Error;
    inst->m.time = start;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!inst || inst->m.state != ST_INSTANTIATED) return fmi2Error;
    inst->m.state = ST_INIT;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    const char *err;
    if (!inst || inst->m.state != ST_INIT) return fmi2Error;
    err = model_init(&inst->m);
    if (err) {
        logmsg(inst, fmi2Error, "error", err);
        inst->m.state = ST_ERROR;
        return fmi2Error;
    }
    inst->m.state = ST_STEP;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!inst) return fmi2Error;
    inst->m.state = ST_TERMINATED;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!inst) return fmi2Error;
    model_defaults(&inst->m);
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    if (!inst) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= HC_NVARS) return fmi2Error;
        value[i] = inst->m.r[vr[i]];
    }
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    if (!inst) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        const char *err = model_check_set(&inst->m, vr[i]);
        if (err) {
            logmsg(inst, fmi2Error, "error", err);
            return fmi2Error;
        }
        inst->m.r[vr[i]] = value[i];
    }
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    return n == 0 ? fmi2OK : fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    return n == 0 ? fmi2OK : fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    return n == 0 ? fmi2OK : fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer v[]) {
    return n == 0 ? fmi2OK : fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Boolean v[]) {
    return n == 0 ? fmi2OK : fmi2Error;
}
FMI2_EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                     const fmi2String v[]) {
    return n == 0 ? fmi2OK : fmi2Error;
}

FMI2_EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    Instance *inst = (Instance *)c;
    Model *copy;
    if (!inst || !s) return fmi2Error;
    copy = *s ? (Model *)*s : (Model *)malloc(sizeof(Model));
    if (!copy) return fmi2Error;
    *copy = inst->m;
    *s = copy;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    Instance *inst = (Instance *)c;
    if (!inst || !s) return fmi2Error;
    inst->m = *(Model *)s;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    if (s && *s) { free(*s); *s = NULL; }
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    *size = sizeof(Model);
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte buf[], size_t size) {
    if (!s || size < sizeof(Model)) return fmi2Error;
    memcpy(buf, s, sizeof(Model));
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte buf[], size_t size,
                                               fmi2FMUstate *s) {
    Model *copy;
    if (size != sizeof(Model) || !s) return fmi2Error;
    copy = *s ? (Model *)*s : (Model *)malloc(sizeof(Model));
    if (!copy) return fmi2Error;
    memcpy(copy, buf, sizeof(Model));
    *s = copy;
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                                    const fmi2ValueReference k[], size_t nk, const fmi2Real dk[],
                                                    fmi2Real du[]) {
    logmsg((Instance *)c, fmi2Error, "error", "directional derivatives are not provided");
    return fmi2Error;
}

FMI2_EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                   const fmi2Integer order[], const fmi2Real v[]) {
    return fmi2Error; /* canInterpolateInputs = false */
}

FMI2_EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                    const fmi2Integer order[], fmi2Real v[]) {
    return fmi2Error; /* maxOutputDerivativeOrder = 0 */
}

FMI2_EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Instance *inst = (Instance *)c;
    char buf[200];
    if (!inst) return fmi2Error;
    if (model_do_step(&inst->m, t, h, buf, sizeof buf) != 0) {
        logmsg(inst, fmi2Error, "error", buf);
        return fmi2Error;
    }
    return fmi2OK;
}

FMI2_EXPORT fmi2Status fmi2CancelStep(fmi2Component c) { return fmi2Error; }

FMI2_EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    if (s == fmi2DoStepStatus) { *v = fmi2OK; return fmi2OK; }
    return fmi2Discard;
}
FMI2_EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    if (s == fmi2LastSuccessfulTime && c) { *v = ((Instance *)c)->m.time; return fmi2OK; }
    return fmi2Discard;
}
FMI2_EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    return fmi2Discard;
}
FMI2_EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    if (s == fmi2Terminated && c) { *v = ((Instance *)c)->m.state == ST_TERMINATED; return fmi2OK; }
    return fmi2Discard;
}
FMI2_EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    return fmi2Discard;
}
