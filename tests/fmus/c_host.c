/*
 * Minimal FMI 2.0 co-simulation host in C, with no Python linked: proves that an FMU runs
 * outside a Python process (tests/fmus/test_c_host.py compiles and runs it).
 *
 * usage: c_host FMU_DIR MODEL_ID GUID N_STEPS STEP_SIZE [--state] [--thread] [--time]
 *               [--in VR]... [--int VR]... [--bool VR]... VR [VR ...]
 *   FMU_DIR   unzipped FMU; loads FMU_DIR/binaries/linux64/MODEL_ID.so
 *   VR        value references of the Real outputs, read after every step
 *   --state   at step N/2 get + serialise + free the FMU state; after the run deserialise and
 *             set it, redo the second half, and require bit-identical final outputs
 *   --thread  step on a second thread (instantiate/free on the main one), as libcosim/ecos do
 *   --time    after the run, time each hot call alone, N_STEPS calls each, on this thread's
 *             CPU clock (CLOCK_THREAD_CPUTIME_ID, read once per loop): fmi2DoStep,
 *             fmi2GetReal (the outputs), fmi2SetReal (the --in inputs, to the values read),
 *             fmi2Get/SetInteger (--int), fmi2Get/SetBoolean (--bool; set to the values read),
 *             and "cycle" = SetReal + DoStep + GetReal, as a master steps; prints one line
 *             "c_host_time: CALL=ns ..." (nanoseconds per call)
 * Checks every fmi2Status == fmi2OK and every output finite; prints one summary line.
 * Exit codes: 0 ok, 1 usage/load error, 2 a call did not return fmi2OK, 3 non-finite output,
 * 4 state restore not exact.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef void* Comp;
typedef struct {
    void (*logger)(void*, const char*, int, const char*, const char*, ...);
    void* (*allocate)(size_t, size_t);
    void (*free)(void*);
    void (*step_finished)(void*, int);
    void* env;
} Callbacks;

static Comp (*Instantiate)(const char*, int, const char*, const char*, const Callbacks*, int, int);
static void (*FreeInstance)(Comp);
static int (*SetupExperiment)(Comp, int, double, double, int, double);
static int (*EnterInit)(Comp), (*ExitInit)(Comp), (*Terminate)(Comp);
static int (*DoStep)(Comp, double, double, int);
static int (*GetReal)(Comp, const unsigned*, size_t, double*);
static int (*SetReal)(Comp, const unsigned*, size_t, const double*);
static int (*GetInteger)(Comp, const unsigned*, size_t, int*);
static int (*SetInteger)(Comp, const unsigned*, size_t, const int*);
static int (*GetBoolean)(Comp, const unsigned*, size_t, int*);
static int (*SetBoolean)(Comp, const unsigned*, size_t, const int*);
static int (*GetState)(Comp, void**), (*SetState)(Comp, void*), (*FreeState)(Comp, void**);
static int (*StateSize)(Comp, void*, size_t*), (*Serialize)(Comp, void*, char*, size_t);
static int (*Deserialize)(Comp, const char*, size_t, void**);

static Comp comp;
static unsigned vr[256];
static double y[256];
static size_t n_vr;
static unsigned in_vr[256], int_vr[256], bool_vr[256];
static size_t n_in, n_int, n_bool;
static long n_steps;
static double h, t_step_s, t_get_s;

static void logger(void* env, const char* name, int status, const char* cat, const char* fmt, ...) {
    (void)env;
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "[%s %d %s] ", name, status, cat);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

#define CHECK(call)                                                               \
    do {                                                                          \
        int status_ = (call);                                                     \
        if (status_ != 0) {                                                       \
            fprintf(stderr, "c_host: %s returned status %d\n", #call, status_);   \
            exit(2);                                                              \
        }                                                                         \
    } while (0)

/* Steps k0..k1-1; every step reads all outputs and checks they are finite. */
static void run(long k0, long k1) {
    for (long k = k0; k < k1; ++k) {
        double t0 = now();
        CHECK(DoStep(comp, k * h, h, 1));
        double t1 = now();
        CHECK(GetReal(comp, vr, n_vr, y));
        t_step_s += t1 - t0;
        t_get_s += now() - t1;
        for (size_t i = 0; i < n_vr; ++i)
            if (!isfinite(y[i])) {
                fprintf(stderr, "c_host: output vr %u = %g at t = %g\n", vr[i], y[i], (k + 1) * h);
                exit(3);
            }
    }
}

