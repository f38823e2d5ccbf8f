/*
 * A small FMI 2.0 Co-Simulation host in plain C, for the tests: no Python in the process.
 *
 * It reads a plan from the file named by its one argument (or stdin with "-"), one command a
 * line ('#' starts a comment), and runs it. Names are the plan's own labels for FMU instances.
 *
 *   load     NAME DIR MODEL_IDENTIFIER GUID   dlopen DIR/binaries/linux64/MODEL_IDENTIFIER.so
 *                                              (DIR: an extracted FMU)
 *   instantiate NAME [log]                     fmi2Instantiate, logging off (on with "log"); prints
 *                                              "instantiated NAME SECONDS" (wall time of the call)
 *   setreal  NAME VR VALUE                     fmi2SetReal
 *   setup    NAME START_S STOP_S               fmi2SetupExperiment + fmi2EnterInitializationMode
 *   connect  SRC VR DST VR                     one connection, used in the order given
 *   propagate                                  for each connection in order: get, then set (what
 *                                              a master does in initialization mode)
 *   start    NAME                              fmi2ExitInitializationMode
 *   record   NAME VR                           one column of the rows "run" prints
 *   run      STEP_S N                          N macro steps: for each connection, get then set
 *                                              (Jacobi: every connection is served from the
 *                                              outputs at t before any FMU steps), then doStep of
 *                                              every instance in load order; prints "row T V..."
 *                                              at t = start and after every step
 *   free     NAME                              fmi2Terminate (if initialized), fmi2FreeInstance;
 *                                              clears connections and records that use NAME
 *   unload   NAME                              dlclose
 *   exit     CODE                              exit(CODE) at once, without freeing anything
 *
 * A failing FMI call prints "error: ..." to stderr and ends the host with status 2; the
 * FMUs' log messages go to stderr as "log NAME STATUS CATEGORY: MESSAGE".
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef int fmi2Status;
typedef void (*fmi2CallbackLogger)(void *, const char *, fmi2Status, const char *, const char *, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

typedef struct {
    char name[4096];
    char dir[4096];
    char guid[4096];
    char identifier[4096];
    void *library;
    fmi2Component component;
    int initialized;
    double time_s;
    fmi2Component (*instantiate)(const char *, int, const char *, const char *, const fmi2CallbackFunctions *,
                                 int, int);
    void (*free_instance)(fmi2Component);
    fmi2Status (*setup)(fmi2Component, int, double, double, int, double);
    fmi2Status (*enter)(fmi2Component);
    fmi2Status (*exit_init)(fmi2Component);
    fmi2Status (*terminate)(fmi2Component);
    fmi2Status (*get_real)(fmi2Component, const fmi2ValueReference *, size_t, double *);
    fmi2Status (*set_real)(fmi2Component, const fmi2ValueReference *, size_t, const double *);
    fmi2Status (*do_step)(fmi2Component, double, double, int);
} Fmu;

typedef struct { int src; fmi2ValueReference src_vr; int dst; fmi2ValueReference dst_vr; } Connection;
typedef struct { int fmu; fmi2ValueReference vr; } Column;

#define MAX_FMUS 16
#define MAX_LINKS 256
static Fmu fmus[MAX_FMUS];
static int n_fmus;
static Connection links[MAX_LINKS];
static int n_links;
static Column columns[MAX_LINKS];
static int n_columns;
static int plan_line;

static const char *status_name(fmi2Status s) {
    static const char *names[] = {"OK", "Warning", "Discard", "Error", "Fatal", "Pending"};
    return (s >= 0 && s <= 5) ? names[s] : "?";
}

static void die(const char *format, ...) {
    va_list args;
    va_start(args, format);
    fprintf(stderr, "error: plan line %d: ", plan_line);
    vfprintf(stderr, format, args);
    fputc('\n', stderr);
    va_end(args);
    exit(2);
}

static void logger(void *env, const char *instance, fmi2Status status, const char *category, const char *message,
                   ...) {
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "log %s %s %s: ", instance ? instance : "?", status_name(status), category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static double now_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int find(const char *name) {
    for (int i = 0; i < n_fmus; ++i)
        if (strcmp(fmus[i].name, name) == 0) return i;
    die("no FMU named %s (load it first)", name);
    return -1;
}

static void check(Fmu *f, const char *what, fmi2Status status) {
    if (status > 1) die("%s of %s returned fmi2%s", what, f->name, status_name(status));
}

static void *symbol(Fmu *f, const char *name) {
    void *p = dlsym(f->library, name);
    if (p == NULL) die("%s does not export %s", f->identifier, name);
    return p;
}

static void load(const char *name, const char *dir, const char *identifier, const char *guid) {
    int i;
    for (i = 0; i < n_fmus; ++i)
        if (strcmp(fmus[i].name, name) == 0) break;
    if (i == n_fmus) {
        if (n_fmus == MAX_FMUS) die("too many FMUs");
        ++n_fmus;
    }
    Fmu *f = &fmus[i];
    if (f->library != NULL) die("%s is loaded already", name);
    memset(f, 0, sizeof *f);
    snprintf(f->name, sizeof f->name, "%s", name);
    snprintf(f->dir, sizeof f->dir, "%s", dir);
    snprintf(f->identifier, sizeof f->identifier, "%s", identifier);
    snprintf(f->guid, sizeof f->guid, "%s", guid);
    char path[8300];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, identifier);
    f->library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (f->library == NULL) die("cannot load %s: %s", path, dlerror());
    *(void **)&f->instantiate = symbol(f, "fmi2Instantiate");
    *(void **)&f->free_instance = symbol(f, "fmi2FreeInstance");
    *(void **)&f->setup = symbol(f, "fmi2SetupExperiment");
    *(void **)&f->enter = symbol(f, "fmi2EnterInitializationMode");
    *(void **)&f->exit_init = symbol(f, "fmi2ExitInitializationMode");
    *(void **)&f->terminate = symbol(f, "fmi2Terminate");
    *(void **)&f->get_real = symbol(f, "fmi2GetReal");
    *(void **)&f->set_real = symbol(f, "fmi2SetReal");
    *(void **)&f->do_step = symbol(f, "fmi2DoStep");
}

static void instantiate(Fmu *f, int logging_on) {
    if (f->library == NULL) die("%s is not loaded", f->name);
    if (f->component != NULL) die("%s is instantiated already", f->name);
    char uri[4200];  /* dir is at most 4095 characters */
    snprintf(uri, sizeof uri, "file://%s/resources", f->dir);
    double start = now_s();
    f->component = f->instantiate(f->name, 1 /* fmi2CoSimulation */, f->guid, uri, &callbacks, 0, logging_on);
    double elapsed = now_s() - start;
    if (f->component == NULL) die("fmi2Instantiate of %s returned NULL", f->name);
    printf("instantiated %s %.6f\n", f->name, elapsed);
    f->initialized = 0;
}

