/*
 * robopid status shim: the FMI 2.0 binary of a robopid FMU (Linux).
 *
 * pythonfmu 0.7's binary (here renamed PYTHONFMU_BINARY, next to this library) runs the
 * Python slave. It can return fmi2OK, fmi2Discard (do_step returned False) or fmi2Fatal (any
 * Python exception); it cannot return fmi2Warning or fmi2Error. This library exports the
 * fmi2 functions, forwards each call to that binary and returns
 *
 *     the more severe of (the status the binary returned,
 *                         the most severe status among the messages the slave logged
 *                         during this call, fmi2Warning .. fmi2Error)
 *
 * so a refused parameter, an unknown value reference or a call in the wrong state reaches the
 * host as fmi2Error, with the instance alive (fmi2Reset, fmi2SetFMUstate, fmi2FreeInstance work).
 *
 * For that the shim must see every message, whatever the host's logging settings: the wrapped
 * binary always runs with logging on and all categories, and the shim applies the host's
 * settings itself. A message with a non-OK status (it explains the status of the call) always
 * reaches the host; an OK (informational) message only with logging on and its category
 * enabled (no categories given = all). Messages are forwarded unchanged (same format string,
 * no arguments).
 *
 * It also refuses, with fmi2Error, calls on a NULL or foreign component, and every call but
 * fmi2FreeInstance after the binary returned fmi2Fatal.
 *
 * Build: cc -shared -fPIC -O2 -fvisibility=hidden status_shim.c -ldl -o <modelIdentifier>.so
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define EXPORT __attribute__((visibility("default")))
#define SHIM_ABI 1
#define SHIM_MAGIC 0x7270696400000001ULL /* "rpid" + ABI */
#ifndef PYTHONFMU_BINARY
#define PYTHONFMU_BINARY "pythonfmu-export.so"
#endif

/* ---- FMI 2.0 types (fmi2TypesPlatform.h / fmi2FunctionTypes.h, "default" platform) ---------- */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;

typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);

typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* ---- the wrapped binary ------------------------------------------------------------------- */
#define FMI2_FUNCTIONS(X)                                                                          \
    X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetDebugLogging) X(fmi2SetupExperiment)          \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset)    \
    X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal)            \
    X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate)    \
    X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate)                   \
    X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives)     \
    X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus)              \
    X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

typedef struct {
    void *handle;
    fmi2Component (*fmi2Instantiate)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                     const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
    void (*fmi2FreeInstance)(fmi2Component);
    fmi2Status (*fmi2SetDebugLogging)(fmi2Component, fmi2Boolean, size_t, const fmi2String[]);
    fmi2Status (*fmi2SetupExperiment)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
    fmi2Status (*fmi2EnterInitializationMode)(fmi2Component);
    fmi2Status (*fmi2ExitInitializationMode)(fmi2Component);
    fmi2Status (*fmi2Terminate)(fmi2Component);
    fmi2Status (*fmi2Reset)(fmi2Component);
    fmi2Status (*fmi2GetReal)(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]);
    fmi2Status (*fmi2GetInteger)(fmi2Component, const fmi2ValueReference[], size_t, fmi2Integer[]);
    fmi2Status (*fmi2GetBoolean)(fmi2Component, const fmi2ValueReference[], size_t, fmi2Boolean[]);
    fmi2Status (*fmi2GetString)(fmi2Component, const fmi2ValueReference[], size_t, fmi2String[]);
    fmi2Status (*fmi2SetReal)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]);
    fmi2Status (*fmi2SetInteger)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Integer[]);
    fmi2Status (*fmi2SetBoolean)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Boolean[]);
    fmi2Status (*fmi2SetString)(fmi2Component, const fmi2ValueReference[], size_t, const fmi2String[]);
    fmi2Status (*fmi2GetFMUstate)(fmi2Component, fmi2FMUstate *);
    fmi2Status (*fmi2SetFMUstate)(fmi2Component, fmi2FMUstate);
    fmi2Status (*fmi2FreeFMUstate)(fmi2Component, fmi2FMUstate *);
    fmi2Status (*fmi2SerializedFMUstateSize)(fmi2Component, fmi2FMUstate, size_t *);
    fmi2Status (*fmi2SerializeFMUstate)(fmi2Component, fmi2FMUstate, fmi2Byte[], size_t);
    fmi2Status (*fmi2DeSerializeFMUstate)(fmi2Component, const fmi2Byte[], size_t, fmi2FMUstate *);
    fmi2Status (*fmi2GetDirectionalDerivative)(fmi2Component, const fmi2ValueReference[], size_t,
                                               const fmi2ValueReference[], size_t, const fmi2Real[], fmi2Real[]);
    fmi2Status (*fmi2SetRealInputDerivatives)(fmi2Component, const fmi2ValueReference[], size_t,
                                              const fmi2Integer[], const fmi2Real[]);
    fmi2Status (*fmi2GetRealOutputDerivatives)(fmi2Component, const fmi2ValueReference[], size_t,
                                               const fmi2Integer[], fmi2Real[]);
    fmi2Status (*fmi2DoStep)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
    fmi2Status (*fmi2CancelStep)(fmi2Component);
    fmi2Status (*fmi2GetStatus)(fmi2Component, const fmi2StatusKind, fmi2Status *);
    fmi2Status (*fmi2GetRealStatus)(fmi2Component, const fmi2StatusKind, fmi2Real *);
    fmi2Status (*fmi2GetIntegerStatus)(fmi2Component, const fmi2StatusKind, fmi2Integer *);
    fmi2Status (*fmi2GetBooleanStatus)(fmi2Component, const fmi2StatusKind, fmi2Boolean *);
    fmi2Status (*fmi2GetStringStatus)(fmi2Component, const fmi2StatusKind, fmi2String *);
    void (*finalizePythonInterpreter)(void);
} Inner;

