/*
 * gyrostab FMU shim: makes a pythonfmu 0.7.0 FMU loadable by hosts that do not embed Python
 * (C/C++ masters such as the ecos CLI, libcosim's cosim-cli, the FMI compliance checker).
 *
 * Installed as binaries/linux64/<id>.so by fmus/shim/build.py; pythonfmu's own binary is renamed
 * to binaries/linux64/<id>_pythonfmu.so (SHIM_TARGET_NAME). On the first fmi2Instantiate the shim
 *
 *   1. makes the Python C API global: if dlsym(RTLD_DEFAULT, "Py_IsInitialized") is NULL it
 *      dlopen()s libpython RTLD_NOW|RTLD_GLOBAL, from $GYROSTAB_LIBPYTHON, then the build-time
 *      path SHIM_LIBPYTHON_PATH, then the soname SHIM_LIBPYTHON_SONAME. (pythonfmu's binary
 *      leaves every Py* symbol undefined and does not list libpython as NEEDED; `patchelf
 *      --add-needed` is not enough because C extension modules imported later, e.g. numpy, look
 *      the API up in the global scope.)
 *   2. initialises the interpreter if nobody has (PyConfig API; program name = the build
 *      environment's python, $GYROSTAB_PYTHON overrides it, so that venv's site-packages
 *      resolve; Python's signal handlers are NOT installed), then releases the GIL. In a Python
 *      host (fmpy in CPython) the API is already global and initialised and nothing is done.
 *   3. dlopen()s the renamed pythonfmu binary found next to itself (dladdr) and resolves every
 *      fmi2* function of the FMI 2.0 co-simulation API once; each exported fmi2* here forwards
 *      to it, except the calls the shim serves itself (steps 9 and 10).
 *   4. keeps ONE persistent Python thread state per host thread. pythonfmu wraps every call in
 *      PyGILState_Ensure/Release; on a thread Python does not know, that creates and destroys a
 *      PyThreadState each call. On such a thread's first call the shim does PyGILState_Ensure()
 *      + PyEval_SaveThread() and keeps the state until the thread ends (pthread key destructor),
 *      so pythonfmu's own Ensure/Release only take and drop the GIL. $GYROSTAB_SHIM_PERSISTENT=0
 *      turns this off (used by bench/bench_shim.py to measure the difference).
 *   5. avoids pythonfmu's exit-time use-after-free (PythonFMU pythonfmu-export/src/pythonfmu/
 *      PySlaveInstance.cpp, 0.7.0): the interpreter owner is a namespace-scope
 *      `std::shared_ptr<PyState> pyState`, whose destructor is registered with __cxa_atexit when
 *      the library is loaded, and `__attribute__((destructor)) onLibraryUnload()` runs
 *      `pyState = nullptr` from _dl_fini, i.e. AFTER exit() has already destroyed the
 *      shared_ptr: the stale control block is released a second time (double free / crash at
 *      exit). The shim pins itself and the pythonfmu binary (RTLD_NODELETE) and registers an
 *      atexit handler after loading pythonfmu, so it runs before pythonfmu's static destructors;
 *      it calls pythonfmu's exported finalizePythonInterpreter() to empty the shared_ptr while it
 *      is alive, after which the later destructor and onLibraryUnload() see an empty pointer.
 *      If the shim itself initialised Python it then finalises it (only on the thread that
 *      initialised it; otherwise the interpreter is left to the OS).
 *   6. turns errors that the Python slave LOGS with status >= fmi2Error into that return status
 *      (pythonfmu itself can only return fmi2OK, fmi2Discard or fmi2Fatal); see ShimInstance.
 *   7. compensates pythonfmu's over-release of the slave module's __dict__ (findClass() in
 *      PySlaveInstance.cpp does Py_DECREF on the BORROWED PyModule_GetDict result, once per
 *      fmi2Instantiate) with one never-released reference (compensate_module_dict). Without
 *      this a slave module whose class defines no functions (gyrostab's Wave.py ...
 *      Controller.py) loses its __dict__ at the first instantiation, and the next FMU to touch
 *      the module (e.g. scanning sys.modules) crashes: the ecos CLI segfaulted on
 *      GyroStabilizer.ssp this way, with or without LD_PRELOAD.
 *   8. enforces the FMI 2.0 co-simulation state machine (FMI 2.0 section 4.2.4, the table of
 *      the functions allowed in each state), which pythonfmu does not: a call the current
 *      state forbids, fmi2EnterInitializationMode before fmi2SetupExperiment, and fmi2DoStep
 *      with a negative or non-finite communicationStepSize or currentCommunicationPoint
 *      return fmi2Error with a log message naming the call and the state, without reaching
 *      pythonfmu; the instance is then in the state "error" (see ShimState).
 *   9. serves the hot co-simulation calls (fmi2DoStep, fmi2Get/SetReal/Integer/Boolean) of a
 *      slave that registered itself (the gyrostab adapter) through its bound methods, one
 *      entry into Python per step; see "step 9" below.
 *  10. hands out its own FMU state handles and checks every state pointer against the live
 *      ones of the instance before anything is dereferenced; see "step 10" below.
 *
 * Environment: GYROSTAB_LIBPYTHON, GYROSTAB_PYTHON (see above), GYROSTAB_SHIM_PERSISTENT=0,
 * GYROSTAB_SHIM_SERVE=0 (forward every call, step 9), GYROSTAB_SHIM_DEBUG=1 (one line per
 * decision on stderr).
 *
 * Build (fmus/shim/build.py does this): cc -shared -fPIC -O2 -fvisibility=hidden
 *   -I<python include> -DSHIM_TARGET_NAME='"<id>_pythonfmu.so"' ... shim.c -ldl -lpthread
 * Python.h is used for types only; every Py* function is reached through dlsym, so the shim
 * has no undefined Py* symbols and loads with RTLD_NOW in any host.
 */
#define _GNU_SOURCE
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef SHIM_TARGET_NAME
#error "define SHIM_TARGET_NAME, e.g. -DSHIM_TARGET_NAME='\"Ship_pythonfmu.so\"'"
#endif
#ifndef SHIM_LIBPYTHON_PATH
#define SHIM_LIBPYTHON_PATH ""
#endif
#ifndef SHIM_LIBPYTHON_SONAME
#define SHIM_LIBPYTHON_SONAME "libpython3.11.so.1.0"
#endif
#ifndef SHIM_PYTHON_EXECUTABLE
#define SHIM_PYTHON_EXECUTABLE ""
#endif

#define SHIM_EXPORT __attribute__((visibility("default")))

/* ---- FMI 2.0 types (fmi2TypesPlatform.h / fmi2FunctionTypes.h, standard "default" platform) */
typedef void* fmi2Component;
typedef void* fmi2ComponentEnvironment;
typedef void* fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
#define fmi2True 1
#define fmi2False 0
typedef char fmi2Char;
typedef const fmi2Char* fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum {
    fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated
} fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void* (*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void*);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* ---- the fmi2 functions that return fmi2Status: X(name, params, args) ------------------------
 * SHIM_FORWARDED_FUNCTIONS always go to pythonfmu's binary. SHIM_SERVED_FUNCTIONS are served by
 * the shim itself when the Python slave registered (step 9), otherwise forwarded as well. */
#define SHIM_FORWARDED_FUNCTIONS(X)                                                               \
    X(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,               \
                            fmi2Real t0, fmi2Boolean stop_defined, fmi2Real t1),                  \
      (c, tol_defined, tol, t0, stop_defined, t1))                                                \
    X(fmi2EnterInitializationMode, (fmi2Component c), (c))                                        \
    X(fmi2ExitInitializationMode, (fmi2Component c), (c))                                         \
    X(fmi2Terminate, (fmi2Component c), (c))                                                      \
    X(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),  \
      (c, vr, n, v))                                                                              \
    X(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n,                   \
                      const fmi2String v[]), (c, vr, n, v))                                       \
    X(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference unknown[],         \
                                     size_t n_unknown, const fmi2ValueReference known[],          \
                                     size_t n_known, const fmi2Real dv_known[],                   \
                                     fmi2Real dv_unknown[]),                                      \
      (c, unknown, n_unknown, known, n_known, dv_known, dv_unknown))                              \
    X(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,     \
                                    const fmi2Integer order[], const fmi2Real v[]),               \
      (c, vr, n, order, v))                                                                       \
    X(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,    \
                                     const fmi2Integer order[], fmi2Real v[]),                    \
      (c, vr, n, order, v))                                                                       \
    X(fmi2CancelStep, (fmi2Component c), (c))                                                     \
    X(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status* v), (c, k, v))         \
    X(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer* v), (c, k, v)) \
    X(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String* v), (c, k, v))

#define SHIM_SERVED_FUNCTIONS(X)                                                                  \
    X(fmi2Reset, (fmi2Component c), (c))                                                          \
    X(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]),      \
      (c, vr, n, v))                                                                              \
    X(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,                  \
                       fmi2Integer v[]), (c, vr, n, v))                                           \
    X(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,                  \
                       fmi2Boolean v[]), (c, vr, n, v))                                           \
    X(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n,                     \
                    const fmi2Real v[]), (c, vr, n, v))                                           \
    X(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n,                  \
                       const fmi2Integer v[]), (c, vr, n, v))                                     \
    X(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n,                  \
                       const fmi2Boolean v[]), (c, vr, n, v))                                     \
    X(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate* s), (c, s))                                \
    X(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))                                 \
    X(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate* s), (c, s))                               \
    X(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t* size), (c, s, size))  \
    X(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size),    \
      (c, s, bytes, size))                                                                        \
    X(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte bytes[], size_t size,             \
                                fmi2FMUstate* s), (c, bytes, size, s))                            \
    X(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior),            \
      (c, t, h, no_set_prior))                                                                    \
    X(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real* v), (c, k, v))       \
    X(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean* v), (c, k, v))

#define SHIM_STATUS_FUNCTIONS(X) SHIM_FORWARDED_FUNCTIONS(X) SHIM_SERVED_FUNCTIONS(X)

typedef const char* (*fn_fmi2GetTypesPlatform)(void);
typedef const char* (*fn_fmi2GetVersion)(void);
typedef fmi2Component (*fn_fmi2Instantiate)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                            const fmi2CallbackFunctions*, fmi2Boolean,
                                            fmi2Boolean);
typedef void (*fn_fmi2FreeInstance)(fmi2Component);
typedef fmi2Status (*fn_fmi2SetDebugLogging)(fmi2Component, fmi2Boolean, size_t,
                                             const fmi2String[]);
#define SHIM_TYPEDEF(name, params, args) typedef fmi2Status(*fn_##name) params;
SHIM_STATUS_FUNCTIONS(SHIM_TYPEDEF)

/* The resolved pythonfmu functions (NULL where the binary lacks one). */
static struct {
    fn_fmi2GetTypesPlatform fmi2GetTypesPlatform;
    fn_fmi2GetVersion fmi2GetVersion;
    fn_fmi2Instantiate fmi2Instantiate;
    fn_fmi2FreeInstance fmi2FreeInstance;
    fn_fmi2SetDebugLogging fmi2SetDebugLogging;
#define SHIM_MEMBER(name, params, args) fn_##name name;
    SHIM_STATUS_FUNCTIONS(SHIM_MEMBER)
    void (*finalizePythonInterpreter)(void);
} target;

