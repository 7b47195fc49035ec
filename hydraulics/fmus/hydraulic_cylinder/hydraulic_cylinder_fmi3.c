/*
 * Reference FMI 3.0 co-simulation FMU: the same valve-controlled cylinder as
 * the FMI 2.0 FMU (the hydraulic core, mapped in cylinder_instance.h); this file holds only the
 * FMI 3.0 API.  Every FMI 3.0 function is exported (fmpy binds them all when it
 * loads the binary); Model Exchange, Scheduled Execution, clocks, event mode,
 * derivatives and non-Float64 variables are unsupported and return fmi3Error
 * with a log message.  Value reference HC_NVARS is the independent variable time.
 * The reference circuit FMU compiles the same entry points over its own instance
 * logic (FMU_INSTANCE_HEADER, see hydraulics/fmus/hydraulic_circuit/hydraulic_circuit_fmi3.c).
 */
#include "fmi3_min.h"
#ifndef FMU_INSTANCE_HEADER
#define FMU_INSTANCE_HEADER "cylinder_instance.h"
#endif
#include FMU_INSTANCE_HEADER

#define VR_TIME HC_NVARS

typedef struct {
    Model m;
    char name[128];
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
    int logging;
} Instance;

static void logmsg(Instance *inst, fmi3Status st, const char *cat, const char *msg) {
    if (inst && inst->logger) inst->logger(inst->env, st, cat, msg);
}

static fmi3Status unsupported(fmi3Instance c, const char *fn) {
    char buf[160];
    snprintf(buf, sizeof buf, "%s is not supported by this FMU", fn);
    logmsg((Instance *)c, fmi3Error, "error", buf);
    return fmi3Error;
}

/* ------------------------------------------- version, logging, instances */

FMI3_EXPORT const char *fmi3GetVersion(void) { return "3.0"; }

FMI3_EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cats[]) {
    if (!c) return fmi3Error;
    ((Instance *)c)->logging = on;
    return fmi3OK;
}

FMI3_EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String token,
                                                      fmi3String resourcePath, fmi3Boolean visible,
                                                      fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                                      fmi3LogMessageCallback logMessage) {
    if (logMessage) logMessage(env, fmi3Error, "error", "this FMU supports co-simulation only");
    return NULL;
}

FMI3_EXPORT fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String token, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[], size_t nRequiredIntermediateVariables,
    fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
    fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance *inst;
    if (!token || strcmp(token, HC_GUID) != 0) {
        if (logMessage) {
            char buf[200];
            snprintf(buf, sizeof buf, "instantiationToken mismatch: expected %s", HC_GUID);
            logMessage(env, fmi3Error, "error", buf);
        }
        return NULL;
    }
    if (nRequiredIntermediateVariables > 0) {
        if (logMessage) logMessage(env, fmi3Error, "error", "intermediate variable access is not supported");
        return NULL;
    }
    inst = (Instance *)calloc(1, sizeof(Instance));
    if (!inst) return NULL;
    snprintf(inst->name, sizeof inst->name, "%s", instanceName ? instanceName : "instance");
    inst->env = env;
    inst->logger = logMessage;
    inst->logging = loggingOn;
    model_defaults(&inst->m);
    return inst;
}

FMI3_EXPORT fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String token, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lockPreemption,
    fmi3UnlockPreemptionCallback unlockPreemption) {
    if (logMessage) logMessage(env, fmi3Error, "error", "this FMU supports co-simulation only");
    return NULL;
}

FMI3_EXPORT void fmi3FreeInstance(fmi3Instance c) { free(c); }

/* ------------------------------------------ initialization, termination */

FMI3_EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol,
                                                   fmi3Float64 startTime, fmi3Boolean stopDef,
                                                   fmi3Float64 stopTime) {
    Instance *inst = (Instance *)c;
    if (!inst) return fmi3Error;
    if (inst->m.state != ST_INSTANTIATED) {
        logmsg(inst, fmi3Error, "error", "fmi3EnterInitializationMode: instance is not in Instantiated state");
        return fmi3Error;
    }
    inst->m.time = startTime;
    inst->m.state = ST_INIT;
    return fmi3OK;
}