static Inner inner;
static pthread_mutex_t inner_lock = PTHREAD_MUTEX_INITIALIZER;
static char inner_problem[1536];

/* Load the wrapped binary from this library's folder; 0 on success, else inner_problem says why. */
static int load_inner(void) {
    int result = 0;
    pthread_mutex_lock(&inner_lock);
    if (inner.handle == NULL) {
        Dl_info info;
        char path[1024];
        if (dladdr(&inner_problem, &info) == 0 || info.dli_fname == NULL) {
            snprintf(inner_problem, sizeof inner_problem, "cannot find the folder of the FMU binary");
            result = -1;
        } else {
            const char *slash = strrchr(info.dli_fname, '/');
            size_t dir = slash ? (size_t)(slash - info.dli_fname + 1) : 0;
            if (dir + sizeof PYTHONFMU_BINARY > sizeof path) {
                snprintf(inner_problem, sizeof inner_problem, "FMU binary path too long");
                result = -1;
            } else {
                memcpy(path, info.dli_fname, dir);
                memcpy(path + dir, PYTHONFMU_BINARY, sizeof PYTHONFMU_BINARY);
                void *handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
                if (handle == NULL) {
                    const char *why = dlerror();
                    snprintf(inner_problem, sizeof inner_problem, "cannot load %s: %s", path, why ? why : "?");
                    result = -1;
                } else {
                    Inner loaded;
                    memset(&loaded, 0, sizeof loaded);
                    loaded.handle = handle;
#define LOOKUP(name)                                                                               \
    if (result == 0) {                                                                             \
        *(void **)(&loaded.name) = dlsym(handle, #name);                                           \
        if (loaded.name == NULL) {                                                                 \
            snprintf(inner_problem, sizeof inner_problem, "%s does not export %s", path, #name);   \
            result = -1;                                                                           \
        }                                                                                          \
    }
                    FMI2_FUNCTIONS(LOOKUP)
#undef LOOKUP
                    *(void **)(&loaded.finalizePythonInterpreter) = dlsym(handle, "finalizePythonInterpreter");
                    if (result == 0) {
                        inner = loaded;
                    } else {
                        dlclose(handle);
                    }
                }
            }
        }
    }
    pthread_mutex_unlock(&inner_lock);
    return result;
}

/* ---- one instance ------------------------------------------------------------------------- */
typedef struct {
    unsigned long long magic;
    fmi2Component inner;
    fmi2CallbackFunctions host;    /* the host's callbacks */
    fmi2CallbackFunctions wrapped; /* what the binary gets: our logger, the host's memory */
    fmi2Status reported;           /* most severe status logged during the current call */
    int fatal;                     /* the binary returned fmi2Fatal */
    int logging_on;                /* the host's loggingOn */
    size_t n_categories;           /* the host's categories (0 = all) */
    char **categories;
    char name[256];
} Shim;

static void free_categories(Shim *s) {
    for (size_t i = 0; i < s->n_categories; ++i) free(s->categories[i]);
    free(s->categories);
    s->categories = NULL;
    s->n_categories = 0;
}

/* Should an informational (fmi2OK) message of `category` reach the host? */
static int host_wants(const Shim *s, fmi2String category) {
    if (!s->logging_on) return 0;
    if (s->n_categories == 0) return 1;
    for (size_t i = 0; i < s->n_categories; ++i)
        if (category && strcmp(category, s->categories[i]) == 0) return 1;
    return 0;
}

static __thread Shim *instantiating; /* the binary logs with a NULL environment in fmi2Instantiate */

static void note_status(Shim *s, fmi2Status status) {
    if (status >= fmi2Warning && status <= fmi2Error && status > s->reported) s->reported = status;
}

static void shim_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Shim *s = env ? (Shim *)env : instantiating;
    if (s == NULL) return;
    note_status(s, status);
    if (s->host.logger && (status != fmi2OK || host_wants(s, category)))
        s->host.logger(s->host.componentEnvironment, name, status, category, message);
}

static void shim_log(Shim *s, fmi2Status status, fmi2String message) {
    if (s->host.logger)
        s->host.logger(s->host.componentEnvironment, s->name, status,
                       status == fmi2Fatal ? "logStatusFatal" : "logStatusError", message);
}

/* The status of a forwarded call: the worse of what the binary returned and what was logged. */
static fmi2Status finish(Shim *s, fmi2Status status) {
    if (status == fmi2Fatal) s->fatal = 1;
    if (status < s->reported && status != fmi2Pending) status = s->reported;
    s->reported = fmi2OK;
    return status;
}

static Shim *shim_of(fmi2Component c) {
    Shim *s = (Shim *)c;
    return (s != NULL && s->magic == SHIM_MAGIC) ? s : NULL;
}

#define ENTER(c, function)                                                                         \
    Shim *s = shim_of(c);                                                                          \
    if (s == NULL) return fmi2Error;                                                               \
    if (s->fatal) {                                                                                \
        shim_log(s, fmi2Fatal, #function ": refused, this instance returned fmi2Fatal before "      \
                               "(only fmi2FreeInstance is allowed)");                              \
        return fmi2Fatal;                                                                          \
    }                                                                                              \
    s->reported = fmi2OK;

#define FORWARD(function, params, ...)                                                             \
    EXPORT fmi2Status function params {                                                            \
        ENTER(c, function)                                                                         \
        return finish(s, inner.function(s->inner, __VA_ARGS__));                                  \
    }

#define FORWARD0(function)                                                                         \
    EXPORT fmi2Status function(fmi2Component c) {                                                  \
        ENTER(c, function)                                                                         \
        return finish(s, inner.function(s->inner));                                                \
    }

/* ---- exported functions ------------------------------------------------------------------- */
EXPORT int robopid_status_shim_abi(void) { return SHIM_ABI; }

EXPORT void finalizePythonInterpreter(void) {
    if (inner.finalizePythonInterpreter) inner.finalizePythonInterpreter();
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }

EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    if (functions == NULL) return NULL;
    fmi2String name = instanceName ? instanceName : "";
    if (load_inner() != 0) {
        if (functions->logger) {
            char message[2048];
            size_t k = 0;
            /* the message is the host's format string: escape '%' of paths and dlerror() */
            const char *prefix = "cannot instantiate the FMU: ";
            for (const char *p = prefix; *p && k < sizeof message - 1; ++p) message[k++] = *p;
            for (const char *p = inner_problem; *p && k < sizeof message - 2; ++p) {
                if (*p == '%') message[k++] = '%';
                message[k++] = *p;
            }
            message[k] = '\0';
            functions->logger(functions->componentEnvironment, name, fmi2Fatal, "logStatusFatal", message);
        }
        return NULL;
    }
    Shim *s = (Shim *)calloc(1, sizeof(Shim));
    if (s == NULL) return NULL;
    s->magic = SHIM_MAGIC;
    s->host = *functions;
    s->wrapped = *functions;
    s->wrapped.logger = shim_logger;
    s->wrapped.stepFinished = NULL; /* canRunAsynchronuously = false */
    s->wrapped.componentEnvironment = s;
    s->logging_on = loggingOn != 0;
    snprintf(s->name, sizeof s->name, "%s", name);
    instantiating = s;
    s->inner = inner.fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, &s->wrapped,
                                     visible, 1 /* the shim filters; it must see every message */);
    instantiating = NULL;
    if (s->inner == NULL) {
        s->magic = 0;
        free(s);
        return NULL;
    }
    return s;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Shim *s = shim_of(c);
    if (s == NULL) return;
    inner.fmi2FreeInstance(s->inner);
    s->magic = 0;
    free_categories(s);
    free(s);
}