/* ---- the few Python C API functions the shim needs, all through dlsym --------------------- */
static struct {
    __typeof__(Py_IsInitialized)* IsInitialized;
    __typeof__(PyConfig_InitPythonConfig)* ConfigInitPythonConfig;
    __typeof__(PyConfig_SetBytesString)* ConfigSetBytesString;
    __typeof__(PyConfig_Clear)* ConfigClear;
    __typeof__(Py_InitializeFromConfig)* InitializeFromConfig;
    __typeof__(PyStatus_Exception)* StatusException;
    __typeof__(PyEval_SaveThread)* EvalSaveThread;
    __typeof__(PyEval_RestoreThread)* EvalRestoreThread;
    __typeof__(PyGILState_Ensure)* GILStateEnsure;
    __typeof__(PyGILState_GetThisThreadState)* GILStateGetThisThreadState;
    __typeof__(PyThreadState_Clear)* ThreadStateClear;
    __typeof__(PyThreadState_DeleteCurrent)* ThreadStateDeleteCurrent;
    __typeof__(Py_FinalizeEx)* FinalizeEx;
    __typeof__(PyGILState_Release)* GILStateRelease;
    __typeof__(PyDict_New)* DictNew;
    __typeof__(PyDict_SetItemString)* DictSetItemString;
    __typeof__(PyDict_GetItemString)* DictGetItemString;
    __typeof__(Py_IncRef)* IncRef;
    __typeof__(PyUnicode_FromString)* UnicodeFromString;
    __typeof__(PyRun_StringFlags)* RunStringFlags;
    __typeof__(Py_DecRef)* DecRef;
    __typeof__(PyErr_Clear)* ErrClear;
    int (*IsFinalizing)(void); /* Py_IsFinalizing (3.13+) or _Py_IsFinalizing (3.11/3.12) */
    /* the served calls (step 9) */
    __typeof__(PyObject_Vectorcall)* Vectorcall;
    __typeof__(PyObject_GetAttrString)* GetAttrString;
    __typeof__(PyObject_GetAttr)* GetAttr;
    __typeof__(PyObject_IsTrue)* IsTrue;
    __typeof__(PyObject_Str)* Str;
    __typeof__(PyFloat_FromDouble)* FloatFromDouble;
    __typeof__(PyFloat_AsDouble)* FloatAsDouble;
    __typeof__(PyLong_FromUnsignedLong)* LongFromUnsignedLong;
    __typeof__(PyLong_FromLong)* LongFromLong;
    __typeof__(PyLong_AsLong)* LongAsLong;
    __typeof__(PyBool_FromLong)* BoolFromLong;
    __typeof__(PyList_New)* ListNew;
    __typeof__(PyList_SetSlice)* ListSetSlice;
    __typeof__(PyBytes_FromStringAndSize)* BytesFromStringAndSize;
    __typeof__(PyBytes_AsStringAndSize)* BytesAsStringAndSize;
    __typeof__(PyUnicode_AsUTF8)* UnicodeAsUTF8;
    __typeof__(PyUnicode_InternFromString)* UnicodeInternFromString;
    __typeof__(PyDict_GetItem)* DictGetItem;
    __typeof__(PyDict_DelItem)* DictDelItem;
    __typeof__(PySys_GetObject)* SysGetObject;
    __typeof__(PyWeakref_GetObject)* WeakrefGetObject;
    __typeof__(PyThread_get_thread_ident)* ThreadGetIdent;
    __typeof__(PyErr_Fetch)* ErrFetch;
    __typeof__(PyErr_NormalizeException)* ErrNormalizeException;
    __typeof__(PyErr_Occurred)* ErrOccurred;
    __typeof__(PyErr_NoMemory)* ErrNoMemory;
    PyObject* None;                         /* &_Py_NoneStruct */
    PyTypeObject *FloatType, *ListType, *TupleType, *DictType;
} py;

static pthread_once_t init_once = PTHREAD_ONCE_INIT;
static int init_ok = 0;
static char init_error[1024] = "";
static int debug_enabled = 0;
static int persistent_enabled = 1;
static int serve_enabled = 1; /* $GYROSTAB_SHIM_SERVE=0: forward every call (step 9) */
static int we_initialised_python = 0;
static pthread_t initialising_thread;
static PyThreadState* initialising_thread_state = NULL;
static pthread_key_t thread_state_key;
/* 1 once this thread has a Python thread state that outlives one call (or needs none). */
static __thread int thread_ready = 0;

static void debug(const char* fmt, ...) {
    if (!debug_enabled) return;
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "gyrostab-shim[%s]: ", SHIM_TARGET_NAME);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
}

static void fail(const char* fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(init_error, sizeof init_error, fmt, ap);
    va_end(ap);
    fprintf(stderr, "gyrostab-shim[%s]: %s\n", SHIM_TARGET_NAME, init_error);
}

static int env_flag(const char* name, int fallback) {
    const char* value = getenv(name);
    if (value == NULL || value[0] == '\0') return fallback;
    return !(strcmp(value, "0") == 0 || strcmp(value, "false") == 0 || strcmp(value, "no") == 0);
}

/* Step 1: make the Python C API global; returns 0 on failure. */
static int load_libpython(void) {
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL) {
        debug("Python C API already global (Python host or preloaded libpython)");
        return 1;
    }
    const char* candidates[3] = {getenv("GYROSTAB_LIBPYTHON"), SHIM_LIBPYTHON_PATH,
                                 SHIM_LIBPYTHON_SONAME};
    for (int i = 0; i < 3; ++i) {
        if (candidates[i] == NULL || candidates[i][0] == '\0') continue;
        if (dlopen(candidates[i], RTLD_NOW | RTLD_GLOBAL | RTLD_NODELETE) != NULL) {
            debug("loaded %s RTLD_GLOBAL", candidates[i]);
            return 1;
        }
        debug("cannot load %s: %s", candidates[i], dlerror());
    }
    fail("cannot load libpython (tried $GYROSTAB_LIBPYTHON, '%s', '%s'); set GYROSTAB_LIBPYTHON "
         "to the shared library of the Python the FMUs were built with",
         SHIM_LIBPYTHON_PATH, SHIM_LIBPYTHON_SONAME);
    return 0;
}

static int resolve_python_api(void) {
#define PY_SYM(member, symbol)                                          \
    do {                                                                \
        *(void**)(&py.member) = dlsym(RTLD_DEFAULT, symbol);            \
        if (py.member == NULL) {                                        \
            fail("libpython lacks %s", symbol);                        \
            return 0;                                                   \
        }                                                               \
    } while (0)
    PY_SYM(IsInitialized, "Py_IsInitialized");
    PY_SYM(ConfigInitPythonConfig, "PyConfig_InitPythonConfig");
    PY_SYM(ConfigSetBytesString, "PyConfig_SetBytesString");
    PY_SYM(ConfigClear, "PyConfig_Clear");
    PY_SYM(InitializeFromConfig, "Py_InitializeFromConfig");
    PY_SYM(StatusException, "PyStatus_Exception");
    PY_SYM(EvalSaveThread, "PyEval_SaveThread");
    PY_SYM(EvalRestoreThread, "PyEval_RestoreThread");
    PY_SYM(GILStateEnsure, "PyGILState_Ensure");
    PY_SYM(GILStateGetThisThreadState, "PyGILState_GetThisThreadState");
    PY_SYM(ThreadStateClear, "PyThreadState_Clear");
    PY_SYM(ThreadStateDeleteCurrent, "PyThreadState_DeleteCurrent");
    PY_SYM(FinalizeEx, "Py_FinalizeEx");
    PY_SYM(GILStateRelease, "PyGILState_Release");
    PY_SYM(DictNew, "PyDict_New");
    PY_SYM(DictSetItemString, "PyDict_SetItemString");
    PY_SYM(DictGetItemString, "PyDict_GetItemString");
    PY_SYM(IncRef, "Py_IncRef");
    PY_SYM(UnicodeFromString, "PyUnicode_FromString");
    PY_SYM(RunStringFlags, "PyRun_StringFlags");
    PY_SYM(DecRef, "Py_DecRef");
    PY_SYM(ErrClear, "PyErr_Clear");
    PY_SYM(Vectorcall, "PyObject_Vectorcall");
    PY_SYM(GetAttrString, "PyObject_GetAttrString");
    PY_SYM(GetAttr, "PyObject_GetAttr");
    PY_SYM(IsTrue, "PyObject_IsTrue");
    PY_SYM(Str, "PyObject_Str");
    PY_SYM(FloatFromDouble, "PyFloat_FromDouble");
    PY_SYM(FloatAsDouble, "PyFloat_AsDouble");
    PY_SYM(LongFromUnsignedLong, "PyLong_FromUnsignedLong");
    PY_SYM(LongFromLong, "PyLong_FromLong");
    PY_SYM(LongAsLong, "PyLong_AsLong");
    PY_SYM(BoolFromLong, "PyBool_FromLong");
    PY_SYM(ListNew, "PyList_New");
    PY_SYM(ListSetSlice, "PyList_SetSlice");
    PY_SYM(BytesFromStringAndSize, "PyBytes_FromStringAndSize");
    PY_SYM(BytesAsStringAndSize, "PyBytes_AsStringAndSize");
    PY_SYM(UnicodeAsUTF8, "PyUnicode_AsUTF8");
    PY_SYM(UnicodeInternFromString, "PyUnicode_InternFromString");
    PY_SYM(DictGetItem, "PyDict_GetItem");
    PY_SYM(DictDelItem, "PyDict_DelItem");
    PY_SYM(SysGetObject, "PySys_GetObject");
    PY_SYM(WeakrefGetObject, "PyWeakref_GetObject");
    PY_SYM(ThreadGetIdent, "PyThread_get_thread_ident");
    PY_SYM(ErrFetch, "PyErr_Fetch");
    PY_SYM(ErrNormalizeException, "PyErr_NormalizeException");
    PY_SYM(ErrOccurred, "PyErr_Occurred");
    PY_SYM(ErrNoMemory, "PyErr_NoMemory");
    PY_SYM(None, "_Py_NoneStruct");
    PY_SYM(FloatType, "PyFloat_Type");
    PY_SYM(ListType, "PyList_Type");
    PY_SYM(TupleType, "PyTuple_Type");
    PY_SYM(DictType, "PyDict_Type");
#undef PY_SYM
    *(void**)(&py.IsFinalizing) = dlsym(RTLD_DEFAULT, "Py_IsFinalizing");
    if (py.IsFinalizing == NULL) *(void**)(&py.IsFinalizing) = dlsym(RTLD_DEFAULT, "_Py_IsFinalizing");
    return 1;
}

/* Step 2: initialise the interpreter unless the host (or another shim) already did. */
static int initialise_python(void) {
    if (py.IsInitialized()) {
        debug("interpreter already initialised; not re-initialising");
        return 1;
    }
    const char* program = getenv("GYROSTAB_PYTHON");
    if (program == NULL || program[0] == '\0') program = SHIM_PYTHON_EXECUTABLE;
    PyConfig config;
    py.ConfigInitPythonConfig(&config);
    config.install_signal_handlers = 0; /* the host owns SIGINT & co. */
    config.parse_argv = 0;
    if (program[0] != '\0') {
        PyStatus status = py.ConfigSetBytesString(&config, &config.program_name, program);
        if (py.StatusException(status)) {
            py.ConfigClear(&config);
            fail("cannot set the Python program name to %s", program);
            return 0;
        }
    }
    PyStatus status = py.InitializeFromConfig(&config);
    py.ConfigClear(&config);
    if (py.StatusException(status)) {
        fail("Py_InitializeFromConfig failed: %s", status.err_msg ? status.err_msg : "?");
        return 0;
    }
    we_initialised_python = 1;
    initialising_thread = pthread_self();
    initialising_thread_state = py.EvalSaveThread(); /* release the GIL, keep this thread's state */
    debug("initialised the interpreter (program name %s)", program[0] ? program : "<default>");
    return 1;
}

/* Thread exit: drop the thread state this shim created for that thread. */
static void release_thread_state(void* state) {
    if (state == NULL || !py.IsInitialized()) return;
    if (py.IsFinalizing != NULL && py.IsFinalizing()) return;
    py.EvalRestoreThread((PyThreadState*)state);
    py.ThreadStateClear((PyThreadState*)state);
    py.ThreadStateDeleteCurrent(); /* also releases the GIL */
}

