/*
 * FMI 2.0 co-simulation entry points of the vendor-style test FMUs (the model comes from VENDOR_MODEL_HEADER:
 * vendor_cylinder.h or vendor_motor.h). Declarations written from the FMI 2.0 standard text, only what these
 * FMUs need. Functions they do not support exist only so that loaders which bind every FMI function find them;
 * they log an error and return fmi2Error.
 */
#include VENDOR_MODEL_HEADER

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

typedef struct {
    Model m;
    char name[128];
    fmi2CallbackFunctions cb;
} Instance;

static void say(Instance *inst, fmi2Status st, const char *msg) {
    if (inst && inst->cb.logger)
        inst->cb.logger(inst->cb.componentEnvironment, inst->name, st, "logStatusError", "%s", msg);
}

static fmi2Status unsupported(fmi2Component c, const char *fn) {
    char buf[160];
    snprintf(buf, sizeof buf, "%s is not supported by this FMU", fn);
    say((Instance *)c, fmi2Error, buf);
    return fmi2Error;
}

#define UNSUPPORTED(fn) EXPORT fmi2Status fn(fmi2Component c) { return unsupported(c, #fn); }

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    return c ? fmi2OK : fmi2Error;
}

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance *inst;
    if (type != fmi2CoSimulation || !guid || strcmp(guid, VENDOR_GUID) != 0) {
        if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error, "logStatusError",
                                         "wrong FMU type or GUID (expected %s)", VENDOR_GUID);
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof(Instance));
    if (!inst) return NULL;
    snprintf(inst->name, sizeof inst->name, "%s", name ? name : "instance");
    if (cb) inst->cb = *cb;
    model_defaults(&inst->m);
    return inst;
}

EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                                      fmi2Boolean stopDef, fmi2Real stop) {
    Instance *inst = (Instance *)c;
    if (!inst || inst->m.state != ST_INSTANTIATED) return fmi2Error;
    inst->m.time = start;
    return fmi2OK;
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (!inst || inst->m.state != ST_INSTANTIATED) return fmi2Error;
    inst->m.state = ST_INIT;
    return fmi2OK;
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = (Instance *)c;
    const char *err;
    if (!inst || inst->m.state != ST_INIT) return fmi2Error;
    err = model_init(&inst->m);
    if (err) {
        say(inst, fmi2Error, err);
        inst->m.state = ST_ERROR;
        return fmi2Error;
    }
    inst->m.state = ST_STEP;
    return fmi2OK;
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c) {
    if (!c) return fmi2Error;
    ((Instance *)c)->m.state = ST_TERMINATED;
    return fmi2OK;
}

EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    if (!c) return fmi2Error;
    model_defaults(&((Instance *)c)->m);
    return fmi2OK;
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    if (!inst) return fmi2Error;
    for (i = 0; i < n; i++) {
        if (vr[i] >= NV) return fmi2Error;
        value[i] = inst->m.r[vr[i]];
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    Instance *inst = (Instance *)c;
    size_t i;
    char buf[200];
    if (!inst) return fmi2Error;
    for (i = 0; i < n; i++) {
        int before_init = inst->m.state == ST_INSTANTIATED || inst->m.state == ST_INIT;
        if (!(is_input(vr[i]) || (is_parameter(vr[i]) && before_init))) {
            snprintf(buf, sizeof buf, "variable %s (vr %u) cannot be set now", vr[i] < NV ? NAMES[vr[i]] : "?", vr[i]);
            say(inst, fmi2Error, buf);
            return fmi2Error;
        }
        inst->m.r[vr[i]] = value[i];
    }
    return fmi2OK;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    Instance *inst = (Instance *)c;
    char buf[240];
    if (!inst) return fmi2Error;
    if (inst->m.state != ST_STEP) {
        say(inst, fmi2Error, "fmi2DoStep called outside step mode");
        return fmi2Error;
    }
    if (model_step(&inst->m, t, h, buf, sizeof buf) != 0) {
        say(inst, fmi2Error, buf);
        inst->m.state = ST_ERROR;
        return fmi2Error;
    }
    return fmi2OK;
}

#define EMPTY_OK(fn, type) \
    EXPORT fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t n, type v[]) { \
        return n == 0 ? fmi2OK : unsupported(c, #fn); }
EMPTY_OK(fmi2GetInteger, int)
EMPTY_OK(fmi2GetBoolean, fmi2Boolean)
EMPTY_OK(fmi2GetString, fmi2String)
EMPTY_OK(fmi2SetInteger, const int)
EMPTY_OK(fmi2SetBoolean, const fmi2Boolean)
EMPTY_OK(fmi2SetString, const fmi2String)

UNSUPPORTED(fmi2GetFMUstate)
UNSUPPORTED(fmi2SetFMUstate)
UNSUPPORTED(fmi2FreeFMUstate)
UNSUPPORTED(fmi2SerializedFMUstateSize)
UNSUPPORTED(fmi2SerializeFMUstate)
UNSUPPORTED(fmi2DeSerializeFMUstate)
UNSUPPORTED(fmi2GetDirectionalDerivative)
UNSUPPORTED(fmi2SetRealInputDerivatives)
UNSUPPORTED(fmi2GetRealOutputDerivatives)
UNSUPPORTED(fmi2CancelStep)
UNSUPPORTED(fmi2GetStatus)
UNSUPPORTED(fmi2GetRealStatus)
UNSUPPORTED(fmi2GetIntegerStatus)
UNSUPPORTED(fmi2GetBooleanStatus)
UNSUPPORTED(fmi2GetStringStatus)