/* The host's settings stay with the shim; the wrapped binary keeps logging everything. */
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                      const fmi2String categories[]) {
    ENTER(c, fmi2SetDebugLogging)
    char **copy = NULL;
    if (nCategories > 0) {
        if (categories == NULL) {
            shim_log(s, fmi2Error, "fmi2SetDebugLogging: nCategories > 0 with categories = NULL");
            return fmi2Error;
        }
        copy = (char **)calloc(nCategories, sizeof(char *));
        if (copy == NULL) return fmi2Error;
        for (size_t i = 0; i < nCategories; ++i) {
            const char *text = categories[i] ? categories[i] : "";
            copy[i] = (char *)malloc(strlen(text) + 1);
            if (copy[i] == NULL) {
                for (size_t j = 0; j < i; ++j) free(copy[j]);
                free(copy);
                return fmi2Error;
            }
            strcpy(copy[i], text);
        }
    }
    free_categories(s);
    s->logging_on = loggingOn != 0;
    s->categories = copy;
    s->n_categories = nCategories;
    return finish(s, inner.fmi2SetDebugLogging(s->inner, 1, 0, NULL));
}
FORWARD(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                              fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime),
        toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime)
FORWARD0(fmi2EnterInitializationMode)
FORWARD0(fmi2ExitInitializationMode)
FORWARD0(fmi2Terminate)
FORWARD0(fmi2Reset)
FORWARD(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]), vr, nvr, value)
FORWARD(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]),
        vr, nvr, value)