static void forget(int index) {
    int k = 0;
    for (int i = 0; i < n_links; ++i)
        if (links[i].src != index && links[i].dst != index) links[k++] = links[i];
    n_links = k;
    k = 0;
    for (int i = 0; i < n_columns; ++i)
        if (columns[i].fmu != index) columns[k++] = columns[i];
    n_columns = k;
}

static void print_row(double t) {
    printf("row %.17g", t);
    for (int i = 0; i < n_columns; ++i) {
        Fmu *f = &fmus[columns[i].fmu];
        double value;
        check(f, "fmi2GetReal", f->get_real(f->component, &columns[i].vr, 1, &value));
        printf(" %.17g", value);
    }
    printf("\n");
}

static void propagate(void) {
    for (int i = 0; i < n_links; ++i) {
        Fmu *src = &fmus[links[i].src], *dst = &fmus[links[i].dst];
        double value;
        check(src, "fmi2GetReal", src->get_real(src->component, &links[i].src_vr, 1, &value));
        check(dst, "fmi2SetReal", dst->set_real(dst->component, &links[i].dst_vr, 1, &value));
    }
}

static void run(double step_s, long n) {
    double values[MAX_LINKS];
    double t = 0.0;
    for (int i = 0; i < n_fmus; ++i)
        if (fmus[i].component && fmus[i].initialized) t = fmus[i].time_s;
    propagate(); /* inputs at the start time */
    print_row(t);
    for (long k = 0; k < n; ++k) {
        for (int i = 0; i < n_fmus; ++i) {
            Fmu *f = &fmus[i];
            if (f->component == NULL || !f->initialized) continue;
            check(f, "fmi2DoStep", f->do_step(f->component, f->time_s, step_s, 1));
            f->time_s = t + (double)(k + 1) * step_s;
        }
        for (int i = 0; i < n_links; ++i) {
            Fmu *src = &fmus[links[i].src];
            check(src, "fmi2GetReal", src->get_real(src->component, &links[i].src_vr, 1, &values[i]));
        }
        for (int i = 0; i < n_links; ++i) {
            Fmu *dst = &fmus[links[i].dst];
            check(dst, "fmi2SetReal", dst->set_real(dst->component, &links[i].dst_vr, 1, &values[i]));
        }
        print_row(t + (double)(k + 1) * step_s);
    }
    fflush(stdout);
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s PLAN_FILE|-\n", argv[0]);
        return 2;
    }
    FILE *plan = strcmp(argv[1], "-") == 0 ? stdin : fopen(argv[1], "r");
    if (plan == NULL) {
        fprintf(stderr, "error: cannot open plan %s\n", argv[1]);
        return 2;
    }
    char line[16384];
    while (fgets(line, sizeof line, plan)) {
        ++plan_line;
        char *hash = strchr(line, '#');
        if (hash) *hash = '\0';
        char a[5][4096];
        int n = sscanf(line, "%4095s %4095s %4095s %4095s %4095s", a[0], a[1], a[2], a[3], a[4]);
        if (n <= 0) continue;
        const char *command = a[0];
        if (strcmp(command, "load") == 0 && n == 5) {
            load(a[1], a[2], a[3], a[4]);
        } else if (strcmp(command, "instantiate") == 0 && (n == 2 || (n == 3 && strcmp(a[2], "log") == 0))) {
            instantiate(&fmus[find(a[1])], n == 3);
        } else if (strcmp(command, "setreal") == 0 && n == 4) {
            Fmu *f = &fmus[find(a[1])];
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(a[2], NULL, 10);
            double value = strtod(a[3], NULL);
            check(f, "fmi2SetReal", f->set_real(f->component, &vr, 1, &value));
        } else if (strcmp(command, "setup") == 0 && n == 4) {
            Fmu *f = &fmus[find(a[1])];
            double start = strtod(a[2], NULL), stop = strtod(a[3], NULL);
            check(f, "fmi2SetupExperiment", f->setup(f->component, 0, 0.0, start, 1, stop));
            check(f, "fmi2EnterInitializationMode", f->enter(f->component));
            f->time_s = start;
        } else if (strcmp(command, "propagate") == 0 && n == 1) {
            propagate();
        } else if (strcmp(command, "start") == 0 && n == 2) {
            Fmu *f = &fmus[find(a[1])];
            check(f, "fmi2ExitInitializationMode", f->exit_init(f->component));
            f->initialized = 1;
        } else if (strcmp(command, "connect") == 0 && n == 5) {
            if (n_links == MAX_LINKS) die("too many connections");
            links[n_links].src = find(a[1]);
            links[n_links].src_vr = (fmi2ValueReference)strtoul(a[2], NULL, 10);
            links[n_links].dst = find(a[3]);
            links[n_links].dst_vr = (fmi2ValueReference)strtoul(a[4], NULL, 10);
            ++n_links;
        } else if (strcmp(command, "record") == 0 && n == 3) {
            if (n_columns == MAX_LINKS) die("too many records");
            columns[n_columns].fmu = find(a[1]);
            columns[n_columns].vr = (fmi2ValueReference)strtoul(a[2], NULL, 10);
            ++n_columns;
        } else if (strcmp(command, "run") == 0 && n == 3) {
            run(strtod(a[1], NULL), strtol(a[2], NULL, 10));
        } else if (strcmp(command, "free") == 0 && n == 2) {
            int index = find(a[1]);
            Fmu *f = &fmus[index];
            if (f->component == NULL) die("%s is not instantiated", f->name);
            if (f->initialized) check(f, "fmi2Terminate", f->terminate(f->component));
            f->free_instance(f->component);
            f->component = NULL;
            f->initialized = 0;
            forget(index);
        } else if (strcmp(command, "unload") == 0 && n == 2) {
            Fmu *f = &fmus[find(a[1])];
            if (f->component != NULL) die("%s is still instantiated", f->name);
            if (f->library) dlclose(f->library);
            f->library = NULL;
        } else if (strcmp(command, "exit") == 0 && n == 2) {
            fflush(stdout);
            exit(atoi(a[1]));
        } else {
            die("cannot read command: %s", line);
        }
    }
    if (plan != stdin) fclose(plan);
    printf("done\n");
    return 0;
}