/* Step 4: one persistent Python thread state per host thread. */
static inline void ensure_thread_state(void) {
    if (__builtin_expect(thread_ready, 1)) return;
    if (!init_ok || !py.IsInitialized()) return; /* decide later, once Python runs */
    thread_ready = 1;
    if (!persistent_enabled) return;
    if (py.GILStateGetThisThreadState() != NULL) return; /* Python knows this thread already */
    (void)py.GILStateEnsure();                           /* creates the state, counter = 1 */
    PyThreadState* state = py.EvalSaveThread();          /* release the GIL, keep the state */
    pthread_setspecific(thread_state_key, state);
    debug("persistent thread state %p for a new host thread", (void*)state);
}

/* Step 5: runs at exit() before pythonfmu's static destructors (registered after its dlopen). */
static void shim_at_exit(void) {
    if (target.finalizePythonInterpreter != NULL) target.finalizePythonInterpreter();
    if (we_initialised_python && pthread_equal(pthread_self(), initialising_thread) &&
        py.IsInitialized() && !(py.IsFinalizing != NULL && py.IsFinalizing())) {
        PyThreadState* current = py.GILStateGetThisThreadState();
        py.EvalRestoreThread(current != NULL ? current : initialising_thread_state);
        py.FinalizeEx();
        debug("finalised the interpreter at exit");
    }
}

/* Step 3 (+ everything else, once per process). */
static void shim_init(void) {
    debug_enabled = env_flag("GYROSTAB_SHIM_DEBUG", 0);
    persistent_enabled = env_flag("GYROSTAB_SHIM_PERSISTENT", 1);
    serve_enabled = env_flag("GYROSTAB_SHIM_SERVE", 1);

    Dl_info self;
    if (dladdr((void*)&shim_init, &self) == 0 || self.dli_fname == NULL) {
        fail("dladdr cannot find the shim's own path");
        return;
    }
    /* Pin the shim: a host's dlclose() must not run shim_at_exit early or unmap its code. */
    (void)dlopen(self.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    char target_path[4096];
    const char* slash = strrchr(self.dli_fname, '/');
    int dir_len = slash != NULL ? (int)(slash - self.dli_fname) : 1;
    const char* dir = slash != NULL ? self.dli_fname : ".";
    if (snprintf(target_path, sizeof target_path, "%.*s/%s", dir_len, dir, SHIM_TARGET_NAME) >=
        (int)sizeof target_path) {
        fail("path too long: %s", self.dli_fname);
        return;
    }

    if (!load_libpython() || !resolve_python_api() || !initialise_python()) return;
    if (pthread_key_create(&thread_state_key, release_thread_state) != 0) {
        fail("pthread_key_create failed");
        return;
    }

    void* handle = dlopen(target_path, RTLD_NOW | RTLD_LOCAL | RTLD_NODELETE);
    if (handle == NULL) {
        fail("cannot load the pythonfmu binary %s: %s", target_path, dlerror());
        return;
    }
    debug("loaded %s", target_path);
#define SHIM_RESOLVE(name) *(void**)(&target.name) = dlsym(handle, #name);
    SHIM_RESOLVE(fmi2GetTypesPlatform)
    SHIM_RESOLVE(fmi2GetVersion)
    SHIM_RESOLVE(fmi2Instantiate)
    SHIM_RESOLVE(fmi2FreeInstance)
    SHIM_RESOLVE(fmi2SetDebugLogging)
    SHIM_RESOLVE(finalizePythonInterpreter)
#define SHIM_RESOLVE_STATUS(name, params, args) SHIM_RESOLVE(name)
    SHIM_STATUS_FUNCTIONS(SHIM_RESOLVE_STATUS)
    if (target.fmi2Instantiate == NULL || target.fmi2FreeInstance == NULL) {
        fail("%s exports no fmi2Instantiate/fmi2FreeInstance", target_path);
        return;
    }
    atexit(shim_at_exit);
    init_ok = 1;
}

/* Step 7. pythonfmu's findClass() Py_DECREFs the slave module's __dict__, a reference it
 * borrowed from PyModule_GetDict, once per fmi2Instantiate whenever the module could be
 * imported. A slave class without methods of its own (gyrostab's Wave.py ... Controller.py)
 * then loses its globals at the first instantiation; with methods, the class copies that
 * findClass leaks keep the count up for a while, but Py_Finalize still frees the dict one
 * reference too early. (A reference parked in a Python list does not compensate: the list
 * gives it back at finalisation - valgrind then shows list_dealloc reading the freed dict.)
 * The shim therefore imports the module itself first (as pythonfmu will: resources first on
 * sys.path, name from slavemodule.txt) and, if that worked, takes one reference to its
 * __dict__ that it never releases: exactly the one pythonfmu is about to drop. It is taken
 * before the call, so the dict cannot be freed during it. Import errors are swallowed:
 * pythonfmu then meets the same error, does not drop anything, and reports it itself. */
static const char import_slave_module_source[] =
    "def _import(uri):\n"
    "    import importlib, sys\n"
    "    path = uri.replace('%20', ' ').replace('file://', '', 1)\n"
    "    with open(path + '/slavemodule.txt') as handle:\n"
    "        name = handle.readline().rstrip('\\n')\n"
    "    sys.path.insert(0, path)\n"
    "    try:\n"
    "        return vars(importlib.import_module(name))\n"
    "    finally:\n"
    "        sys.path.remove(path)\n"
    "module_dict = _import(uri)\n";

static void compensate_module_dict(const char* resource_location) {
    if (resource_location == NULL) return;
    PyGILState_STATE gil = py.GILStateEnsure();
    PyObject* globals = py.DictNew();
    PyObject* uri = py.UnicodeFromString(resource_location);
    PyObject* result = NULL;
    if (globals != NULL && uri != NULL && py.DictSetItemString(globals, "uri", uri) == 0)
        result = py.RunStringFlags(import_slave_module_source, Py_file_input, globals, globals,
                                   NULL);
    if (result != NULL) {
        PyObject* module_dict = py.DictGetItemString(globals, "module_dict"); /* borrowed */
        if (module_dict != NULL) {
            py.IncRef(module_dict); /* deliberately never released, see above */
            debug("took the reference pythonfmu will drop from the slave module's __dict__");
        }
        py.DecRef(result);
    } else {
        py.ErrClear();
        debug("could not pre-import the slave module from %s", resource_location);
    }
    if (uri != NULL) py.DecRef(uri);
    if (globals != NULL) py.DecRef(globals);
    py.GILStateRelease(gil);
}

/* ---- step 8: the FMI 2.0 co-simulation state machine -----------------------------------------
 * States of FMI 2.0 section 4.2.4 (co-simulation); "fatal" is ShimInstance.fatal. Each fmi2
 * function may be called in the states of its mask (the section's table: x = allowed). */
typedef enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INITIALIZATION_MODE = 1 << 1,
    ST_STEP_COMPLETE = 1 << 2,
    ST_STEP_IN_PROGRESS = 1 << 3,
    ST_STEP_FAILED = 1 << 4,
    ST_STEP_CANCELED = 1 << 5,
    ST_TERMINATED = 1 << 6,
    ST_ERROR = 1 << 7,
} ShimState;

#define ST_ANY_BUT_IN_PROGRESS                                                                \
    (ST_INSTANTIATED | ST_INITIALIZATION_MODE | ST_STEP_COMPLETE | ST_STEP_FAILED |          \
     ST_STEP_CANCELED | ST_TERMINATED | ST_ERROR)
#define ST_READABLE                                                                           \
    (ST_INITIALIZATION_MODE | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_STEP_CANCELED |         \
     ST_TERMINATED | ST_ERROR)
#define ST_SETTABLE (ST_INSTANTIATED | ST_INITIALIZATION_MODE | ST_STEP_COMPLETE)
#define ST_STATUS_QUERY (ST_STEP_COMPLETE | ST_STEP_IN_PROGRESS | ST_STEP_FAILED | ST_TERMINATED)

#define MASK_fmi2SetupExperiment ST_INSTANTIATED
#define MASK_fmi2EnterInitializationMode ST_INSTANTIATED
#define MASK_fmi2ExitInitializationMode ST_INITIALIZATION_MODE
#define MASK_fmi2Terminate (ST_STEP_COMPLETE | ST_STEP_FAILED)
#define MASK_fmi2Reset ST_ANY_BUT_IN_PROGRESS
#define MASK_fmi2GetReal ST_READABLE
#define MASK_fmi2GetInteger ST_READABLE
#define MASK_fmi2GetBoolean ST_READABLE
#define MASK_fmi2GetString ST_READABLE
#define MASK_fmi2SetReal ST_SETTABLE
#define MASK_fmi2SetInteger ST_SETTABLE
#define MASK_fmi2SetBoolean ST_SETTABLE
#define MASK_fmi2SetString ST_SETTABLE
#define MASK_fmi2GetFMUstate ST_ANY_BUT_IN_PROGRESS
#define MASK_fmi2SetFMUstate ST_ANY_BUT_IN_PROGRESS
#define MASK_fmi2FreeFMUstate ST_ANY_BUT_IN_PROGRESS
#define MASK_fmi2SerializedFMUstateSize ST_ANY_BUT_IN_PROGRESS
#define MASK_fmi2SerializeFMUstate ST_ANY_BUT_IN_PROGRESS
#define MASK_fmi2DeSerializeFMUstate ST_ANY_BUT_IN_PROGRESS
#define MASK_fmi2GetDirectionalDerivative ST_READABLE
#define MASK_fmi2SetRealInputDerivatives ST_SETTABLE
#define MASK_fmi2GetRealOutputDerivatives                                                     \
    (ST_STEP_COMPLETE | ST_STEP_FAILED | ST_STEP_CANCELED | ST_TERMINATED | ST_ERROR)
#define MASK_fmi2DoStep ST_STEP_COMPLETE
#define MASK_fmi2CancelStep ST_STEP_IN_PROGRESS
#define MASK_fmi2GetStatus ST_STATUS_QUERY
#define MASK_fmi2GetRealStatus ST_STATUS_QUERY
#define MASK_fmi2GetIntegerStatus ST_STATUS_QUERY
#define MASK_fmi2GetBooleanStatus ST_STATUS_QUERY
#define MASK_fmi2GetStringStatus ST_STATUS_QUERY

static const char* state_name(int state) {
    switch (state) {
    case ST_INSTANTIATED: return "Instantiated";
    case ST_INITIALIZATION_MODE: return "InitializationMode";
    case ST_STEP_COMPLETE: return "StepComplete";
    case ST_STEP_IN_PROGRESS: return "StepInProgress";
    case ST_STEP_FAILED: return "StepFailed";
    case ST_STEP_CANCELED: return "StepCanceled";
    case ST_TERMINATED: return "Terminated";
    default: return "Error";
    }
}

/* ---- per-instance wrapper: error statuses from pythonfmu's log -------------------------------
 * pythonfmu 0.7.0 cannot return fmi2Error from Python (a Python exception becomes fmi2Fatal, a
 * False do_step fmi2Discard, exit_initialization_mode's return value is ignored). The gyrostab
 * adapter (fmus/gyrostab_slave.py) therefore LOGS errors with status fmi2Error. The shim gives
 * pythonfmu its own logger (and always loggingOn = fmi2True), records the worst status logged
 * during each forwarded call, and returns max(returned status, worst logged) whenever the worst
 * logged is >= fmi2Error. Messages reach the host's logger when the host enabled logging (and
 * the category, if it named categories), and always when their status is >= fmi2Error.
 * After pythonfmu itself returned fmi2Fatal (a Python exception: its handler has already
 * dropped the Python references without clearing them, so its fmi2FreeInstance would decrement
 * them twice), every later call returns fmi2Fatal and fmi2FreeInstance does not forward (the
 * pythonfmu instance is leaked instead of crashing the host). */