FMI3_EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Instance *inst = (Instance *)c;
    const char *err;
    if (!inst) return fmi3Error;
    if (inst->m.state != ST_INIT) {
        logmsg(inst, fmi3Error, "error", "fmi3ExitInitializationMode: not in Initialization Mode");
        return fmi3Error;
    }
    err = model_init(&inst->m);
    if (err) {
        logmsg(inst, fmi3Error, "error", err);
        inst->m.state = ST_ERROR;
        return fmi3Error;
    }
    inst->m.state = ST_STEP; /* eventModeUsed is ignored: the FMU has no events */
    return fmi3OK;
}

FMI3_EXPORT fmi3Status fmi3EnterEventMode(fmi3Instance c) { return unsupported(c, "fmi3EnterEventMode"); }

FMI3_EXPORT fmi3Status fmi3Terminate(fmi3Instance c) {
    Instance *inst = (Instance *)c;
    if (!inst) return fmi3Error;
    inst->m.state = ST_TERMINATED;
    return fmi3OK;
}

FMI3_EXPORT fmi3Status fmi3Reset(fmi3Instance c) {
    Instance *inst = (Instance *)c;
    if (!inst) return fmi3Error;
    model_defaults(&inst->m);
    return fmi3OK;
}

/* -------------------------------------------------------- Float64 values */

FMI3_EXPORT fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                      fmi3Float64 values[], size_t nValues) {
    Instance *inst = (Instance *)c;
    size_t i;
    if (!inst) return fmi3Error;
    if (nValues != nvr) {
        logmsg(inst, fmi3Error, "error", "fmi3GetFloat64: nValues must equal nValueReferences (scalars only)");
        return fmi3Error;
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] == VR_TIME) values[i] = inst->m.time;
        else if (vr[i] < HC_NVARS) values[i] = inst->m.r[vr[i]];
        else {
            logmsg(inst, fmi3Error, "error", "fmi3GetFloat64: value reference out of range");
            return fmi3Error;
        }
    }
    return fmi3OK;
}

FMI3_EXPORT fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                      const fmi3Float64 values[], size_t nValues) {
    Instance *inst = (Instance *)c;
    size_t i;
    if (!inst) return fmi3Error;
    if (nValues != nvr) {
        logmsg(inst, fmi3Error, "error", "fmi3SetFloat64: nValues must equal nValueReferences (scalars only)");
        return fmi3Error;
    }
    for (i = 0; i < nvr; i++) {
        const char *err = vr[i] == VR_TIME ? "cannot set the independent variable time" : model_check_set(&inst->m, vr[i]);
        if (err) {
            logmsg(inst, fmi3Error, "error", err);
            return fmi3Error;
        }
        inst->m.r[vr[i]] = values[i];
    }
    return fmi3OK;
}

