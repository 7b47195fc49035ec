/*
 * FMI 3.0 co-simulation entry points of the vendor-style test FMUs (the model comes from VENDOR_MODEL_HEADER).
 * Declarations written from the FMI 3.0 standard text, only what these FMUs need; value reference NV is the
 * independent variable time. Functions they do not support exist only so that loaders which bind every FMI
 * function find them; they log an error and return fmi3Error.
 */
#include <stdbool.h>
#include <stdint.h>
#include VENDOR_MODEL_HEADER

typedef void *fmi3Instance;
typedef void *fmi3InstanceEnvironment;
typedef uint32_t fmi3ValueReference;
typedef double fmi3Float64;
typedef bool fmi3Boolean;
typedef const char *fmi3String;
typedef enum { fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal } fmi3Status;
typedef void (*fmi3LogMessageCallback)(fmi3InstanceEnvironment, fmi3Status, fmi3String, fmi3String);

#define EXPORT __attribute__((visibility("default")))
#define VR_TIME NV

typedef struct {
    Model m;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Instance;

static void say(Instance *inst, fmi3Status st, const char *msg) {
    if (inst && inst->log) inst->log(inst->env, st, "logStatusError", msg);
}

static fmi3Status unsupported(fmi3Instance c, const char *fn) {
    char buf[160];
    snprintf(buf, sizeof buf, "%s is not supported by this FMU", fn);
    say((Instance *)c, fmi3Error, buf);
    return fmi3Error;
}

#define UNSUPPORTED(fn) EXPORT fmi3Status fn(fmi3Instance c) { return unsupported(c, #fn); }

EXPORT const char *fmi3GetVersion(void) { return "3.0"; }
EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cats[]) {
    return c ? fmi3OK : fmi3Error;
}

EXPORT fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible, fmi3Boolean loggingOn,
    fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed, const fmi3ValueReference required[], size_t nRequired,
    fmi3InstanceEnvironment env, fmi3LogMessageCallback log, void *intermediateUpdate) {
    Instance *inst;
    if (!token || strcmp(token, VENDOR_GUID) != 0 || nRequired > 0) {
        if (log) log(env, fmi3Error, "logStatusError", "wrong instantiationToken or intermediate variables asked");
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof(Instance));
    if (!inst) return NULL;
    inst->env = env;
    inst->log = log;
    model_defaults(&inst->m);
    return inst;
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources,
                                                 fmi3Boolean visible, fmi3Boolean loggingOn,
                                                 fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    if (log) log(env, fmi3Error, "logStatusError", "co-simulation only");
    return NULL;
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                                      fmi3Boolean visible, fmi3Boolean loggingOn,
                                                      fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                                      void *clockUpdate, void *lock, void *unlock) {
    if (log) log(env, fmi3Error, "logStatusError", "co-simulation only");
    return NULL;
}

EXPORT void fmi3FreeInstance(fmi3Instance c) { free(c); }

EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol,
                                              fmi3Float64 start, fmi3Boolean stopDef, fmi3Float64 stop) {
    Instance *inst = (Instance *)c;
    if (!inst || inst->m.state != ST_INSTANTIATED) return fmi3Error;
    inst->m.time = start;
    inst->m.state = ST_INIT;
    return fmi3OK;
}

EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Instance *inst = (Instance *)c;
    const char *err;
    if (!inst || inst->m.state != ST_INIT) return fmi3Error;
    err = model_init(&inst->m);
    if (err) {
        say(inst, fmi3Error, err);
        inst->m.state = ST_ERROR;
        return fmi3Error;
    }
    inst->m.state = ST_STEP;
    return fmi3OK;
}

EXPORT fmi3Status fmi3Terminate(fmi3Instance c) {
    if (!c) return fmi3Error;
    ((Instance *)c)->m.state = ST_TERMINATED;
    return fmi3OK;
}

EXPORT fmi3Status fmi3Reset(fmi3Instance c) {
    if (!c) return fmi3Error;
    model_defaults(&((Instance *)c)->m);
    return fmi3OK;
}

EXPORT fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, fmi3Float64 v[], size_t nv) {
    Instance *inst = (Instance *)c;
    size_t i;
    if (!inst || nv < n) return fmi3Error;
    for (i = 0; i < n; i++) {
        if (vr[i] == VR_TIME) v[i] = inst->m.time;
        else if (vr[i] < NV) v[i] = inst->m.r[vr[i]];
        else return fmi3Error;
    }
    return fmi3OK;
}