static double thread_cpu(void) {
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* n calls of `call`, timed on this thread's CPU clock: " label=ns" on stdout */
#define TIME_LOOP(label, call)                                                       \
    do {                                                                             \
        double start_ = thread_cpu();                                                \
        for (long k = 0; k < n; ++k) CHECK(call);                                    \
        printf(" " label "=%.1f", 1e9 * (thread_cpu() - start_) / n);                \
    } while (0)

/* --time: each hot call alone, n_steps times, from step k0 on; ns per call on stdout. */
static void time_calls(long k0) {
    static double u[256];
    static int ints[256], bools[256];
    long n = n_steps > 0 ? n_steps : 1;
    if (n_in) CHECK(GetReal(comp, in_vr, n_in, u));
    if (n_int) CHECK(GetInteger(comp, int_vr, n_int, ints));
    if (n_bool) CHECK(GetBoolean(comp, bool_vr, n_bool, bools));
    printf("c_host_time:");
    double t0 = thread_cpu();
    for (long k = k0; k < k0 + n; ++k) CHECK(DoStep(comp, k * h, h, 1));
    printf(" DoStep=%.1f", 1e9 * (thread_cpu() - t0) / n);
    k0 += n;
    TIME_LOOP("GetReal", GetReal(comp, vr, n_vr, y));
    if (n_in) TIME_LOOP("SetReal", SetReal(comp, in_vr, n_in, u));
    if (n_int) {
        TIME_LOOP("GetInteger", GetInteger(comp, int_vr, n_int, ints));
        TIME_LOOP("SetInteger", SetInteger(comp, int_vr, n_int, ints));
    }
    if (n_bool) {
        TIME_LOOP("GetBoolean", GetBoolean(comp, bool_vr, n_bool, bools));
        TIME_LOOP("SetBoolean", SetBoolean(comp, bool_vr, n_bool, bools));
    }
    t0 = thread_cpu();
    for (long k = k0; k < k0 + n; ++k) {
        if (n_in) CHECK(SetReal(comp, in_vr, n_in, u));
        CHECK(DoStep(comp, k * h, h, 1));
        CHECK(GetReal(comp, vr, n_vr, y));
    }
    printf(" cycle=%.1f\n", 1e9 * (thread_cpu() - t0) / n);
}

static int with_state, with_time;
static const char* state_result = "skipped";
static size_t state_bytes;

/* The stepping phase; with --state: checkpoint at N/2, finish, restore, redo the second half. */
static void* simulate(void* unused) {
    (void)unused;
    if (!with_state) {
        run(0, n_steps);
        if (with_time) time_calls(n_steps);
        return NULL;
    }
    void* state = NULL;
    long half = n_steps / 2;
    run(0, half);
    CHECK(GetState(comp, &state));
    CHECK(StateSize(comp, state, &state_bytes));
    char* bytes = malloc(state_bytes ? state_bytes : 1);
    CHECK(Serialize(comp, state, bytes, state_bytes));
    CHECK(FreeState(comp, &state));
    run(half, n_steps);
    double first[256];
    memcpy(first, y, sizeof y);
    CHECK(Deserialize(comp, bytes, state_bytes, &state));
    CHECK(SetState(comp, state));
    CHECK(FreeState(comp, &state));
    free(bytes);
    run(half, n_steps);
    state_result = memcmp(first, y, n_vr * sizeof(double)) == 0 ? "exact" : "DIFFERENT";
    return NULL;
}

static void* load(void* handle, const char* name) {
    void* f = dlsym(handle, name);
    if (f == NULL) fprintf(stderr, "c_host: missing %s\n", name), exit(1);
    return f;
}

int main(int argc, char** argv) {
    if (argc < 6) return fprintf(stderr, "usage: see the comment in c_host.c\n"), 1;
    const char *dir = argv[1], *id = argv[2], *guid = argv[3];
    n_steps = atol(argv[4]);
    h = atof(argv[5]);
    int with_thread = 0;
    for (int i = 6; i < argc && n_vr < 256; ++i) {
        if (strcmp(argv[i], "--state") == 0) with_state = 1;
        else if (strcmp(argv[i], "--thread") == 0) with_thread = 1;
        else if (strcmp(argv[i], "--time") == 0) with_time = 1;
        else if (strcmp(argv[i], "--in") == 0 && i + 1 < argc && n_in < 256)
            in_vr[n_in++] = (unsigned)strtoul(argv[++i], NULL, 10);
        else if (strcmp(argv[i], "--int") == 0 && i + 1 < argc && n_int < 256)
            int_vr[n_int++] = (unsigned)strtoul(argv[++i], NULL, 10);
        else if (strcmp(argv[i], "--bool") == 0 && i + 1 < argc && n_bool < 256)
            bool_vr[n_bool++] = (unsigned)strtoul(argv[++i], NULL, 10);
        else vr[n_vr++] = (unsigned)strtoul(argv[i], NULL, 10);
    }
    char path[4096], uri[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    void* lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) return fprintf(stderr, "c_host: %s\n", dlerror()), 1;
    *(void**)&Instantiate = load(lib, "fmi2Instantiate");
    *(void**)&FreeInstance = load(lib, "fmi2FreeInstance");
    *(void**)&SetupExperiment = load(lib, "fmi2SetupExperiment");
    *(void**)&EnterInit = load(lib, "fmi2EnterInitializationMode");
    *(void**)&ExitInit = load(lib, "fmi2ExitInitializationMode");
    *(void**)&Terminate = load(lib, "fmi2Terminate");
    *(void**)&DoStep = load(lib, "fmi2DoStep");
    *(void**)&GetReal = load(lib, "fmi2GetReal");
    *(void**)&SetReal = load(lib, "fmi2SetReal");
    *(void**)&GetInteger = load(lib, "fmi2GetInteger");
    *(void**)&SetInteger = load(lib, "fmi2SetInteger");
    *(void**)&GetBoolean = load(lib, "fmi2GetBoolean");
    *(void**)&SetBoolean = load(lib, "fmi2SetBoolean");
    *(void**)&GetState = load(lib, "fmi2GetFMUstate");
    *(void**)&SetState = load(lib, "fmi2SetFMUstate");
    *(void**)&FreeState = load(lib, "fmi2FreeFMUstate");
    *(void**)&StateSize = load(lib, "fmi2SerializedFMUstateSize");
    *(void**)&Serialize = load(lib, "fmi2SerializeFMUstate");
    *(void**)&Deserialize = load(lib, "fmi2DeSerializeFMUstate");

    Callbacks callbacks = {logger, calloc, free, NULL, NULL};
    comp = Instantiate("c_host", 1 /* fmi2CoSimulation */, guid, uri, &callbacks, 0, 0);
    if (comp == NULL) return fprintf(stderr, "c_host: fmi2Instantiate returned NULL\n"), 1;
    CHECK(SetupExperiment(comp, 0, 0.0, 0.0, 0, 0.0));
    CHECK(EnterInit(comp));
    CHECK(ExitInit(comp));

    if (with_thread) {
        pthread_t worker;
        if (pthread_create(&worker, NULL, simulate, NULL) != 0) return 1;
        pthread_join(worker, NULL);
    } else {
        simulate(NULL);
    }
    CHECK(Terminate(comp));
    FreeInstance(comp);
    long calls = n_steps + (with_state ? n_steps - n_steps / 2 : 0);
    printf("c_host: %s steps=%ld outputs=%zu status=OK state=%s state_bytes=%zu "
           "us_per_step=%.3f us_per_getreal=%.3f final=", id, n_steps, n_vr, state_result,
           state_bytes, 1e6 * t_step_s / calls, 1e6 * t_get_s / calls);
    for (size_t i = 0; i < n_vr; ++i) printf("%s%.17g", i ? "," : "", y[i]);
    printf("\n");
    return strcmp(state_result, "DIFFERENT") == 0 ? 4 : 0;
}