typedef struct {
    fmi2Component inner;           /* pythonfmu's component */
    fmi2CallbackFunctions host;    /* the host's callbacks (copied; FMI keeps them valid) */
    fmi2CallbackFunctions wrapped; /* what pythonfmu sees: shim_logger, environment = this */
    fmi2Boolean host_logging;
    size_t n_categories;
    char** categories;
    fmi2Status worst_logged; /* worst status pythonfmu logged during the current call */
    int fatal;               /* a call returned fmi2Fatal: refuse everything from now on */
    int leak_inner;          /* pythonfmu returned fmi2Fatal: never call its fmi2FreeInstance */
    int state;               /* ShimState (step 8) */
    int experiment_set;      /* fmi2SetupExperiment called since fmi2Instantiate / fmi2Reset */
    int initialised;         /* fmi2ExitInitializationMode succeeded once */
    char* name;              /* instance name, for the log */
    struct ShimServed* served;   /* the slave's bound methods (step 9), or NULL: forwarded */
    struct ShimFmuState* states; /* the live FMU states of this instance (step 10) */
    double last_successful_time; /* fmi2GetRealStatus(fmi2LastSuccessfulTime), when served */
    int wants_to_terminate;      /* fmi2GetBooleanStatus(fmi2Terminated), when served */
} ShimInstance;

static void free_categories(ShimInstance* inst) {
    for (size_t i = 0; i < inst->n_categories; ++i) free(inst->categories[i]);
    free(inst->categories);
    inst->categories = NULL;
    inst->n_categories = 0;
}

static int host_wants(const ShimInstance* inst, fmi2Status status, fmi2String category) {
    if (status >= fmi2Error) return 1;
    if (!inst->host_logging) return 0;
    if (inst->n_categories == 0) return 1;
    for (size_t i = 0; i < inst->n_categories; ++i)
        if (category != NULL && strcmp(category, inst->categories[i]) == 0) return 1;
    return 0;
}

/* pythonfmu passes each message as the format argument with no arguments: never format it. */
static void shim_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    ShimInstance* inst = (ShimInstance*)env;
    if (inst == NULL) return;
    if (status > inst->worst_logged) inst->worst_logged = status;
    if (inst->host.logger == NULL || !host_wants(inst, status, category)) return;
    if (category == NULL) category = status >= fmi2Error ? "logStatusError" : "logAll";
    if (message == NULL) message = "";
    if (strchr(message, '%') == NULL) {
        inst->host.logger(inst->host.componentEnvironment, name, status, category, message);
        return;
    }
    size_t length = strlen(message), extra = 0;
    for (size_t i = 0; i < length; ++i) extra += message[i] == '%';
    char* escaped = malloc(length + extra + 1);
    if (escaped == NULL) return;
    char* out = escaped;
    for (size_t i = 0; i <= length; ++i) {
        if (message[i] == '%') *out++ = '%';
        *out++ = message[i];
    }
    inst->host.logger(inst->host.componentEnvironment, name, status, category, escaped);
    free(escaped);
}

static inline fmi2Status finish(ShimInstance* inst, fmi2Status status) {
    if (status == fmi2Fatal) inst->leak_inner = 1;
    if (inst->worst_logged >= fmi2Error && inst->worst_logged > status &&
        inst->worst_logged <= fmi2Fatal)
        status = inst->worst_logged;
    if (status == fmi2Fatal) inst->fatal = 1;
    return status;
}

/* Log an FMI call the state machine (or its arguments) forbids; the instance is then in the
 * state "error" (FMI 2.0: after fmi2Error the simulation cannot go on with this instance). */
static fmi2Status refuse(ShimInstance* inst, const char* function, const char* fmt, ...) {
    char reason[512], message[768], escaped[1536];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(reason, sizeof reason, fmt, ap);
    va_end(ap);
    snprintf(message, sizeof message, "%s: %s: %s", inst->name ? inst->name : "?", function,
             reason);
    /* the message is the format argument (hosts written in Python cannot read varargs, as
     * with pythonfmu's messages): every '%' doubled, nothing else to format */
    char* out = escaped;
    for (const char* in = message; *in != '\0' && out < escaped + sizeof escaped - 2; ++in) {
        if (*in == '%') *out++ = '%';
        *out++ = *in;
    }
    *out = '\0';
    if (inst->host.logger != NULL)
        inst->host.logger(inst->host.componentEnvironment, inst->name, fmi2Error, "logStatusError",
                          escaped);
    inst->state = ST_ERROR;
    return fmi2Error;
}

static fmi2Status illegal_call(ShimInstance* inst, const char* function, int allowed) {
    char states[256] = "";
    for (int bit = ST_INSTANTIATED; bit <= ST_ERROR; bit <<= 1) {
        if (!(allowed & bit)) continue;
        if (states[0] != '\0') strncat(states, ", ", sizeof states - strlen(states) - 1);
        strncat(states, state_name(bit), sizeof states - strlen(states) - 1);
    }
    return refuse(inst, function,
                  "illegal call in state %s (the FMI 2.0 co-simulation state machine allows it "
                  "in: %s)", state_name(inst->state), states);
}

/* The state after a forwarded call returned `status` (FMI 2.0 section 4.2.4). */
static inline fmi2Status advance(ShimInstance* inst, int on_success, fmi2Status status) {
    if (status <= fmi2Warning) {
        if (on_success) inst->state = on_success;
    } else if (status == fmi2Error) {
        inst->state = ST_ERROR;
    }
    return status;
}

/* ---- step 9: the calls the shim serves itself --------------------------------------------------
 * pythonfmu's binary reaches Python through PyObject_CallMethod with a method name made into a
 * new string at every call (a type-cache miss and an MRO walk), converts every argument through
 * Py_BuildValue and empties the slave's log queue through three more new strings. The hot
 * co-simulation calls (fmi2DoStep, fmi2Get/SetReal/Integer/Boolean) and the FMU state calls
 * are therefore served here: the slave's bound methods are looked up once, at instantiation,
 * and called through vectorcall; a repeated request (the same value references, as masters
 * send every step) reuses one Python list of the value references; values go in and out in
 * one call per request. What the slave logged is passed on exactly as pythonfmu does (its log
 * queue, emptied after every call: status, category or NULL, message, with the instance name).
 * A Python exception in a served call is not pythonfmu's fmi2Fatal (with its use-after-free)
 * but fmi2Error with a log line naming the call and the exception. The other calls still go
 * through pythonfmu's binary.
 *
 * Finding the slave: pythonfmu keeps the Python object in its C++ instance. The gyrostab
 * adapter (fmus/gyrostab_slave.py) instead registers every slave it constructs in a dict on the
 * sys module, SHIM_REGISTRY: constructing thread id -> weak reference. Around fmi2Instantiate
 * and fmi2Reset (which constructs a new slave) the shim deletes its thread's entry before the
 * call and takes it after, so only a slave constructed by that very call on that thread is
 * taken, and its instance_name must be the one instantiated. A pythonfmu FMU whose slave does
 * not register (or $GYROSTAB_SHIM_SERVE=0) is forwarded entirely, as before.
 *
 * pythonfmu's fmi2DoStep also keeps the answers of fmi2GetRealStatus(fmi2LastSuccessfulTime)
 * and fmi2GetBooleanStatus(fmi2Terminated): for a served instance the shim keeps them, with
 * the same rules (t + h after a successful step, t and "terminate" after a refused one).
 *
 * ---- step 10: FMU states ----------------------------------------------------------------------
 * pythonfmu hands out the Python snapshot itself as the fmi2FMUstate, so fmi2SetFMUstate or
 * fmi2FreeFMUstate with a freed or foreign pointer dereferences freed memory. The shim hands out
 * its own handles (ShimFmuState), keeps the live ones of each instance in a list and compares
 * pointers against it before anything is dereferenced: an unknown, freed or other instance's
 * state is fmi2Error with a log line. For a served instance the handle holds the slave's
 * snapshot and the shim calls _get_fmu_state, _set_fmu_state, _fmu_state_to_bytes and
 * _load_fmu_state (which reads and checks the bytes against this FMU: wrong model or GUID,
 * truncated, corrupted, foreign or empty bytes raise, which is fmi2Error naming the reason);
 * otherwise it holds pythonfmu's state, forwarded. fmi2FreeFMUstate sets the pointer to NULL;
 * fmi2FreeInstance frees the states still live. */
#define SHIM_REGISTRY "_gyrostab_shim_slaves"

typedef struct {
    fmi2ValueReference* vr; /* the last request's value references (a copy) */
    size_t n, capacity;
    PyObject* list; /* the same as a Python list of ints, passed to the slave */
    int served;     /* the slave answered this request once without an exception */
} ShimRequest;

typedef struct ShimServed {
    PyObject* slave;
    PyObject *do_step, *get_real, *set_real, *get_integer, *set_integer, *get_boolean,
        *set_boolean;
    PyObject *get_state, *set_state, *state_to_bytes, *load_state;
    PyObject* log_queue; /* the slave's list of LogMsg (pythonfmu's _get_log_queue) */
    ShimRequest get_real_request, set_real_request, get_integer_request, set_integer_request,
        get_boolean_request, set_boolean_request;
    /* One entry into Python per step (see "One entry per step" below). */
    int set_pending;         /* set_values wait for set_real(set_real_request) */
    double* set_values;
    size_t set_capacity;
    int prefetched;          /* prefetch_values = get_real(get_real_request), read by fmi2DoStep */
    int prefetch_misses;     /* prefetches dropped unused in a row (PREFETCH_MISSES: rarely) */
    int prefetch_off;        /* get_real logged during a prefetch: never again */
    double* prefetch_values;
    size_t prefetch_capacity;
    unsigned long steps, deferred_sets, prefetch_hits; /* for $GYROSTAB_SHIM_DEBUG */
} ShimServed;

#define PREFETCH_MISSES 8 /* then one step in PREFETCH_PROBE only, until one is used again */
#define PREFETCH_PROBE 64

typedef struct ShimFmuState {
    struct ShimFmuState* next;
    fmi2FMUstate inner; /* pythonfmu's state (forwarded instances) */
    PyObject* snapshot; /* the slave's snapshot (served instances) */
    PyObject* bytes;    /* the serialised snapshot, from ...StateSize to SerializeFMUstate */
} ShimFmuState;

static PyObject *name_msg, *name_category, *name_status; /* LogMsg's attributes, interned */

static inline PyObject** list_items(PyObject* list) { return ((PyListObject*)list)->ob_item; }
static inline Py_ssize_t var_size(PyObject* object) { return ((PyVarObject*)object)->ob_size; }
static inline void py_clear(PyObject** object) {
    if (*object != NULL) py.DecRef(*object);
    *object = NULL;
}

/* Take the GIL for a served call (pythonfmu does the same per call). */
static inline PyGILState_STATE enter_python(ShimInstance* inst) {
    ensure_thread_state();
    PyGILState_STATE gil = py.GILStateEnsure();
    inst->worst_logged = fmi2OK;
    return gil;
}

static inline PyObject* call0(PyObject* method) {
    PyObject* args[1] = {NULL};
    return py.Vectorcall(method, args + 1, 0 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL);
}

static inline PyObject* call1(PyObject* method, PyObject* a) {
    PyObject* args[2] = {NULL, a};
    return py.Vectorcall(method, args + 1, 1 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL);
}

static inline PyObject* call2(PyObject* method, PyObject* a, PyObject* b) {
    PyObject* args[3] = {NULL, a, b};
    return py.Vectorcall(method, args + 1, 2 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL);
}

/* Pass on what the slave logged during the call and empty its queue (pythonfmu's
 * clearLogBuffer: status, category or NULL when None or empty, message; the instance name). */