EXPORT fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t n, const fmi3Float64 v[],
                                 size_t nv) {
    Instance *inst = (Instance *)c;
    size_t i;
    char buf[200];
    if (!inst || nv < n) return fmi3Error;
    for (i = 0; i < n; i++) {
        int before_init = inst->m.state == ST_INSTANTIATED || inst->m.state == ST_INIT;
        if (!(is_input(vr[i]) || (is_parameter(vr[i]) && before_init))) {
            snprintf(buf, sizeof buf, "variable %s (vr %u) cannot be set now", vr[i] < NV ? NAMES[vr[i]] : "?", vr[i]);
            say(inst, fmi3Error, buf);
            return fmi3Error;
        }
        inst->m.r[vr[i]] = v[i];
    }
    return fmi3OK;
}

EXPORT fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetPrior,
                             fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                             fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Instance *inst = (Instance *)c;
    char buf[240];
    if (!inst) return fmi3Error;
    *eventHandlingNeeded = false;
    *terminateSimulation = false;
    *earlyReturn = false;
    *lastSuccessfulTime = t;
    if (inst->m.state != ST_STEP) {
        say(inst, fmi3Error, "fmi3DoStep called outside step mode");
        return fmi3Error;
    }
    if (model_step(&inst->m, t, h, buf, sizeof buf) != 0) {
        say(inst, fmi3Error, buf);
        inst->m.state = ST_ERROR;
        return fmi3Error;
    }
    *lastSuccessfulTime = t + h;
    return fmi3OK;
}

UNSUPPORTED(fmi3ActivateModelPartition)
UNSUPPORTED(fmi3CompletedIntegratorStep)
UNSUPPORTED(fmi3DeserializeFMUState)
UNSUPPORTED(fmi3EnterConfigurationMode)
UNSUPPORTED(fmi3EnterContinuousTimeMode)
UNSUPPORTED(fmi3EnterEventMode)
UNSUPPORTED(fmi3EnterStepMode)
UNSUPPORTED(fmi3EvaluateDiscreteStates)
UNSUPPORTED(fmi3ExitConfigurationMode)
UNSUPPORTED(fmi3FreeFMUState)
UNSUPPORTED(fmi3GetAdjointDerivative)
UNSUPPORTED(fmi3GetBinary)
UNSUPPORTED(fmi3GetBoolean)
UNSUPPORTED(fmi3GetClock)
UNSUPPORTED(fmi3GetContinuousStateDerivatives)
UNSUPPORTED(fmi3GetContinuousStates)
UNSUPPORTED(fmi3GetDirectionalDerivative)
UNSUPPORTED(fmi3GetEventIndicators)
UNSUPPORTED(fmi3GetFMUState)
UNSUPPORTED(fmi3GetFloat32)
UNSUPPORTED(fmi3GetInt16)
UNSUPPORTED(fmi3GetInt32)
UNSUPPORTED(fmi3GetInt64)
UNSUPPORTED(fmi3GetInt8)
UNSUPPORTED(fmi3GetIntervalDecimal)
UNSUPPORTED(fmi3GetIntervalFraction)
UNSUPPORTED(fmi3GetNominalsOfContinuousStates)
UNSUPPORTED(fmi3GetNumberOfContinuousStates)
UNSUPPORTED(fmi3GetNumberOfEventIndicators)
UNSUPPORTED(fmi3GetNumberOfVariableDependencies)
UNSUPPORTED(fmi3GetOutputDerivatives)
UNSUPPORTED(fmi3GetShiftDecimal)
UNSUPPORTED(fmi3GetShiftFraction)
UNSUPPORTED(fmi3GetString)
UNSUPPORTED(fmi3GetUInt16)
UNSUPPORTED(fmi3GetUInt32)
UNSUPPORTED(fmi3GetUInt64)
UNSUPPORTED(fmi3GetUInt8)
UNSUPPORTED(fmi3GetVariableDependencies)
UNSUPPORTED(fmi3SerializeFMUState)
UNSUPPORTED(fmi3SerializedFMUStateSize)
UNSUPPORTED(fmi3SetBinary)
UNSUPPORTED(fmi3SetBoolean)
UNSUPPORTED(fmi3SetClock)
UNSUPPORTED(fmi3SetContinuousStates)
UNSUPPORTED(fmi3SetFMUState)
UNSUPPORTED(fmi3SetFloat32)
UNSUPPORTED(fmi3SetInt16)
UNSUPPORTED(fmi3SetInt32)
UNSUPPORTED(fmi3SetInt64)
UNSUPPORTED(fmi3SetInt8)
UNSUPPORTED(fmi3SetIntervalDecimal)
UNSUPPORTED(fmi3SetIntervalFraction)
UNSUPPORTED(fmi3SetShiftDecimal)
UNSUPPORTED(fmi3SetShiftFraction)
UNSUPPORTED(fmi3SetString)
UNSUPPORTED(fmi3SetTime)
UNSUPPORTED(fmi3SetUInt16)
UNSUPPORTED(fmi3SetUInt32)
UNSUPPORTED(fmi3SetUInt64)
UNSUPPORTED(fmi3SetUInt8)
UNSUPPORTED(fmi3UpdateDiscreteStates)
