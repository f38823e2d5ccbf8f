/*
 * Runs an SSP archive in libcosim, the Open Simulation Platform's C++ co-simulation engine,
 * from plain C: no Python in the process. For the tests.
 *
 *   cosim_ssp_host LIBCOSIMC.so ARCHIVE.ssp OUT_DIR STOP_S
 *
 * Loads libcosimc (the engine's C API, shipped in the libcosimpy wheel), creates the execution
 * from the archive (its fixed-step algorithm from the SSD's OSP annotation), adds a file
 * observer writing one CSV per component into OUT_DIR, simulates to STOP_S, destroys both and
 * returns 0. Any failure prints "error: ..." with libcosim's message and returns 2.
 */
#include <dlfcn.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

typedef struct cosim_execution_s cosim_execution;
typedef struct cosim_observer_s cosim_observer;

int main(int argc, char **argv) {
    if (argc != 5) {
        fprintf(stderr, "usage: %s LIBCOSIMC.so ARCHIVE.ssp OUT_DIR STOP_S\n", argv[0]);
        return 2;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "error: cannot load %s: %s\n", argv[1], dlerror());
        return 2;
    }
    cosim_execution *(*create)(const char *, int, int64_t) = (cosim_execution * (*)(const char *, int, int64_t))
        dlsym(lib, "cosim_ssp_execution_create");
    cosim_observer *(*file_observer)(const char *) = (cosim_observer * (*)(const char *))
        dlsym(lib, "cosim_file_observer_create");
    int (*add_observer)(cosim_execution *, cosim_observer *) = (int (*)(cosim_execution *, cosim_observer *))
        dlsym(lib, "cosim_execution_add_observer");
    int (*simulate_until)(cosim_execution *, int64_t) = (int (*)(cosim_execution *, int64_t))
        dlsym(lib, "cosim_execution_simulate_until");
    int (*destroy)(cosim_execution *) = (int (*)(cosim_execution *))dlsym(lib, "cosim_execution_destroy");
    int (*destroy_observer)(cosim_observer *) = (int (*)(cosim_observer *))dlsym(lib, "cosim_observer_destroy");
    const char *(*last_error)(void) = (const char *(*)(void))dlsym(lib, "cosim_last_error_message");
    int (*log_level)(int) = (int (*)(int))dlsym(lib, "cosim_log_set_output_level");
    if (!create || !file_observer || !add_observer || !simulate_until || !destroy || !destroy_observer ||
        !last_error) {
        fprintf(stderr, "error: %s lacks a libcosimc function this host uses\n", argv[1]);
        return 2;
    }
    if (log_level) log_level(3); /* warnings and errors */
    cosim_execution *execution = create(argv[2], 0, 0);
    if (execution == NULL) {
        fprintf(stderr, "error: cannot create the execution from %s: %s\n", argv[2], last_error());
        return 2;
    }
    cosim_observer *observer = file_observer(argv[3]);
    if (observer == NULL || add_observer(execution, observer) == -1) {
        fprintf(stderr, "error: cannot add a file observer: %s\n", last_error());
        return 2;
    }
    int64_t stop_ns = (int64_t)(atof(argv[4]) * 1e9 + 0.5);
    if (simulate_until(execution, stop_ns) == -1) { /* -1: failure (0 or 1 otherwise) */
        fprintf(stderr, "error: simulation failed: %s\n", last_error());
        return 2;
    }
    destroy(execution);
    destroy_observer(observer);
    printf("done\n");
    return 0;
}