static void drain_log(ShimInstance* inst) {
    PyObject* queue = inst->served->log_queue;
    Py_ssize_t size = var_size(queue);
    if (__builtin_expect(size == 0, 1)) return;
    for (Py_ssize_t i = 0; i < size && i < var_size(queue); ++i) {
        PyObject* message = list_items(queue)[i];
        PyObject* text = py.GetAttr(message, name_msg);
        PyObject* category = py.GetAttr(message, name_category);
        PyObject* status = py.GetAttr(message, name_status);
        const char* text_utf8 = text != NULL ? py.UnicodeAsUTF8(text) : NULL;
        const char* category_utf8 = NULL;
        if (category != NULL && category != py.None) category_utf8 = py.UnicodeAsUTF8(category);
        long status_value = status != NULL ? py.LongAsLong(status) : -1;
        if (py.ErrOccurred() != NULL) py.ErrClear();
        if (text_utf8 != NULL && status_value >= fmi2OK && status_value <= fmi2Pending)
            shim_logger(inst, inst->name, (fmi2Status)status_value,
                        category_utf8 != NULL && category_utf8[0] != '\0' ? category_utf8 : NULL,
                        text_utf8);
        if (text != NULL) py.DecRef(text);
        if (category != NULL) py.DecRef(category);
        if (status != NULL) py.DecRef(status);
    }
    if (py.ListSetSlice(queue, 0, var_size(queue), NULL) != 0) py.ErrClear();
}

/* A Python exception in a served call: what the slave logged first, then fmi2Error with a log
 * line "<instance>: <function>: <exception type>: <message>"; the instance is then in the
 * state "error". */
static fmi2Status python_error(ShimInstance* inst, const char* function) {
    PyObject *type = NULL, *value = NULL, *traceback = NULL;
    py.ErrFetch(&type, &value, &traceback);
    char text[480] = "unknown error (no Python exception set)";
    if (type != NULL) {
        py.ErrNormalizeException(&type, &value, &traceback);
        PyObject* str = value != NULL ? py.Str(value) : NULL;
        const char* utf8 = str != NULL ? py.UnicodeAsUTF8(str) : NULL;
        snprintf(text, sizeof text, "%s: %s", ((PyTypeObject*)type)->tp_name,
                 utf8 != NULL ? utf8 : "?");
        if (str != NULL) py.DecRef(str);
        if (py.ErrOccurred() != NULL) py.ErrClear();
    }
    if (type != NULL) py.DecRef(type);
    if (value != NULL) py.DecRef(value);
    if (traceback != NULL) py.DecRef(traceback);
    drain_log(inst);
    return refuse(inst, function, "%s", text);
}

/* The Python list of the value references of a request, reused while the request repeats
 * (borrowed: owned by the cache); NULL with a Python exception set. */
static PyObject* request_list(ShimRequest* request, const fmi2ValueReference vr[], size_t n) {
    if (request->list != NULL && request->n == n && memcmp(request->vr, vr, n * sizeof *vr) == 0)
        return request->list;
    if (n > request->capacity) {
        fmi2ValueReference* grown = realloc(request->vr, n * sizeof *vr);
        if (grown == NULL) return py.ErrNoMemory();
        request->vr = grown;
        request->capacity = n;
    }
    PyObject* list = py.ListNew((Py_ssize_t)n);
    if (list == NULL) return NULL;
    for (size_t i = 0; i < n; ++i) {
        PyObject* item = py.LongFromUnsignedLong(vr[i]);
        if (item == NULL) {
            py.DecRef(list);
            return NULL;
        }
        list_items(list)[i] = item;
    }
    py_clear(&request->list);
    request->list = list;
    memcpy(request->vr, vr, n * sizeof *vr);
    request->n = n;
    request->served = 0;
    return list;
}

static inline int same_request(const ShimRequest* request, const fmi2ValueReference vr[],
                               size_t n) {
    return request->list != NULL && request->n == n &&
           memcmp(request->vr, vr, n * sizeof *vr) == 0;
}

/* Room for n doubles in *buffer (capacity *capacity); 0 if out of memory. */
static int reserve(double** buffer, size_t* capacity, size_t n) {
    if (n <= *capacity) return 1;
    double* grown = realloc(*buffer, n * sizeof **buffer);
    if (grown == NULL) return 0;
    *buffer = grown;
    *capacity = n;
    return 1;
}

static void free_request(ShimRequest* request) {
    py_clear(&request->list);
    free(request->vr);
    memset(request, 0, sizeof *request);
}

/* The items of a list or tuple the slave returned, if it holds exactly n of them. */
static PyObject** returned_items(PyObject* result, size_t n) {
    PyTypeObject* type = Py_TYPE(result);
    if ((type != py.ListType && type != py.TupleType) || (size_t)var_size(result) != n)
        return NULL;
    return type == py.ListType ? list_items(result) : ((PyTupleObject*)result)->ob_item;
}

static fmi2Status bad_result(ShimInstance* inst, const char* function, PyObject* result,
                             size_t n) {
    drain_log(inst);
    return refuse(inst, function, "the slave returned a %s of %zd items for %zu value references "
                  "(a list of %zu values is required)", Py_TYPE(result)->tp_name,
                  Py_TYPE(result) == py.ListType || Py_TYPE(result) == py.TupleType
                      ? var_size(result) : (Py_ssize_t)-1, n, n);
}

/* Step 9: the slave pythonfmu constructed during this thread's last fmi2Instantiate/Reset. */
static void forget_constructed(void) {
    PyGILState_STATE gil = py.GILStateEnsure();
    PyObject* registry = py.SysGetObject(SHIM_REGISTRY); /* borrowed, no exception */
    if (registry != NULL && Py_TYPE(registry) == py.DictType) {
        PyObject* key = py.LongFromUnsignedLong(py.ThreadGetIdent());
        if (key != NULL && py.DictGetItem(registry, key) != NULL && py.DictDelItem(registry, key))
            py.ErrClear();
        if (key != NULL) py.DecRef(key);
        else py.ErrClear();
    }
    py.GILStateRelease(gil);
}

static PyObject* take_constructed(void) { /* a new reference, or NULL; GIL held */
    PyObject* registry = py.SysGetObject(SHIM_REGISTRY);
    if (registry == NULL || Py_TYPE(registry) != py.DictType) return NULL;
    PyObject* key = py.LongFromUnsignedLong(py.ThreadGetIdent());
    if (key == NULL) {
        py.ErrClear();
        return NULL;
    }
    PyObject* slave = NULL;
    PyObject* reference = py.DictGetItem(registry, key); /* borrowed */
    if (reference != NULL) {
        PyObject* target_object = py.WeakrefGetObject(reference); /* borrowed */
        if (target_object != NULL && target_object != py.None) {
            slave = target_object;
            py.IncRef(slave);
        }
        if (py.DictDelItem(registry, key) != 0) py.ErrClear();
    }
    if (py.ErrOccurred() != NULL) py.ErrClear();
    py.DecRef(key);
    return slave;
}

static void unbind_served(ShimInstance* inst) {
    ShimServed* served = inst->served;
    if (served == NULL) return;
    inst->served = NULL;
    if (served->steps > 0)
        debug("%s: %lu steps served, %lu fmi2SetReal deferred, %lu fmi2GetReal prefetched",
              inst->name, served->steps, served->deferred_sets, served->prefetch_hits);
    PyGILState_STATE gil = py.GILStateEnsure();
    PyObject** refs[] = {&served->do_step, &served->get_real, &served->set_real,
                         &served->get_integer, &served->set_integer, &served->get_boolean,
                         &served->set_boolean, &served->get_state, &served->set_state,
                         &served->state_to_bytes, &served->load_state, &served->log_queue,
                         &served->slave};
    for (size_t i = 0; i < sizeof refs / sizeof *refs; ++i) py_clear(refs[i]);
    ShimRequest* requests[] = {&served->get_real_request, &served->set_real_request,
                               &served->get_integer_request, &served->set_integer_request,
                               &served->get_boolean_request, &served->set_boolean_request};
    for (size_t i = 0; i < sizeof requests / sizeof *requests; ++i) free_request(requests[i]);
    py.GILStateRelease(gil);
    free(served->set_values);
    free(served->prefetch_values);
    free(served);
}

/* After fmi2Instantiate / fmi2Reset: serve the calls if the slave registered itself. */
static void bind_served(ShimInstance* inst) {
    if (!serve_enabled) return;
    PyGILState_STATE gil = py.GILStateEnsure();
    const char* why = NULL;
    ShimServed* served = NULL;
    PyObject* slave = take_constructed();
    if (slave == NULL) why = "its slave did not register (not a gyrostab slave)";
    if (why == NULL) {
        PyObject* name = py.GetAttrString(slave, "instance_name");
        const char* utf8 = name != NULL ? py.UnicodeAsUTF8(name) : NULL;
        if (utf8 == NULL || strcmp(utf8, inst->name) != 0)
            why = "the slave registered on this thread has another instance_name";
        if (name != NULL) py.DecRef(name);
        py.ErrClear();
    }
    if (why == NULL && name_msg == NULL) {
        name_msg = py.UnicodeInternFromString("msg");
        name_category = py.UnicodeInternFromString("category");
        name_status = py.UnicodeInternFromString("status");
        if (name_msg == NULL || name_category == NULL || name_status == NULL) {
            py_clear(&name_msg);
            py_clear(&name_category);
            py_clear(&name_status);
            py.ErrClear();
            why = "cannot make the names of the log messages' attributes";
        }
    }
    if (why == NULL && (served = calloc(1, sizeof *served)) == NULL) why = "out of memory";
    if (why == NULL) {
        served->slave = slave;
        slave = NULL;
        struct {
            PyObject** slot;
            const char* name;
        } methods[] = {
            {&served->do_step, "do_step"},
            {&served->get_real, "get_real"},
            {&served->set_real, "set_real"},
            {&served->get_integer, "get_integer"},
            {&served->set_integer, "set_integer"},
            {&served->get_boolean, "get_boolean"},
            {&served->set_boolean, "set_boolean"},
            {&served->get_state, "_get_fmu_state"},
            {&served->set_state, "_set_fmu_state"},
            {&served->state_to_bytes, "_fmu_state_to_bytes"},
            {&served->load_state, "_load_fmu_state"},
        };
        for (size_t i = 0; why == NULL && i < sizeof methods / sizeof *methods; ++i)
            if ((*methods[i].slot = py.GetAttrString(served->slave, methods[i].name)) == NULL)
                why = "the slave lacks a method the shim calls";
        PyObject* get_queue =
            why == NULL ? py.GetAttrString(served->slave, "_get_log_queue") : NULL;
        if (get_queue != NULL) {
            served->log_queue = call0(get_queue);
            py.DecRef(get_queue);
        }
        if (why == NULL && (served->log_queue == NULL || Py_TYPE(served->log_queue) != py.ListType))
            why = "the slave's log queue is not a list";
        if (why != NULL) {
            py.ErrClear();
            inst->served = served;
            unbind_served(inst); /* takes the GIL again: re-entrant */
            served = NULL;
        }
    }
    if (slave != NULL) py.DecRef(slave);
    inst->served = served;
    py.GILStateRelease(gil);
    if (served != NULL) debug("%s: hot calls and FMU states served by the shim", inst->name);
    else debug("%s: every call forwarded to pythonfmu: %s", inst->name, why);
}

/* ---- One entry per step ---------------------------------------------------------------------
 * A master steps each FMU with fmi2SetReal (inputs), fmi2DoStep, fmi2GetReal (outputs), the
 * same value references every step. The shim enters Python once for the three:
 *  - fmi2SetReal of a request the slave already answered once (set_real cannot raise for it
 *    again: its value references were all settable) keeps the values and returns fmi2OK; they
 *    are passed to set_real(vrs, values), exactly as they came, at the start of the next call
 *    of this instance that reaches Python or pythonfmu (settle, flush_set), before anything
 *    else of that call. Nothing of the slave runs in between, so it sees the same calls in the
 *    same order; only the moment moves, not the values.
 *  - fmi2DoStep, after a successful step, reads the outputs of the last fmi2GetReal request
 *    with the slave's get_real, in the same entry (prefetch); the next call of this instance,
 *    if it is fmi2GetReal of that request, returns those values. Any other call first drops
 *    them (nothing may change between a step and the read). get_real is a pure read: if it
 *    logs anything, its messages are removed and prefetching stops for the instance; after
 *    PREFETCH_MISSES prefetches dropped in a row (a master reading other requests) only one
 *    step in PREFETCH_PROBE prefetches, until one is used again. */
