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
 * Python for hosts without one (docs/tool-import.md). pythonfmu's binary needs a running
 * interpreter in the process but does not link libpython. Before the first fmi2Instantiate
 * loads that binary, the shim checks whether the process has Python:
 *   - an initialized interpreter (fmpy, a Python master or tool): it is used as it is;
 *   - none: the shim reads a Python record (key = value lines: version, executable, home,
 *     library, one "path" line per sys.path entry) from the first of
 *       1. the file named by $ROBOPID_FMU_PYTHON,
 *       2. $XDG_CONFIG_HOME/robopid/fmu-python.cfg (else ~/.config/robopid/fmu-python.cfg),
 *       3. <resources>/PYTHON_RECORD, written when the FMU was built (robopid fmu-env
 *          rewrites it for another Python),
 *     loads that libpython globally, sets the interpreter's home and program name, ignores
 *     the PYTHON* environment variables and the user site folder, starts it without signal
 *     handlers (the host keeps SIGINT), sets sys.path to the record's paths and releases the
 *     GIL, so that pythonfmu's binary finds the interpreter initialized and leaves it alone.
 *     When none is usable, fmi2Instantiate returns NULL with one message saying what was
 *     looked for and how to fix it.
 * The interpreter lives as long as the process: it is never finalized (finalizing an
 * interpreter with numba's threads and extension modules loaded is not safe), and libpython
 * and the wrapped binary are never unloaded.
 *
 * Clean exit. pythonfmu's binary keeps a static shared_ptr<PyState> that its static destructor
 * and its library destructor both release at exit (an abort, "corrupted double-linked list",
 * whenever it is still set). The shim empties it through the binary's
 * finalizePythonInterpreter() from an exit handler registered after the binary is loaded, so
 * that handler runs before the binary's own exit code. The PyState never owns the interpreter
 * (the host or the shim started it), so emptying it is harmless at any time.
 *
 * Build: cc -shared -fPIC -O2 -fvisibility=hidden status_shim.c -ldl -o <modelIdentifier>.so
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <pthread.h>
#include <pwd.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <wchar.h>

#define EXPORT __attribute__((visibility("default")))
#define SHIM_ABI 1
#define SHIM_MAGIC 0x7270696400000001ULL /* "rpid" + ABI */
#ifndef PYTHONFMU_BINARY
#define PYTHONFMU_BINARY "pythonfmu-export.so"
#endif
#ifndef PYTHON_RECORD
#define PYTHON_RECORD "robopid_python.cfg"
#endif
#define FIX_HINT "Fix: run 'robopid fmu-env <this FMU>.fmu --python /path/to/python3' (docs/tool-import.md)"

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
static char inner_problem[4096];

/* ---- Python for hosts without one ----------------------------------------------------------- */
#define RECORD_MAX_PATHS 64
#define RECORD_TEXT 1024
typedef struct {
    char source[RECORD_TEXT + 64]; /* the record file */
    char version[32];         /* "3.11" */
    char executable[RECORD_TEXT];
    char home[RECORD_TEXT];   /* the interpreter's base prefix */
    char library[RECORD_TEXT];
    int n_paths;
    char *paths[RECORD_MAX_PATHS]; /* sys.path */
} PythonRecord;

static void free_record(PythonRecord *r) {
    for (int i = 0; i < r->n_paths; ++i) free(r->paths[i]);
    r->n_paths = 0;
}

static char *strip(char *text) {
    while (*text == ' ' || *text == '\t') ++text;
    size_t n = strlen(text);
    while (n > 0 && (text[n - 1] == '\n' || text[n - 1] == '\r' || text[n - 1] == ' ' || text[n - 1] == '\t'))
        text[--n] = '\0';
    return text;
}

static int copy_text(char *out, size_t size, const char *value) {
    if (strlen(value) >= size) return -1;
    memcpy(out, value, strlen(value) + 1);
    return 0;
}

/* Read a Python record: 0 read, 1 no such file, -1 unusable (why says so). */
static int read_record(const char *file, PythonRecord *r, char *why, size_t why_size) {
    memset(r, 0, sizeof *r);
    snprintf(r->source, sizeof r->source, "%.1080s", file);
    FILE *f = fopen(file, "r");
    if (f == NULL) {
        if (errno == ENOENT || errno == ENOTDIR) return 1;
        snprintf(why, why_size, "cannot read it: %s", strerror(errno));
        return -1;
    }
    char line[4096];
    int number = 0;
    while (fgets(line, sizeof line, f)) {
        ++number;
        char *text = strip(line);
        if (*text == '\0' || *text == '#') continue;
        char *eq = strchr(text, '=');
        if (eq == NULL) {
            snprintf(why, why_size, "line %d: expected 'key = value'", number);
            fclose(f);
            free_record(r);
            return -1;
        }
        *eq = '\0';
        char *key = strip(text), *value = strip(eq + 1);
        int bad = 0;
        if (strcmp(key, "version") == 0) bad = copy_text(r->version, sizeof r->version, value);
        else if (strcmp(key, "executable") == 0) bad = copy_text(r->executable, sizeof r->executable, value);
        else if (strcmp(key, "home") == 0) bad = copy_text(r->home, sizeof r->home, value);
        else if (strcmp(key, "library") == 0) bad = copy_text(r->library, sizeof r->library, value);
        else if (strcmp(key, "path") == 0) {
            if (r->n_paths == RECORD_MAX_PATHS || (r->paths[r->n_paths] = strdup(value)) == NULL) bad = 1;
            else ++r->n_paths;
        } /* other keys: written by newer versions, not needed here */
        if (bad) {
            snprintf(why, why_size, "line %d: %s too long or too many", number, key);
            fclose(f);
            free_record(r);
            return -1;
        }
    }
    fclose(f);
    const char *missing = r->library[0] == '\0' ? "library" : r->home[0] == '\0' ? "home"
                        : r->version[0] == '\0' ? "version" : r->n_paths == 0 ? "path" : NULL;
    if (missing) {
        snprintf(why, why_size, "it has no '%s = ...' line", missing);
        free_record(r);
        return -1;
    }
    return 0;
}

/* The folder of an fmuResourceLocation URI ("file:///a/b", "file:/a/b", "file://localhost/a/b"). */
static int resources_folder(const char *uri, char *out, size_t size) {
    if (uri == NULL) return -1;
    const char *p = uri;
    if (strncmp(p, "file://localhost/", 17) == 0) p += 16;
    else if (strncmp(p, "file://", 7) == 0) p += 7;
    else if (strncmp(p, "file:", 5) == 0) p += 5;
    if (*p != '/') return -1;
    size_t k = 0;
    for (; *p && k + 1 < size; ++p) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            char *end;
            long c = strtol(hex, &end, 16);
            if (*end == '\0') {
                out[k++] = (char)c;
                p += 2;
                continue;
            }
        }
        out[k++] = *p;
    }
    while (k > 1 && out[k - 1] == '/') --k;
    out[k] = '\0';
    return 0;
}