/* the FMU has no variables of the other types: only empty requests succeed */
#define NO_VARS(fn, T)                                                                                       \
    FMI3_EXPORT fmi3Status fn(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, T values[],         \
                              size_t nValues) {                                                              \
        return nvr == 0 ? fmi3OK : unsupported(c, #fn " (the FMU has only Float64 variables)");           \
    }
NO_VARS(fmi3GetFloat32, fmi3Float32)
NO_VARS(fmi3GetInt8, fmi3Int8)
NO_VARS(fmi3GetUInt8, fmi3UInt8)
NO_VARS(fmi3GetInt16, fmi3Int16)
NO_VARS(fmi3GetUInt16, fmi3UInt16)
NO_VARS(fmi3GetInt32, fmi3Int32)
NO_VARS(fmi3GetUInt32, fmi3UInt32)
NO_VARS(fmi3GetInt64, fmi3Int64)
NO_VARS(fmi3GetUInt64, fmi3UInt64)
NO_VARS(fmi3GetBoolean, fmi3Boolean)
NO_VARS(fmi3GetString, fmi3String)
NO_VARS(fmi3SetFloat32, const fmi3Float32)
NO_VARS(fmi3SetInt8, const fmi3Int8)
NO_VARS(fmi3SetUInt8, const fmi3UInt8)
NO_VARS(fmi3SetInt16, const fmi3Int16)
NO_VARS(fmi3SetUInt16, const fmi3UInt16)
NO_VARS(fmi3SetInt32, const fmi3Int32)
NO_VARS(fmi3SetUInt32, const fmi3UInt32)
NO_VARS(fmi3SetInt64, const fmi3Int64)
NO_VARS(fmi3SetUInt64, const fmi3UInt64)
NO_VARS(fmi3SetBoolean, const fmi3Boolean)
NO_VARS(fmi3SetString, const fmi3String)

FMI3_EXPORT fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                                     fmi3Binary values[], size_t nValues) {
    return nvr == 0 ? fmi3OK : unsupported(c, "fmi3GetBinary");
}
FMI3_EXPORT fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                     const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    return nvr == 0 ? fmi3OK : unsupported(c, "fmi3SetBinary");
}
FMI3_EXPORT fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    return nvr == 0 ? fmi3OK : unsupported(c, "fmi3GetClock");
}
FMI3_EXPORT fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Clock values[]) {
    return nvr == 0 ? fmi3OK : unsupported(c, "fmi3SetClock");
}

/* ---------------------------------------------------------- dependencies */

FMI3_EXPORT fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n) {
    return unsupported(c, "fmi3GetNumberOfVariableDependencies");
}
FMI3_EXPORT fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                                   size_t elementIndicesOfDependent[],
                                                   fmi3ValueReference independents[],
                                                   size_t elementIndicesOfIndependents[],
                                                   fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    return unsupported(c, "fmi3GetVariableDependencies");
}

/* ------------------------------------------------------------- FMU state */

FMI3_EXPORT fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *s) {
    Instance *inst = (Instance *)c;
    Model *copy;
    if (!inst || !s) return fmi3Error;
    copy = *s ? (Model *)*s : (Model *)malloc(sizeof(Model));
    if (!copy) return fmi3Error;
    *copy = inst->m;
    *s = copy;
    return fmi3OK;
}

FMI3_EXPORT fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState s) {
    Instance *inst = (Instance *)c;
    if (!inst || !s) return fmi3Error;
    inst->m = *(Model *)s;
    return fmi3OK;
}

FMI3_EXPORT fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s) {
    if (s && *s) { free(*s); *s = NULL; }
    return fmi3OK;
}

FMI3_EXPORT fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState s, size_t *size) {
    if (!size) return fmi3Error;
    *size = sizeof(Model);
    return fmi3OK;
}

FMI3_EXPORT fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState s, fmi3Byte buf[], size_t size) {
    if (!s || size < sizeof(Model)) return fmi3Error;
    memcpy(buf, s, sizeof(Model));
    return fmi3OK;
}

FMI3_EXPORT fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte buf[], size_t size, fmi3FMUState *s) {
    Model *copy;
    if (size != sizeof(Model) || !s) return fmi3Error;
    copy = *s ? (Model *)*s : (Model *)malloc(sizeof(Model));
    if (!copy) return fmi3Error;
    memcpy(copy, buf, sizeof(Model));
    *s = copy;
    return fmi3OK;
}

/* ----------------------------------------------------------- derivatives */

FMI3_EXPORT fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    return unsupported(c, "fmi3GetDirectionalDerivative");
}
FMI3_EXPORT fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                                size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                                const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                                size_t nSensitivity) {
    return unsupported(c, "fmi3GetAdjointDerivative");
}

/* ------------------------------------------- configuration mode, clocks */