static void drop_prefetch(ShimServed* served) {
    if (!served->prefetched) return;
    served->prefetched = 0;
    served->prefetch_misses++;
}

/* The deferred set_real (GIL held): fmi2OK, or the error it raised (naming fmi2SetReal). */
static fmi2Status flush_set(ShimInstance* inst) {
    ShimServed* served = inst->served;
    served->set_pending = 0;
    ShimRequest* request = &served->set_real_request;
    PyObject* values = py.ListNew((Py_ssize_t)request->n);
    for (size_t i = 0; values != NULL && i < request->n; ++i) {
        PyObject* item = py.FloatFromDouble(served->set_values[i]);
        if (item == NULL) py_clear(&values);
        else list_items(values)[i] = item;
    }
    PyObject* result = values != NULL ? call2(served->set_real, request->list, values) : NULL;
    if (values != NULL) py.DecRef(values);
    if (result == NULL) return python_error(inst, "fmi2SetReal (values passed on at the next call)");
    py.DecRef(result);
    drain_log(inst);
    return fmi2OK;
}

/* Before a call reaches the slave or pythonfmu: drop an unused prefetch, make a deferred set
 * (GIL held by the caller). */
static inline fmi2Status settle_locked(ShimInstance* inst) {
    ShimServed* served = inst->served;
    drop_prefetch(served);
    return served->set_pending ? flush_set(inst) : fmi2OK;
}

/* The same for a call that does not hold the GIL (it is taken only if a set is deferred). */
static fmi2Status settle(ShimInstance* inst) {
    ShimServed* served = inst->served;
    if (served == NULL) return fmi2OK;
    drop_prefetch(served);
    if (!served->set_pending) return fmi2OK;
    PyGILState_STATE gil = enter_python(inst);
    fmi2Status status = flush_set(inst);
    py.GILStateRelease(gil);
    return finish(inst, status);
}

/* After a successful step (GIL held): read the outputs of the last fmi2GetReal request. */
static void prefetch(ShimInstance* inst) {
    ShimServed* served = inst->served;
    ShimRequest* request = &served->get_real_request;
    if (!request->served || served->prefetch_off) return;
    if (served->prefetch_misses >= PREFETCH_MISSES && served->steps % PREFETCH_PROBE != 0) return;
    if (!reserve(&served->prefetch_values, &served->prefetch_capacity, request->n)) return;
    Py_ssize_t logged = var_size(served->log_queue);
    PyObject* result = call1(served->get_real, request->list);
    PyObject** items = result != NULL ? returned_items(result, request->n) : NULL;
    int ok = items != NULL;
    for (size_t i = 0; ok && i < request->n; ++i) {
        if (Py_TYPE(items[i]) == py.FloatType) served->prefetch_values[i] =
            ((PyFloatObject*)items[i])->ob_fval;
        else ok = 0; /* not a float: the read itself will convert it (or fail) */
    }
    if (result != NULL) py.DecRef(result);
    if (py.ErrOccurred() != NULL) py.ErrClear();
    if (var_size(served->log_queue) != logged) { /* not a pure read: never again */
        if (py.ListSetSlice(served->log_queue, logged, var_size(served->log_queue), NULL))
            py.ErrClear();
        served->prefetch_off = 1;
        ok = 0;
    }
    served->prefetched = ok;
}

/* ---- step 10: FMU state handles ------------------------------------------------------------- */
static ShimFmuState* find_state(const ShimInstance* inst, fmi2FMUstate state) {
    for (ShimFmuState* it = inst->states; it != NULL; it = it->next)
        if ((fmi2FMUstate)it == state) return it;
    return NULL;
}

static ShimFmuState* new_state(ShimInstance* inst) {
    ShimFmuState* state = calloc(1, sizeof *state);
    if (state == NULL) return NULL;
    state->next = inst->states;
    inst->states = state;
    return state;
}

/* Unlink and free a handle; its snapshot / pythonfmu state must already be released. */
static void delete_state(ShimInstance* inst, ShimFmuState* state) {
    for (ShimFmuState** it = &inst->states; *it != NULL; it = &(*it)->next)
        if (*it == state) {
            *it = state->next;
            break;
        }
    free(state);
}

static fmi2Status unknown_state(ShimInstance* inst, const char* function, fmi2FMUstate state) {
    return refuse(inst, function, "FMU state %p is not a live state of this instance (never "
                  "returned by it, or already freed)", state);
}

/* ---- the exported FMI 2.0 API -------------------------------------------------------------- */
SHIM_EXPORT const char* fmi2GetTypesPlatform(void) {
    return target.fmi2GetTypesPlatform ? target.fmi2GetTypesPlatform() : "default";
}

SHIM_EXPORT const char* fmi2GetVersion(void) {
    return target.fmi2GetVersion ? target.fmi2GetVersion() : "2.0";
}

SHIM_EXPORT fmi2Component fmi2Instantiate(fmi2String instance_name, fmi2Type fmu_type,
                                          fmi2String guid, fmi2String resource_location,
                                          const fmi2CallbackFunctions* functions,
                                          fmi2Boolean visible, fmi2Boolean logging_on) {
    pthread_once(&init_once, shim_init);
    if (!init_ok) {
        if (functions != NULL && functions->logger != NULL)
            functions->logger(functions->componentEnvironment, instance_name, fmi2Fatal,
                              "logStatusFatal", "gyrostab-shim: %s", init_error);
        return NULL;
    }
    ShimInstance* inst = calloc(1, sizeof *inst);
    if (inst == NULL) return NULL;
    inst->name = strdup(instance_name != NULL ? instance_name : "?");
    if (inst->name == NULL) {
        free(inst);
        return NULL;
    }
    if (functions != NULL) inst->host = *functions;
    inst->wrapped = inst->host;
    inst->wrapped.logger = shim_logger;
    inst->wrapped.componentEnvironment = inst;
    inst->host_logging = logging_on;
    inst->last_successful_time = NAN; /* as pythonfmu's component starts */
    ensure_thread_state();
    compensate_module_dict(resource_location);
    forget_constructed();
    inst->inner = target.fmi2Instantiate(instance_name, fmu_type, guid, resource_location,
                                         &inst->wrapped, visible, fmi2True);
    if (inst->inner == NULL) {
        forget_constructed();
        free(inst->name);
        free(inst);
        return NULL;
    }
    inst->state = ST_INSTANTIATED;
    bind_served(inst);
    return inst;
}

/* Release what a handle holds (the GIL is taken for a snapshot). */
static void release_state(ShimInstance* inst, ShimFmuState* state) {
    if (state->snapshot != NULL || state->bytes != NULL) {
        PyGILState_STATE gil = py.GILStateEnsure();
        py_clear(&state->snapshot);
        py_clear(&state->bytes);
        py.GILStateRelease(gil);
    }
    if (state->inner != NULL && target.fmi2FreeFMUstate != NULL && !inst->leak_inner)
        (void)target.fmi2FreeFMUstate(inst->inner, &state->inner);
    state->inner = NULL;
}

SHIM_EXPORT void fmi2FreeInstance(fmi2Component c) {
    ShimInstance* inst = (ShimInstance*)c;
    if (!init_ok || inst == NULL) return;
    ensure_thread_state();
    while (inst->states != NULL) {
        release_state(inst, inst->states);
        delete_state(inst, inst->states);
    }
    unbind_served(inst);
    if (!inst->leak_inner) target.fmi2FreeInstance(inst->inner);
    else debug("not freeing a pythonfmu instance after fmi2Fatal (its Python refs are gone)");
    free_categories(inst);
    free(inst->name);
    free(inst);
}

SHIM_EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                                           const fmi2String categories[]) {
    ShimInstance* inst = (ShimInstance*)c;
    if (inst == NULL) return fmi2Error;
    free_categories(inst);
    inst->host_logging = on;
    if (n > 0 && categories != NULL) {
        inst->categories = calloc(n, sizeof *inst->categories);
        if (inst->categories == NULL) return fmi2Error;
        for (size_t i = 0; i < n; ++i)
            inst->categories[inst->n_categories++] = strdup(categories[i] ? categories[i] : "");
    }
    return fmi2OK; /* pythonfmu keeps logging everything to the shim, which filters */
}

/* Every exported fmi2 function starts with SHIM_ENTER: NULL / fatal checks, the state check
 * (step 8, one bit test) and the argument checks CHECK_name. A forwarded call then goes
 * through forward_name: pythonfmu's binary, the error status from its log (step 6) and the
 * state the call leads to (AFTER_name, FMI 2.0 section 4.2.4). */