static int is_file(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static int is_folder(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

/* Append `text` to `code` as a Python string literal; -1 when it does not fit. */
static int append_literal(char *code, size_t size, size_t *k, const char *text) {
    if (*k + 2 >= size) return -1;
    code[(*k)++] = '\'';
    for (const unsigned char *p = (const unsigned char *)text; *p; ++p) {
        if (*k + 6 >= size) return -1;
        if (*p == '\\' || *p == '\'') {
            code[(*k)++] = '\\';
            code[(*k)++] = (char)*p;
        } else if (*p < 0x20) {
            *k += (size_t)snprintf(code + *k, size - *k, "\\x%02x", *p);
        } else {
            code[(*k)++] = (char)*p;
        }
    }
    code[(*k)++] = '\'';
    code[*k] = '\0';
    return 0;
}

typedef int (*IntFunction)(void);

/* Start the interpreter of record `r`; 0 on success, else why says what failed. */
static int start_recorded_python(const PythonRecord *r, char *why, size_t why_size) {
    void *lib = dlopen(r->library, RTLD_NOW | RTLD_GLOBAL | RTLD_NODELETE);
    if (lib == NULL) {
        const char *error = dlerror();
        snprintf(why, why_size, "cannot load its library %s: %s", r->library, error ? error : "?");
        return -1;
    }
    IntFunction is_initialized = (IntFunction)dlsym(lib, "Py_IsInitialized");
    const char *(*get_version)(void) = (const char *(*)(void))dlsym(lib, "Py_GetVersion");
    wchar_t *(*decode)(const char *, size_t *) = (wchar_t *(*)(const char *, size_t *))dlsym(lib, "Py_DecodeLocale");
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(lib, "Py_SetPythonHome");
    void (*set_program)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(lib, "Py_SetProgramName");
    void (*initialize)(int) = (void (*)(int))dlsym(lib, "Py_InitializeEx");
    int (*run)(const char *) = (int (*)(const char *))dlsym(lib, "PyRun_SimpleString");
    void *(*save_thread)(void) = (void *(*)(void))dlsym(lib, "PyEval_SaveThread");
    if (!is_initialized || !get_version || !decode || !set_home || !set_program || !initialize || !run ||
        !save_thread) {
        snprintf(why, why_size, "%s lacks the embedding functions this FMU uses (Python 3.10 to 3.15 have them)",
                 r->library);
        return -1;
    }
    if (is_initialized()) return 0; /* the host had this library loaded and started */
    const char *version = get_version();
    int major = 0, minor = 0, want_major = 0, want_minor = 0;
    if (sscanf(version, "%d.%d", &major, &minor) != 2 || major != 3 || minor < 10) {
        snprintf(why, why_size, "%s is Python %.20s; the FMU needs Python 3.10 or newer", r->library, version);
        return -1;
    }
    if (sscanf(r->version, "%d.%d", &want_major, &want_minor) != 2 || want_major != major || want_minor != minor) {
        snprintf(why, why_size, "%s is Python %d.%d, but the record says version = %s", r->library, major, minor,
                 r->version);
        return -1;
    }
    if (!is_folder(r->home)) {
        snprintf(why, why_size, "its home %s is not a folder", r->home);
        return -1;
    }
    char landmark[RECORD_TEXT + 64];
    snprintf(landmark, sizeof landmark, "%s/lib/python%d.%d/encodings/__init__.py", r->home, major, minor);
    if (!is_file(landmark)) { /* Py_InitializeEx would abort the host without it */
        snprintf(why, why_size, "no standard library under its home: %s is missing", landmark);
        return -1;
    }
    static char code[96 * 1024];
    size_t k = (size_t)snprintf(code, sizeof code, "import sys\nsys.path[:] = [");
    int too_long = 0;
    for (int i = 0; i < r->n_paths && !too_long; ++i) {
        if (i > 0) code[k++] = ',';
        too_long = append_literal(code, sizeof code, &k, r->paths[i]);
    }
    if (too_long || k + 4 >= sizeof code) {
        snprintf(why, why_size, "its paths are too long");
        return -1;
    }
    memcpy(code + k, "]\n", 3);
    /* kept for the life of the process: the interpreter keeps these pointers */
    wchar_t *home = decode(r->home, NULL);
    wchar_t *program = r->executable[0] ? decode(r->executable, NULL) : NULL;
    if (home == NULL || (r->executable[0] && program == NULL)) {
        snprintf(why, why_size, "its home or executable cannot be decoded in this locale");
        return -1;
    }
    int *ignore_environment = (int *)dlsym(lib, "Py_IgnoreEnvironmentFlag");
    int *no_user_site = (int *)dlsym(lib, "Py_NoUserSiteDirectory");
    if (ignore_environment) *ignore_environment = 1; /* a PYTHONHOME for another Python must not leak in */
    if (no_user_site) *no_user_site = 1;
    set_home(home);
    if (program) set_program(program);
    initialize(0); /* 0: no signal handlers, SIGINT stays the host's */
    if (!is_initialized()) {
        snprintf(why, why_size, "Py_InitializeEx did not start %s", r->library);
        return -1;
    }
    int failed = run(code);
    save_thread(); /* release the GIL: pythonfmu takes it with PyGILState_Ensure in every call */
    if (failed) {
        snprintf(why, why_size, "setting sys.path from it failed");
        return -1;
    }
    return 0;
}

static void user_record_path(char *out, size_t size) {
    const char *base = getenv("XDG_CONFIG_HOME");
    if (base && base[0] == '/') {
        snprintf(out, size, "%s/robopid/fmu-python.cfg", base);
        return;
    }
    const char *home = getenv("HOME");
    if (home == NULL || home[0] != '/') {
        struct passwd *pw = getpwuid(getuid());
        home = pw ? pw->pw_dir : NULL;
    }
    if (home) snprintf(out, size, "%s/.config/robopid/fmu-python.cfg", home);
    else out[0] = '\0';
}

static int python_state; /* 1 once this shim started the interpreter */

/* Make sure the process has a running interpreter; 0 if so, else inner_problem says why.
 * Called under inner_lock, which serializes the FMU instances of this library; robopid FMUs of
 * other files are other copies of this code with their own lock, so a host must not make its
 * very first fmi2Instantiate calls of two such FMUs from two threads at the same time in a
 * process without Python (hosts instantiate from one thread; docs/tool-import.md). */
static int ensure_python(const char *resource_uri) {
    IntFunction in_process = (IntFunction)dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (in_process && in_process()) return 0; /* fmpy, a Python master or tool: use it as it is */
    if (python_state == 1) return 0;
    char candidates[3][RECORD_TEXT + 64];
    const char *labels[3] = {"$ROBOPID_FMU_PYTHON", "the per-user record", "the FMU's record"};
    const char *env = getenv("ROBOPID_FMU_PYTHON");
    snprintf(candidates[0], sizeof candidates[0], "%s", env ? env : "");
    user_record_path(candidates[1], sizeof candidates[1]);
    char resources[RECORD_TEXT];
    if (resources_folder(resource_uri, resources, sizeof resources) == 0)
        snprintf(candidates[2], sizeof candidates[2], "%s/%s", resources, PYTHON_RECORD);
    else
        candidates[2][0] = '\0';
    char looked[3 * (RECORD_TEXT + 128)] = "";
    size_t used = 0;
    for (int i = 0; i < 3; ++i) {
        char detail[2048] = "";
        PythonRecord record;
        int found = candidates[i][0] ? read_record(candidates[i], &record, detail, sizeof detail) : 1;
        if (found == 1) {
            used += (size_t)snprintf(looked + used, sizeof looked - used, "%s%s%s%s (%s)", used ? "; " : "",
                                     labels[i], candidates[i][0] ? " " : "", candidates[i],
                                     candidates[i][0] ? "no such file" : i == 0 ? "not set"
                                     : i == 1 ? "no home folder" : "fmuResourceLocation is not a file URI");
            if (used >= sizeof looked) used = sizeof looked - 1;
            if (i == 0 && env && env[0]) break; /* an explicit choice that is missing is an error */
            continue;
        }
        if (found == 0) {
            int started = start_recorded_python(&record, detail, sizeof detail);
            free_record(&record);
            if (started == 0) {
                python_state = 1;
                return 0;
            }
        }
        snprintf(inner_problem, sizeof inner_problem,
                 "the host process has no Python, and %s %s cannot start one: %s. %s", labels[i], candidates[i],
                 detail, FIX_HINT);
        return -1;
    }
    snprintf(inner_problem, sizeof inner_problem,
             "the host process has no Python, and no Python record was found: %s. %s", looked, FIX_HINT);
    return -1;
}

/* Empty pythonfmu's static PyState before its own exit code runs (see the top of this file). */
static void release_pythonfmu_state(void) {
    if (inner.finalizePythonInterpreter) inner.finalizePythonInterpreter();
}

/* Start Python if the process has none, then load the wrapped binary from this library's
 * folder; 0 on success, else inner_problem says why. */
static int load_inner(const char *resource_uri) {
    int result = 0;
    pthread_mutex_lock(&inner_lock);
    if (inner.handle == NULL && ensure_python(resource_uri) != 0) {
        result = -1;
    } else if (inner.handle == NULL) {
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
                        /* registered after the binary's static objects: runs before their
                         * destructors at exit, or at dlclose of this library */
                        atexit(release_pythonfmu_state);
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
    struct StateHandle *states;    /* the FMU states this instance handed out */
} Shim;

/* An FMU state as the host sees it: a handle the shim issued, wrapping the binary's state.
 * The host's pointers are only ever compared with the instance's list, never dereferenced
 * before they are found there, so a freed, foreign or made-up pointer cannot crash the host. */
typedef struct StateHandle {
    unsigned long long magic;
    struct StateHandle *next;
    fmi2FMUstate inner;
} StateHandle;
#define STATE_MAGIC 0x7270696453544154ULL /* "rpidSTAT" */

/* A serialized state: this header, then the binary's bytes.
 *   8 bytes  "RPIDSTA1"
 *   8 bytes  payload length, little-endian
 *   8 bytes  FNV-1a 64 of the payload, little-endian */
#define STATE_HEADER 24
static const char STATE_TAG[8] = {'R', 'P', 'I', 'D', 'S', 'T', 'A', '1'};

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
    if (load_inner(fmuResourceLocation) != 0) {
        if (functions->logger) {
            char message[sizeof inner_problem + 64];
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
    while (s->states != NULL) { /* states the host did not free */
        StateHandle *h = s->states;
        s->states = h->next;
        if (!s->fatal) inner.fmi2FreeFMUstate(s->inner, &h->inner);
        h->magic = 0;
        free(h);
    }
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
/* ---- FMU states: handles the shim owns ---------------------------------------------------- */

/* The handle `state` if this instance issued it and has not freed it, else NULL. */
static StateHandle *find_state(const Shim *s, fmi2FMUstate state) {
    for (StateHandle *h = s->states; h != NULL; h = h->next)
        if ((void *)h == state) return h;
    return NULL;
}

/* Log `function: why` for the host as fmi2Error, with the instance name in front ('%' doubled:
 * hosts use the message as a printf format), and return fmi2Error. */
static fmi2Status refuse(Shim *s, const char *function, const char *why) {
    char message[768];
    size_t k = 0;
    for (const char *p = s->name; *p && k < 300; ++p) {
        if (*p == '%') message[k++] = '%';
        message[k++] = *p;
    }
    snprintf(message + k, sizeof message - k, ": %s: %s", function, why);
    shim_log(s, fmi2Error, message);
    return fmi2Error;
}

#define UNKNOWN_STATE "not an FMU state of this instance (already freed, of another instance or FMU, or not a state)"

static StateHandle *new_state(Shim *s, fmi2FMUstate inner_state) {
    StateHandle *h = (StateHandle *)calloc(1, sizeof *h);
    if (h == NULL) return NULL;
    h->magic = STATE_MAGIC;
    h->inner = inner_state;
    h->next = s->states;
    s->states = h;
    return h;
}

static unsigned long long fnv1a(const unsigned char *data, size_t n) {
    unsigned long long hash = 0xcbf29ce484222325ULL;
    for (size_t i = 0; i < n; ++i) {
        hash ^= data[i];
        hash *= 0x100000001b3ULL;
    }
    return hash;
}

static void put_u64(unsigned char *out, unsigned long long value) {
    for (int i = 0; i < 8; ++i) out[i] = (unsigned char)(value >> (8 * i));
}

static unsigned long long get_u64(const unsigned char *in) {
    unsigned long long value = 0;
    for (int i = 7; i >= 0; --i) value = (value << 8) | in[i];
    return value;
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(c, fmi2GetFMUstate)
    if (state == NULL) return refuse(s, "fmi2GetFMUstate", "FMUstate = NULL (expected the address of a pointer)");
    StateHandle *reuse = NULL;
    if (*state != NULL && (reuse = find_state(s, *state)) == NULL)
        return refuse(s, "fmi2GetFMUstate", "*FMUstate is " UNKNOWN_STATE "; pass NULL for a new state");
    fmi2FMUstate fresh = NULL;
    fmi2Status status = finish(s, inner.fmi2GetFMUstate(s->inner, &fresh));
    if (status > fmi2Warning || fresh == NULL) return status > fmi2Warning ? status : fmi2Error;
    if (reuse != NULL) { /* "a previously returned FMUstate": updated in place */
        fmi2FMUstate old = reuse->inner;
        reuse->inner = fresh;
        inner.fmi2FreeFMUstate(s->inner, &old);
        s->reported = fmi2OK;
        return status;
    }
    StateHandle *h = new_state(s, fresh);
    if (h == NULL) {
        inner.fmi2FreeFMUstate(s->inner, &fresh);
        return refuse(s, "fmi2GetFMUstate", "out of memory");
    }
    *state = h;
    return status;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    ENTER(c, fmi2SetFMUstate)
    StateHandle *h = find_state(s, state);
    if (h == NULL) return refuse(s, "fmi2SetFMUstate", "FMUstate is " UNKNOWN_STATE);
    return finish(s, inner.fmi2SetFMUstate(s->inner, h->inner));
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    ENTER(c, fmi2FreeFMUstate)
    if (state == NULL || *state == NULL) return fmi2OK; /* FMI 2.0: a NULL state is ignored */
    StateHandle **link = &s->states;
    while (*link != NULL && (void *)*link != *state) link = &(*link)->next;
    if (*link == NULL) return refuse(s, "fmi2FreeFMUstate", "*FMUstate is " UNKNOWN_STATE);
    StateHandle *h = *link;
    *link = h->next;
    fmi2Status status = finish(s, inner.fmi2FreeFMUstate(s->inner, &h->inner));
    h->magic = 0;
    free(h);
    *state = NULL;
    return status;
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    ENTER(c, fmi2SerializedFMUstateSize)
    StateHandle *h = find_state(s, state);
    if (h == NULL) return refuse(s, "fmi2SerializedFMUstateSize", "FMUstate is " UNKNOWN_STATE);
    if (size == NULL) return refuse(s, "fmi2SerializedFMUstateSize", "size = NULL");
    size_t payload = 0;
    fmi2Status status = finish(s, inner.fmi2SerializedFMUstateSize(s->inner, h->inner, &payload));
    if (status <= fmi2Warning) *size = payload + STATE_HEADER;
    return status;
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    ENTER(c, fmi2SerializeFMUstate)
    StateHandle *h = find_state(s, state);
    if (h == NULL) return refuse(s, "fmi2SerializeFMUstate", "FMUstate is " UNKNOWN_STATE);
    size_t payload = 0;
    fmi2Status status = finish(s, inner.fmi2SerializedFMUstateSize(s->inner, h->inner, &payload));
    if (status > fmi2Warning) return status;
    if (bytes == NULL || size < payload + STATE_HEADER) {
        char why[160];
        snprintf(why, sizeof why, "buffer %s of %zu bytes; the state needs %zu (fmi2SerializedFMUstateSize)",
                 bytes == NULL ? "NULL" : "too small", size, payload + STATE_HEADER);
        return refuse(s, "fmi2SerializeFMUstate", why);
    }
    status = finish(s, inner.fmi2SerializeFMUstate(s->inner, h->inner, bytes + STATE_HEADER, payload));
    if (status > fmi2Warning) return status;
    unsigned char *out = (unsigned char *)bytes;
    memcpy(out, STATE_TAG, 8);
    put_u64(out + 8, (unsigned long long)payload);
    put_u64(out + 16, fnv1a(out + STATE_HEADER, payload));
    return status;
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                          fmi2FMUstate *state) {
    ENTER(c, fmi2DeSerializeFMUstate)
    const unsigned char *in = (const unsigned char *)bytes;
    char why[200];
    if (state == NULL) return refuse(s, "fmi2DeSerializeFMUstate", "FMUstate = NULL");
    if (in == NULL) return refuse(s, "fmi2DeSerializeFMUstate", "serializedState = NULL");
    if (size < STATE_HEADER || memcmp(in, STATE_TAG, 8) != 0) {
        snprintf(why, sizeof why, "%zu bytes that are not a serialized state of a robopid FMU (no RPIDSTA1 header)",
                 size);
        return refuse(s, "fmi2DeSerializeFMUstate", why);
    }
    unsigned long long payload = get_u64(in + 8);
    if (payload != (unsigned long long)(size - STATE_HEADER)) {
        snprintf(why, sizeof why, "size %zu, but the state's header says %llu bytes + %d of header", size, payload,
                 STATE_HEADER);
        return refuse(s, "fmi2DeSerializeFMUstate", why);
    }
    if (fnv1a(in + STATE_HEADER, (size_t)payload) != get_u64(in + 16))
        return refuse(s, "fmi2DeSerializeFMUstate", "the serialized state is corrupted (checksum mismatch)");
    fmi2FMUstate fresh = NULL;
    fmi2Status status = finish(s, inner.fmi2DeSerializeFMUstate(s->inner, bytes + STATE_HEADER, (size_t)payload,
                                                                &fresh));
    if (status > fmi2Warning || fresh == NULL) return status > fmi2Warning ? status : fmi2Error;
    StateHandle *h = new_state(s, fresh);
    if (h == NULL) {
        inner.fmi2FreeFMUstate(s->inner, &fresh);
        return refuse(s, "fmi2DeSerializeFMUstate", "out of memory");
    }
    *state = h;
    return status;
}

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