FMI3_EXPORT fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    return unsupported(c, "fmi3EnterConfigurationMode");
}
FMI3_EXPORT fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) { return unsupported(c, "fmi3ExitConfigurationMode"); }
FMI3_EXPORT fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                              fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    return unsupported(c, "fmi3GetIntervalDecimal");
}
FMI3_EXPORT fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                               fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                               fmi3IntervalQualifier qualifiers[]) {
    return unsupported(c, "fmi3GetIntervalFraction");
}
FMI3_EXPORT fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                           fmi3Float64 shifts[]) {
    return unsupported(c, "fmi3GetShiftDecimal");
}
FMI3_EXPORT fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                            fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    return unsupported(c, "fmi3GetShiftFraction");
}
FMI3_EXPORT fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                              const fmi3Float64 intervals[]) {
    return unsupported(c, "fmi3SetIntervalDecimal");
}
FMI3_EXPORT fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                               const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    return unsupported(c, "fmi3SetIntervalFraction");
}
FMI3_EXPORT fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                           const fmi3Float64 shifts[]) {
    return unsupported(c, "fmi3SetShiftDecimal");
}
FMI3_EXPORT fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                            const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    return unsupported(c, "fmi3SetShiftFraction");
}
FMI3_EXPORT fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) { return unsupported(c, "fmi3EvaluateDiscreteStates"); }
FMI3_EXPORT fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *discreteStatesNeedUpdate,
                                                fmi3Boolean *terminateSimulation,
                                                fmi3Boolean *nominalsOfContinuousStatesChanged,
                                                fmi3Boolean *valuesOfContinuousStatesChanged,
                                                fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    return unsupported(c, "fmi3UpdateDiscreteStates");
}

/* ------------------------------------------------ model exchange (none) */

FMI3_EXPORT fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) { return unsupported(c, "fmi3EnterContinuousTimeMode"); }
FMI3_EXPORT fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                                   fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    return unsupported(c, "fmi3CompletedIntegratorStep");
}
FMI3_EXPORT fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) { return unsupported(c, "fmi3SetTime"); }
FMI3_EXPORT fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t n) {
    return unsupported(c, "fmi3SetContinuousStates");
}
FMI3_EXPORT fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t n) {
    return unsupported(c, "fmi3GetContinuousStateDerivatives");
}
FMI3_EXPORT fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t n) {
    return unsupported(c, "fmi3GetEventIndicators");
}
FMI3_EXPORT fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n) {
    return unsupported(c, "fmi3GetContinuousStates");
}
FMI3_EXPORT fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[], size_t n) {
    return unsupported(c, "fmi3GetNominalsOfContinuousStates");
}
FMI3_EXPORT fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    return unsupported(c, "fmi3GetNumberOfEventIndicators");
}
FMI3_EXPORT fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    return unsupported(c, "fmi3GetNumberOfContinuousStates");
}

/* -------------------------------------------------------- co-simulation */

FMI3_EXPORT fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    Instance *inst = (Instance *)c;
    if (inst && inst->m.state == ST_STEP) return fmi3OK; /* already there: the FMU never enters Event Mode */
    return unsupported(c, "fmi3EnterStepMode outside Step Mode (no Event Mode)");
}

FMI3_EXPORT fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                                const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    return unsupported(c, "fmi3GetOutputDerivatives (maxOutputDerivativeOrder = 0)");
}

FMI3_EXPORT fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h,
                                  fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean *eventHandlingNeeded,
                                  fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                                  fmi3Float64 *lastSuccessfulTime) {
    Instance *inst = (Instance *)c;
    char buf[200];
    int rc;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = t;
    if (!inst) return fmi3Error;
    rc = model_do_step(&inst->m, t, h, buf, sizeof buf);
    if (rc != 0) {
        logmsg(inst, fmi3Error, "error", buf);
        return fmi3Error;
    }
    if (lastSuccessfulTime) *lastSuccessfulTime = inst->m.time;
    return fmi3OK;
}

FMI3_EXPORT fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference,
                                                  fmi3Float64 activationTime) {
    return unsupported(c, "fmi3ActivateModelPartition");
}