#define SHIM_ENTER(name)                                                                     \
    ShimInstance* inst = (ShimInstance*)c;                                                   \
    if (__builtin_expect(target.name == NULL || inst == NULL, 0)) return fmi2Error;          \
    if (__builtin_expect(inst->fatal, 0)) return fmi2Fatal;                                  \
    if (__builtin_expect(!(inst->state & MASK_##name), 0))                                   \
        return illegal_call(inst, #name, MASK_##name);                                       \
    CHECK_##name

#define SHIM_FORWARDER(name, params, args)                                                   \
    static inline __attribute__((unused)) fmi2Status forward_##name params {                 \
        ShimInstance* inst = (ShimInstance*)c;                                               \
        ensure_thread_state();                                                               \
        inst->worst_logged = fmi2OK;                                                         \
        c = inst->inner;                                                                     \
        return AFTER_##name(inst, finish(inst, target.name args));                           \
    }

#define SHIM_EXPORT_FORWARDED(name, params, args)                                            \
    SHIM_EXPORT fmi2Status name params {                                                     \
        SHIM_ENTER(name)                                                                     \
        if (inst->served != NULL) {                                                          \
            fmi2Status settled = settle(inst);                                               \
            if (settled > fmi2Warning) return settled;                                       \
        }                                                                                    \
        return forward_##name args;                                                          \
    }

#define PLAIN_CHECK
#define AFTER_PLAIN(inst, status) advance(inst, 0, status)
#define CHECK_fmi2SetupExperiment PLAIN_CHECK
#define CHECK_fmi2EnterInitializationMode                                                    \
    if (!inst->experiment_set)                                                               \
        return refuse(inst, "fmi2EnterInitializationMode",                                   \
                      "fmi2SetupExperiment must be called first (FMI 2.0 section 4.2.4)");
#define CHECK_fmi2ExitInitializationMode PLAIN_CHECK
#define CHECK_fmi2Terminate PLAIN_CHECK
#define CHECK_fmi2Reset PLAIN_CHECK
#define CHECK_VALUES(function)                                                               \
    if (__builtin_expect(n > 0 && (vr == NULL || v == NULL), 0))                             \
        return refuse(inst, function, "NULL value reference or value array for %zu values", n);
#define CHECK_fmi2GetReal CHECK_VALUES("fmi2GetReal")
#define CHECK_fmi2GetInteger CHECK_VALUES("fmi2GetInteger")
#define CHECK_fmi2GetBoolean CHECK_VALUES("fmi2GetBoolean")
#define CHECK_fmi2GetString CHECK_VALUES("fmi2GetString")
#define CHECK_fmi2SetReal CHECK_VALUES("fmi2SetReal")
#define CHECK_fmi2SetInteger CHECK_VALUES("fmi2SetInteger")
#define CHECK_fmi2SetBoolean CHECK_VALUES("fmi2SetBoolean")
#define CHECK_fmi2SetString CHECK_VALUES("fmi2SetString")
#define CHECK_fmi2GetFMUstate                                                                \
    if (s == NULL) return refuse(inst, "fmi2GetFMUstate", "the FMUstate argument is NULL");
#define CHECK_fmi2SetFMUstate PLAIN_CHECK
#define CHECK_fmi2FreeFMUstate PLAIN_CHECK
#define CHECK_fmi2SerializedFMUstateSize                                                     \
    if (size == NULL) return refuse(inst, "fmi2SerializedFMUstateSize", "size is NULL");
#define CHECK_fmi2SerializeFMUstate                                                          \
    if (bytes == NULL && size > 0)                                                           \
        return refuse(inst, "fmi2SerializeFMUstate", "NULL buffer of %zu bytes", size);
#define CHECK_fmi2DeSerializeFMUstate                                                        \
    if (s == NULL || (bytes == NULL && size > 0))                                            \
        return refuse(inst, "fmi2DeSerializeFMUstate", "NULL %s",                            \
                      s == NULL ? "FMUstate argument" : "byte array");
#define CHECK_fmi2GetDirectionalDerivative PLAIN_CHECK
#define CHECK_fmi2SetRealInputDerivatives PLAIN_CHECK
#define CHECK_fmi2GetRealOutputDerivatives PLAIN_CHECK
#define CHECK_fmi2DoStep                                                                     \
    if (__builtin_expect(!(h >= 0.0 && isfinite(h) && isfinite(t)), 0))                      \
        return refuse(inst, "fmi2DoStep",                                                    \
                      "currentCommunicationPoint = %g s, communicationStepSize = %g s: the "  \
                      "step must be finite and not negative", t, h);
#define CHECK_fmi2CancelStep PLAIN_CHECK
#define CHECK_fmi2GetStatus PLAIN_CHECK
#define CHECK_fmi2GetRealStatus PLAIN_CHECK
#define CHECK_fmi2GetIntegerStatus PLAIN_CHECK
#define CHECK_fmi2GetBooleanStatus PLAIN_CHECK
#define CHECK_fmi2GetStringStatus PLAIN_CHECK

static inline fmi2Status after_setup(ShimInstance* inst, fmi2Status status) {
    if (status <= fmi2Warning) inst->experiment_set = 1;
    return advance(inst, 0, status);
}
static inline fmi2Status after_exit_init(ShimInstance* inst, fmi2Status status) {
    if (status <= fmi2Warning) inst->initialised = 1;
    return advance(inst, ST_STEP_COMPLETE, status);
}
static inline fmi2Status after_reset(ShimInstance* inst, fmi2Status status) {
    if (status <= fmi2Warning) inst->experiment_set = inst->initialised = 0;
    return advance(inst, ST_INSTANTIATED, status);
}
/* A restored state is a state of this instance: after initialisation it can step again
 * (FMI 2.0 allows fmi2SetFMUstate in the state "error" to restart from a saved state). */
static inline fmi2Status after_set_state(ShimInstance* inst, fmi2Status status) {
    int from_failure = inst->state & (ST_ERROR | ST_STEP_FAILED | ST_STEP_CANCELED);
    return advance(inst, from_failure && inst->initialised ? ST_STEP_COMPLETE : 0, status);
}
/* fmi2DoStep: OK/Warning -> StepComplete, Discard -> StepFailed, Pending -> StepInProgress. */
static inline fmi2Status after_do_step(ShimInstance* inst, fmi2Status status) {
    if (__builtin_expect(status == fmi2OK, 1)) return status;
    if (status == fmi2Discard) inst->state = ST_STEP_FAILED;
    else if (status == fmi2Pending) inst->state = ST_STEP_IN_PROGRESS;
    return advance(inst, 0, status);
}
#define AFTER_fmi2SetupExperiment after_setup
#define AFTER_fmi2EnterInitializationMode(i, s) advance(i, ST_INITIALIZATION_MODE, s)
#define AFTER_fmi2ExitInitializationMode after_exit_init
#define AFTER_fmi2Terminate(i, s) advance(i, ST_TERMINATED, s)
#define AFTER_fmi2Reset after_reset
#define AFTER_fmi2GetReal AFTER_PLAIN
#define AFTER_fmi2GetInteger AFTER_PLAIN
#define AFTER_fmi2GetBoolean AFTER_PLAIN
#define AFTER_fmi2GetString AFTER_PLAIN
#define AFTER_fmi2SetReal AFTER_PLAIN
#define AFTER_fmi2SetInteger AFTER_PLAIN
#define AFTER_fmi2SetBoolean AFTER_PLAIN
#define AFTER_fmi2SetString AFTER_PLAIN
#define AFTER_fmi2GetFMUstate AFTER_PLAIN
#define AFTER_fmi2SetFMUstate after_set_state
#define AFTER_fmi2FreeFMUstate AFTER_PLAIN
#define AFTER_fmi2SerializedFMUstateSize AFTER_PLAIN
#define AFTER_fmi2SerializeFMUstate AFTER_PLAIN
#define AFTER_fmi2DeSerializeFMUstate AFTER_PLAIN
#define AFTER_fmi2GetDirectionalDerivative AFTER_PLAIN
#define AFTER_fmi2SetRealInputDerivatives AFTER_PLAIN
#define AFTER_fmi2GetRealOutputDerivatives AFTER_PLAIN
#define AFTER_fmi2DoStep after_do_step
#define AFTER_fmi2CancelStep(i, s) advance(i, ST_STEP_CANCELED, s)
#define AFTER_fmi2GetStatus AFTER_PLAIN
#define AFTER_fmi2GetRealStatus AFTER_PLAIN
#define AFTER_fmi2GetIntegerStatus AFTER_PLAIN
#define AFTER_fmi2GetBooleanStatus AFTER_PLAIN
#define AFTER_fmi2GetStringStatus AFTER_PLAIN

SHIM_STATUS_FUNCTIONS(SHIM_FORWARDER)
SHIM_FORWARDED_FUNCTIONS(SHIM_EXPORT_FORWARDED)

/* ---- the served functions (step 9) ----------------------------------------------------------- */
SHIM_EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    SHIM_ENTER(fmi2Reset)
    int serving = inst->served != NULL;
    if (serving) { /* the slave is replaced: what it was still to receive does not matter */
        inst->served->set_pending = 0;
        forget_constructed(); /* pythonfmu constructs a new slave */
    }
    fmi2Status status = forward_fmi2Reset(c);
    if (serving) {
        unbind_served(inst);
        if (status <= fmi2Warning) bind_served(inst);
        else forget_constructed();
    }
    return status;
}

SHIM_EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h,
                                  fmi2Boolean no_set_prior) {
    SHIM_ENTER(fmi2DoStep)
    ShimServed* served = inst->served;
    if (served == NULL) return forward_fmi2DoStep(c, t, h, no_set_prior);
    PyGILState_STATE gil = enter_python(inst);
    fmi2Status status = settle_locked(inst);
    if (__builtin_expect(status != fmi2OK, 0)) {
        py.GILStateRelease(gil);
        return finish(inst, status); /* the deferred fmi2SetReal failed: no step */
    }
    PyObject* time = py.FloatFromDouble(t);
    PyObject* step = py.FloatFromDouble(h);
    PyObject* result = time != NULL && step != NULL ? call2(served->do_step, time, step) : NULL;
    if (time != NULL) py.DecRef(time);
    if (step != NULL) py.DecRef(step);
    int ok = result != NULL ? py.IsTrue(result) : -1;
    if (result != NULL) py.DecRef(result);
    if (__builtin_expect(ok < 0, 0)) {
        status = python_error(inst, "fmi2DoStep");
    } else {
        drain_log(inst);
        status = ok ? fmi2OK : fmi2Discard;
        served->steps++;
        if (ok && inst->worst_logged < fmi2Error) prefetch(inst);
    }
    py.GILStateRelease(gil);
    if (status == fmi2OK) {
        inst->last_successful_time = t + h;
    } else if (status == fmi2Discard) { /* pythonfmu's bookkeeping of a refused step */
        inst->last_successful_time = t;
        inst->wants_to_terminate = 1;
    }
    return after_do_step(inst, finish(inst, status));
}

/* The start of a served Get/Set (GIL held): a deferred set made first, then the request's list
 * of value references; NULL if either failed (*status says how, the error is logged). */
static PyObject* begin_request(ShimInstance* inst, const char* function, ShimRequest* request,
                               const fmi2ValueReference vr[], size_t n, fmi2Status* status) {
    *status = settle_locked(inst);
    if (*status != fmi2OK) return NULL;
    PyObject* vrs = request_list(request, vr, n);
    if (vrs == NULL) *status = python_error(inst, function);
    return vrs;
}

/* Get<Type>: one call of the slave's get_<type>(vrs) -> list of n values. HIT: fmi2GetReal
 * answered from a prefetch. */
#define SHIM_SERVE_GET(name, method, value_type, READ, HIT)                                  \
    SHIM_EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n,    \
                                value_type v[]) {                                            \
        SHIM_ENTER(name)                                                                     \
        ShimServed* served = inst->served;                                                   \
        if (served == NULL) return forward_##name(c, vr, n, v);                              \
        if (n == 0) return fmi2OK;                                                           \
        HIT                                                                                  \
        PyGILState_STATE gil = enter_python(inst);                                           \
        fmi2Status status;                                                                   \
        PyObject* vrs = begin_request(inst, #name, &served->method##_request, vr, n,         \
                                      &status);                                              \
        PyObject* result = vrs != NULL ? call1(served->method, vrs) : NULL;                  \
        if (vrs == NULL) {                                                                   \
        } else if (__builtin_expect(result == NULL, 0)) {                                    \
            status = python_error(inst, #name);                                              \
        } else {                                                                             \
            PyObject** items = returned_items(result, n);                                    \
            if (__builtin_expect(items == NULL, 0)) {                                        \
                status = bad_result(inst, #name, result, n);                                 \
            } else {                                                                         \
                for (size_t i = 0; i < n; ++i) {                                             \
                    PyObject* item = items[i];                                               \
                    READ                                                                     \
                }                                                                            \
                if (status == fmi2OK) {                                                      \
                    served->method##_request.served = 1;                                     \
                    drain_log(inst);                                                         \
                }                                                                            \
            }                                                                                \
        }                                                                                    \
        if (result != NULL) py.DecRef(result);                                               \
        py.GILStateRelease(gil);                                                             \
        return advance(inst, 0, finish(inst, status));                                       \
    }

#define PREFETCH_HIT                                                                         \
    if (served->prefetched && same_request(&served->get_real_request, vr, n)) {              \
        memcpy(v, served->prefetch_values, n * sizeof *v);                                   \
        served->prefetched = 0;                                                              \
        served->prefetch_misses = 0;                                                         \
        served->prefetch_hits++;                                                             \
        return fmi2OK;                                                                       \
    }
#define NO_HIT

/* the conversions pythonfmu makes (PyFloat_AsDouble, PyLong_AsLong, PyObject_IsTrue), with
 * their errors checked */
#define READ_REAL                                                                            \
    if (__builtin_expect(Py_TYPE(item) == py.FloatType, 1)) {                                \
        v[i] = ((PyFloatObject*)item)->ob_fval;                                              \
    } else {                                                                                 \
        v[i] = py.FloatAsDouble(item);                                                       \
        if (v[i] == -1.0 && py.ErrOccurred() != NULL) {                                      \
            status = python_error(inst, "fmi2GetReal");                                      \
            break;                                                                           \
        }                                                                                    \
    }
#define READ_INTEGER                                                                         \
    long value = py.LongAsLong(item);                                                        \
    if (value == -1 && py.ErrOccurred() != NULL) {                                           \
        status = python_error(inst, "fmi2GetInteger");                                       \
        break;                                                                               \
    }                                                                                        \
    v[i] = (fmi2Integer)value;
#define READ_BOOLEAN                                                                         \
    int value = py.IsTrue(item);                                                             \
    if (value < 0) {                                                                         \
        status = python_error(inst, "fmi2GetBoolean");                                       \
        break;                                                                               \
    }                                                                                        \
    v[i] = value ? fmi2True : fmi2False;

SHIM_SERVE_GET(fmi2GetReal, get_real, fmi2Real, READ_REAL, PREFETCH_HIT)
SHIM_SERVE_GET(fmi2GetInteger, get_integer, fmi2Integer, READ_INTEGER, NO_HIT)
SHIM_SERVE_GET(fmi2GetBoolean, get_boolean, fmi2Boolean, READ_BOOLEAN, NO_HIT)

/* Set<Type>: one call of the slave's set_<type>(vrs, values) with a new list of n values.
 * DEFER: fmi2SetReal of a request answered before keeps its values for the next entry. */
#define SHIM_SERVE_SET(name, method, value_type, MAKE, DEFER)                                \
    SHIM_EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n,    \
                                const value_type v[]) {                                      \
        SHIM_ENTER(name)                                                                     \
        ShimServed* served = inst->served;                                                   \
        if (served == NULL) return forward_##name(c, vr, n, v);                              \
        if (n == 0) return fmi2OK;                                                           \
        DEFER                                                                                \
        PyGILState_STATE gil = enter_python(inst);                                           \
        fmi2Status status;                                                                   \
        PyObject* vrs = begin_request(inst, #name, &served->method##_request, vr, n,         \
                                      &status);                                              \
        PyObject* values = vrs != NULL ? py.ListNew((Py_ssize_t)n) : NULL;                   \
        for (size_t i = 0; values != NULL && i < n; ++i) {                                   \
            PyObject* item = MAKE(v[i]);                                                     \
            if (item == NULL) {                                                              \
                py_clear(&values);                                                           \
                break;                                                                       \
            }                                                                                \
            list_items(values)[i] = item;                                                    \
        }                                                                                    \
        PyObject* result = values != NULL ? call2(served->method, vrs, values) : NULL;       \
        if (values != NULL) py.DecRef(values);                                               \
        if (vrs == NULL) {                                                                   \
        } else if (__builtin_expect(result == NULL, 0)) {                                    \
            status = python_error(inst, #name);                                              \
        } else {                                                                             \
            py.DecRef(result);                                                               \
            served->method##_request.served = 1;                                             \
            drain_log(inst);                                                                 \
        }                                                                                    \
        py.GILStateRelease(gil);                                                             \
        return advance(inst, 0, finish(inst, status));                                       \
    }

#define DEFER_REAL                                                                           \
    if (same_request(&served->set_real_request, vr, n) && served->set_real_request.served && \
        reserve(&served->set_values, &served->set_capacity, n)) {                            \
        fmi2Status settled = settle(inst); /* a set still waiting is made first */           \
        if (settled <= fmi2Warning) {                                                        \
            memcpy(served->set_values, v, n * sizeof *v);                                    \
            served->set_pending = 1;                                                         \
            served->deferred_sets++;                                                         \
        }                                                                                    \
        return advance(inst, 0, settled);                                                    \
    }
#define NO_DEFER

SHIM_SERVE_SET(fmi2SetReal, set_real, fmi2Real, py.FloatFromDouble, DEFER_REAL)
SHIM_SERVE_SET(fmi2SetInteger, set_integer, fmi2Integer, py.LongFromLong, NO_DEFER)
SHIM_SERVE_SET(fmi2SetBoolean, set_boolean, fmi2Boolean, py.BoolFromLong, NO_DEFER)

SHIM_EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k,
                                         fmi2Real* v) {
    SHIM_ENTER(fmi2GetRealStatus)
    if (inst->served == NULL || k != fmi2LastSuccessfulTime || v == NULL)
        return forward_fmi2GetRealStatus(c, k, v);
    *v = inst->last_successful_time;
    return fmi2OK;
}

SHIM_EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k,
                                            fmi2Boolean* v) {
    SHIM_ENTER(fmi2GetBooleanStatus)
    if (inst->served == NULL || k != fmi2Terminated || v == NULL)
        return forward_fmi2GetBooleanStatus(c, k, v);
    *v = inst->wants_to_terminate ? fmi2True : fmi2False;
    return fmi2OK;
}