FORWARD(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]),
        vr, nvr, value)
FORWARD(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]),
        vr, nvr, value)
FORWARD(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]),
        vr, nvr, value)
FORWARD(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]),
        vr, nvr, value)
FORWARD(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]),
        vr, nvr, value)
FORWARD(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]),
        vr, nvr, value)
FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *state), state)
FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate state), state)
FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *state), state)
FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate state, size_t *size), state, size)
FORWARD(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size),
        state, bytes, size)
FORWARD(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state),
        bytes, size, state)
FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference vUnknown[], size_t nUnknown,
                                       const fmi2ValueReference vKnown[], size_t nKnown, const fmi2Real dvKnown[],
                                       fmi2Real dvUnknown[]),
        vUnknown, nUnknown, vKnown, nKnown, dvKnown, dvUnknown)
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer order[], const fmi2Real value[]), vr, nvr, order, value)
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], fmi2Real value[]), vr, nvr, order, value)
FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                     fmi2Boolean noSetFMUStatePriorToCurrentPoint),
        currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint)
FORWARD0(fmi2CancelStep)
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind s_, fmi2Status *value), s_, value)
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind s_, fmi2Real *value), s_, value)
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s_, fmi2Integer *value), s_, value)
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s_, fmi2Boolean *value), s_, value)
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind s_, fmi2String *value), s_, value)