/* a deferred set is made before a state is taken or set (and before the bytes calls: the
 * order of the slave's calls stays the master's) */
#define SETTLE                                                                               \
    if (inst->served != NULL) {                                                              \
        fmi2Status settled = settle(inst);                                                   \
        if (settled > fmi2Warning) return settled;                                           \
    }

/* ---- FMU states (step 10) -------------------------------------------------------------------- */
SHIM_EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) {
    SHIM_ENTER(fmi2GetFMUstate)
    SETTLE
    ShimFmuState* state = *s != NULL ? find_state(inst, *s) : NULL; /* else a new one */
    if (state != NULL) release_state(inst, state);
    else if ((state = new_state(inst)) == NULL)
        return refuse(inst, "fmi2GetFMUstate", "out of memory");
    fmi2Status status;
    if (inst->served != NULL) {
        PyGILState_STATE gil = enter_python(inst);
        state->snapshot = call0(inst->served->get_state);
        if (state->snapshot == NULL) {
            status = python_error(inst, "fmi2GetFMUstate");
        } else {
            drain_log(inst);
            status = fmi2OK;
        }
        py.GILStateRelease(gil);
    } else {
        ensure_thread_state();
        inst->worst_logged = fmi2OK;
        status = target.fmi2GetFMUstate(inst->inner, &state->inner);
        if (status > fmi2Warning) state->inner = NULL;
    }
    status = finish(inst, status);
    if (status > fmi2Warning) {
        release_state(inst, state);
        delete_state(inst, state);
        *s = NULL;
    } else {
        *s = (fmi2FMUstate)state;
    }
    return advance(inst, 0, status);
}

SHIM_EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    SHIM_ENTER(fmi2SetFMUstate)
    SETTLE
    ShimFmuState* state = find_state(inst, s);
    if (state == NULL) return unknown_state(inst, "fmi2SetFMUstate", s);
    fmi2Status status;
    if (inst->served != NULL && state->snapshot != NULL) {
        PyGILState_STATE gil = enter_python(inst);
        PyObject* result = call1(inst->served->set_state, state->snapshot);
        if (result == NULL) {
            status = python_error(inst, "fmi2SetFMUstate");
        } else {
            py.DecRef(result);
            drain_log(inst);
            status = fmi2OK;
        }
        py.GILStateRelease(gil);
    } else if (inst->served == NULL && state->snapshot == NULL && state->inner != NULL) {
        ensure_thread_state();
        inst->worst_logged = fmi2OK;
        status = target.fmi2SetFMUstate(inst->inner, state->inner);
    } else {
        return refuse(inst, "fmi2SetFMUstate", "FMU state %p was taken before fmi2Reset "
                      "changed how this instance is served", s);
    }
    return after_set_state(inst, finish(inst, status));
}

SHIM_EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) {
    SHIM_ENTER(fmi2FreeFMUstate)
    if (s == NULL || *s == NULL) return fmi2OK; /* FMI 2.0: a null pointer is ignored */
    ShimFmuState* state = find_state(inst, *s);
    if (state == NULL) return unknown_state(inst, "fmi2FreeFMUstate", *s);
    ensure_thread_state();
    release_state(inst, state);
    delete_state(inst, state);
    *s = NULL;
    return fmi2OK;
}

/* The serialised snapshot of a served state (cached in the handle); fmi2OK or an error. */
static fmi2Status state_bytes(ShimInstance* inst, ShimFmuState* state, const char* function,
                              char** data, Py_ssize_t* length) {
    fmi2Status status = fmi2OK;
    PyGILState_STATE gil = enter_python(inst);
    if (state->bytes == NULL) state->bytes = call1(inst->served->state_to_bytes, state->snapshot);
    if (state->bytes == NULL || py.BytesAsStringAndSize(state->bytes, data, length) != 0) {
        py_clear(&state->bytes);
        status = python_error(inst, function);
    } else {
        drain_log(inst);
    }
    py.GILStateRelease(gil);
    return status;
}

SHIM_EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s,
                                                  size_t* size) {
    SHIM_ENTER(fmi2SerializedFMUstateSize)
    SETTLE
    ShimFmuState* state = find_state(inst, s);
    if (state == NULL) return unknown_state(inst, "fmi2SerializedFMUstateSize", s);
    if (state->snapshot == NULL) {
        ensure_thread_state();
        inst->worst_logged = fmi2OK;
        return advance(inst, 0,
                       finish(inst, target.fmi2SerializedFMUstateSize(inst->inner, state->inner,
                                                                       size)));
    }
    char* data;
    Py_ssize_t length;
    fmi2Status status = state_bytes(inst, state, "fmi2SerializedFMUstateSize", &data, &length);
    if (status == fmi2OK) *size = (size_t)length;
    return advance(inst, 0, finish(inst, status));
}

SHIM_EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[],
                                             size_t size) {
    SHIM_ENTER(fmi2SerializeFMUstate)
    SETTLE
    ShimFmuState* state = find_state(inst, s);
    if (state == NULL) return unknown_state(inst, "fmi2SerializeFMUstate", s);
    if (state->snapshot == NULL) {
        ensure_thread_state();
        inst->worst_logged = fmi2OK;
        return advance(inst, 0, finish(inst, target.fmi2SerializeFMUstate(inst->inner,
                                                                          state->inner, bytes,
                                                                          size)));
    }
    char* data;
    Py_ssize_t length;
    fmi2Status status = state_bytes(inst, state, "fmi2SerializeFMUstate", &data, &length);
    if (status == fmi2OK && size < (size_t)length)
        status = refuse(inst, "fmi2SerializeFMUstate", "a buffer of %zu bytes for a state of "
                        "%zd bytes (see fmi2SerializedFMUstateSize)", size, length);
    if (status == fmi2OK) memcpy(bytes, data, (size_t)length);
    PyGILState_STATE gil = py.GILStateEnsure();
    py_clear(&state->bytes); /* the next size query serialises again */
    py.GILStateRelease(gil);
    return advance(inst, 0, finish(inst, status));
}

SHIM_EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[],
                                               size_t size, fmi2FMUstate* s) {
    SHIM_ENTER(fmi2DeSerializeFMUstate)
    SETTLE
    ShimFmuState* state = *s != NULL ? find_state(inst, *s) : NULL; /* else a new one */
    fmi2Status status;
    PyObject* snapshot = NULL;
    fmi2FMUstate inner = NULL;
    if (inst->served != NULL) {
        PyGILState_STATE gil = enter_python(inst);
        PyObject* data = size > (size_t)PY_SSIZE_T_MAX
                             ? py.ErrNoMemory()
                             : py.BytesFromStringAndSize(size > 0 ? bytes : "", (Py_ssize_t)size);
        snapshot = data != NULL ? call1(inst->served->load_state, data) : NULL;
        if (data != NULL) py.DecRef(data);
        if (snapshot == NULL) {
            status = python_error(inst, "fmi2DeSerializeFMUstate");
        } else {
            drain_log(inst);
            status = fmi2OK;
        }
        py.GILStateRelease(gil);
    } else {
        ensure_thread_state();
        inst->worst_logged = fmi2OK;
        status = target.fmi2DeSerializeFMUstate(inst->inner, bytes, size, &inner);
    }
    status = finish(inst, status);
    if (status <= fmi2Warning) {
        if (state != NULL) release_state(inst, state); /* the handle gets the new content */
        else if ((state = new_state(inst)) == NULL)
            status = refuse(inst, "fmi2DeSerializeFMUstate", "out of memory");
    }
    if (status <= fmi2Warning) {
        state->snapshot = snapshot;
        state->inner = inner;
        *s = (fmi2FMUstate)state;
    } else {
        ShimFmuState unused = {NULL, inner, snapshot, NULL};
        release_state(inst, &unused);
    }
    return advance(inst, 0, status);
}
