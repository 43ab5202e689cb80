/*
 * fmi2_guard.c - FMI 2.0 co-simulation front for pythonfmu's export library.
 *
 * Why this exists (DESIGN §11, gotchas 4 and 8): pythonfmu 0.7.0 has no way for a
 * Python slave to return fmi2Error from fmi2SetReal & co. - a Python exception becomes
 * fmi2Fatal, and with logging off its message is dropped. The project's FMUs
 * (controller/fmi/slave.py) never raise; they log the problem at status fmi2Error
 * instead. This library sits in binaries/<platform>/<modelIdentifier>.so, loads
 * pythonfmu's library (renamed pythonfmu_export.so, next to it) and forwards every
 * call, with two changes:
 *
 *   1. a call during which the slave logged an error returns fmi2Error (a warning,
 *      fmi2Warning), and error/warning messages always reach the host's logger, debug
 *      logging on or off (pythonfmu itself is always instantiated with logging on so
 *      that nothing is lost; the guard filters for the host);
 *   2. if the host process has no Python runtime (a C/C++ FMI importer), the guard
 *      loads the libpython recorded at build time (resources/python_library.txt)
 *      with global symbols before pythonfmu's library needs it.
 *
 * Written for this project; the FMI 2.0 types are declared here from the standard.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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

#define EXPORT __attribute__((visibility("default")))
#define INNER_LIBRARY "pythonfmu_export.so"

/* One instance of the FMU as the host sees it. */
typedef struct {
    fmi2Component inner;            /* pythonfmu's component */
    fmi2CallbackFunctions host;     /* the host's callbacks, as given */
    fmi2CallbackFunctions to_inner; /* ours: logger -> guard_logger, env -> this guard */
    int logging_on;                 /* the host's debug-logging wish */
    fmi2Status worst;               /* worst status logged during the current call */
} Guard;

/* ---- the inner library's entry points ---------------------------------------- */
#define INNER_FUNCTIONS(X)                                                                 \
    X(fmi2Component, fmi2Instantiate, (fmi2String, fmi2Type, fmi2String, fmi2String,     \
                                       const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean)) \
    X(void, fmi2FreeInstance, (fmi2Component))                                            \
    X(fmi2Status, fmi2SetupExperiment, (fmi2Component, fmi2Boolean, fmi2Real, fmi2Real,   \
                                        fmi2Boolean, fmi2Real))                           \
    X(fmi2Status, fmi2EnterInitializationMode, (fmi2Component))                           \
    X(fmi2Status, fmi2ExitInitializationMode, (fmi2Component))                            \
    X(fmi2Status, fmi2Terminate, (fmi2Component))                                         \
    X(fmi2Status, fmi2Reset, (fmi2Component))                                             \
    X(fmi2Status, fmi2GetReal, (fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *)) \
    X(fmi2Status, fmi2GetInteger, (fmi2Component, const fmi2ValueReference *, size_t, fmi2Integer *)) \
    X(fmi2Status, fmi2GetBoolean, (fmi2Component, const fmi2ValueReference *, size_t, fmi2Boolean *)) \
    X(fmi2Status, fmi2GetString, (fmi2Component, const fmi2ValueReference *, size_t, fmi2String *)) \
    X(fmi2Status, fmi2SetReal, (fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *)) \
    X(fmi2Status, fmi2SetInteger, (fmi2Component, const fmi2ValueReference *, size_t, const fmi2Integer *)) \
    X(fmi2Status, fmi2SetBoolean, (fmi2Component, const fmi2ValueReference *, size_t, const fmi2Boolean *)) \
    X(fmi2Status, fmi2SetString, (fmi2Component, const fmi2ValueReference *, size_t, const fmi2String *)) \
    X(fmi2Status, fmi2GetFMUstate, (fmi2Component, fmi2FMUstate *))                        \
    X(fmi2Status, fmi2SetFMUstate, (fmi2Component, fmi2FMUstate))                          \
    X(fmi2Status, fmi2FreeFMUstate, (fmi2Component, fmi2FMUstate *))                       \
    X(fmi2Status, fmi2SerializedFMUstateSize, (fmi2Component, fmi2FMUstate, size_t *))     \
    X(fmi2Status, fmi2SerializeFMUstate, (fmi2Component, fmi2FMUstate, fmi2Byte *, size_t)) \
    X(fmi2Status, fmi2DeSerializeFMUstate, (fmi2Component, const fmi2Byte *, size_t, fmi2FMUstate *)) \
    X(fmi2Status, fmi2DoStep, (fmi2Component, fmi2Real, fmi2Real, fmi2Boolean))            \
    X(fmi2Status, fmi2GetRealStatus, (fmi2Component, const fmi2StatusKind, fmi2Real *))    \
    X(fmi2Status, fmi2GetBooleanStatus, (fmi2Component, const fmi2StatusKind, fmi2Boolean *))

#define DECLARE_POINTER(ret, name, args) ret(*name) args;
static struct {
    void *handle;
    INNER_FUNCTIONS(DECLARE_POINTER)
} inner;
static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;

/* "file:///a%20b/resources" -> "/a b/resources" */
static void uri_to_path(const char *uri, char *out, size_t size)
{
    const char *s = uri;
    size_t n = 0;
    if (strncmp(s, "file://", 7) == 0)
        s += 7;
    else if (strncmp(s, "file:", 5) == 0)
        s += 5;
    for (; *s && n + 1 < size; ++s) {
        if (s[0] == '%' && s[1] && s[2]) {
            char hex[3] = {s[1], s[2], 0};
            out[n++] = (char)strtol(hex, NULL, 16);
            s += 2;
        } else {
            out[n++] = *s;
        }
    }
    out[n] = 0;
    if (n > 0 && out[n - 1] == '/')
        out[n - 1] = 0;
}

/* Make the Python C API visible to the inner library when the host is not Python. */
static int ensure_python(const char *resources, char *err, size_t errsize)
{
    char path[4096], file[4200];
    FILE *f;
    size_t len;
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL)
        return 0;
    snprintf(file, sizeof file, "%s/python_library.txt", resources);
    f = fopen(file, "r");
    if (!f) {
        snprintf(err, errsize, "fmi2_guard: the host has no Python runtime and %s is missing", file);
        return -1;
    }
    if (!fgets(path, sizeof path, f))
        path[0] = 0;
    fclose(f);
    len = strlen(path);
    while (len > 0 && (path[len - 1] == '\n' || path[len - 1] == '\r'))
        path[--len] = 0;
    if (!dlopen(path, RTLD_NOW | RTLD_GLOBAL)) {
        snprintf(err, errsize, "fmi2_guard: cannot load the Python runtime '%s': %s", path, dlerror());
        return -1;
    }
    return 0;
}

static int load_inner(const char *resource_uri, char *err, size_t errsize)
{
    char resources[4096], lib[4200];
    Dl_info info;
    char *slash;
    int rc = 0;
    pthread_mutex_lock(&load_lock);
    if (inner.handle)
        goto done;
    uri_to_path(resource_uri ? resource_uri : "", resources, sizeof resources);
    if (ensure_python(resources, err, errsize) != 0) {
        rc = -1;
        goto done;
    }
    if (!dladdr((void *)&load_inner, &info) || !info.dli_fname) {
        snprintf(err, errsize, "fmi2_guard: cannot locate its own binary");
        rc = -1;
        goto done;
    }
    snprintf(lib, sizeof lib, "%s", info.dli_fname);
    slash = strrchr(lib, '/');
    if (slash)
        *(slash + 1) = 0;
    else
        lib[0] = 0;
    strncat(lib, INNER_LIBRARY, sizeof lib - strlen(lib) - 1);
    inner.handle = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!inner.handle) {
        snprintf(err, errsize, "fmi2_guard: cannot load '%s': %s", lib, dlerror());
        rc = -1;
        goto done;
    }
#define RESOLVE(ret, name, args)                                                        \
    *(void **)(&inner.name) = dlsym(inner.handle, #name);                               \
    if (!inner.name) {                                                                  \
        snprintf(err, errsize, "fmi2_guard: '%s' lacks %s", lib, #name);               \
        inner.handle = NULL;                                                            \
        rc = -1;                                                                        \
        goto done;                                                                      \
    }
    INNER_FUNCTIONS(RESOLVE)
done:
    pthread_mutex_unlock(&load_lock);
    return rc;
}

static void guard_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                         fmi2String category, fmi2String message, ...)
{
    Guard *g = (Guard *)env;
    if (!g)
        return;
    if (status > g->worst)
        g->worst = status;
    if (g->host.logger && (g->logging_on || status == fmi2Warning || status >= fmi2Error))
        g->host.logger(g->host.componentEnvironment, name, status, category, message ? message : "");
}

/* The call's status, raised to what the slave logged meanwhile. */
static fmi2Status combine(const Guard *g, fmi2Status st)
{
    fmi2Status logged = g->worst >= fmi2Error ? fmi2Error : g->worst;
    if (logged == fmi2Discard)
        logged = fmi2OK;
    return st > logged ? st : logged;
}

static void host_log(const Guard *g, fmi2Status st, const char *msg)
{
    if (g->host.logger)
        g->host.logger(g->host.componentEnvironment, "fmi2_guard", st, "logStatusError", msg);
}

#define FORWARD(c, call)                                                               \
    do {                                                                               \
        Guard *g = (Guard *)(c);                                                       \
        fmi2Status st;                                                                 \
        if (!g || !g->inner)                                                           \
            return fmi2Error;                                                          \
        g->worst = fmi2OK;                                                             \
        st = call;                                                                     \
        return combine(g, st);                                                         \
    } while (0)

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                     fmi2String resourceLocation,
                                     const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    char err[8192];
    Guard *g;
    if (!functions)
        return NULL;
    if (load_inner(resourceLocation, err, sizeof err) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Fatal,
                              "logStatusFatal", err);
        return NULL;
    }
    g = (Guard *)calloc(1, sizeof *g);
    if (!g)
        return NULL;
    g->host = *functions;
    g->to_inner = *functions;
    g->to_inner.logger = guard_logger;
    g->to_inner.componentEnvironment = g;
    g->to_inner.stepFinished = NULL;
    g->logging_on = loggingOn;
    g->inner = inner.fmi2Instantiate(instanceName, fmuType, guid, resourceLocation, &g->to_inner,
                                     visible, 1);
    if (!g->inner) {
        free(g);
        return NULL;
    }
    if (g->worst >= fmi2Error) {
        /* The slave's constructor reported a problem: refuse the instance. */
        inner.fmi2FreeInstance(g->inner);
        free(g);
        return NULL;
    }
    return g;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Guard *g = (Guard *)c;
    if (!g)
        return;
    if (g->inner)
        inner.fmi2FreeInstance(g->inner);
    free(g);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n,
                                      const fmi2String categories[])
{
    Guard *g = (Guard *)c;
    (void)n;
    (void)categories;
    if (!g)
        return fmi2Error;
    /* pythonfmu stays on "log everything" so that errors are never lost; the guard filters. */
    g->logging_on = loggingOn;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol,
                                      fmi2Real start, fmi2Boolean stopDefined, fmi2Real stop)
{
    FORWARD(c, inner.fmi2SetupExperiment(g->inner, tolDefined, tol, start, stopDefined, stop));
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    FORWARD(c, inner.fmi2EnterInitializationMode(g->inner));
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    FORWARD(c, inner.fmi2ExitInitializationMode(g->inner));
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c) { FORWARD(c, inner.fmi2Terminate(g->inner)); }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { FORWARD(c, inner.fmi2Reset(g->inner)); }

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    FORWARD(c, inner.fmi2GetReal(g->inner, vr, n, v));
}

EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 fmi2Integer v[])
{
    FORWARD(c, inner.fmi2GetInteger(g->inner, vr, n, v));
}

EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 fmi2Boolean v[])
{
    FORWARD(c, inner.fmi2GetBoolean(g->inner, vr, n, v));
}

EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                fmi2String v[])
{
    FORWARD(c, inner.fmi2GetString(g->inner, vr, n, v));
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                              const fmi2Real v[])
{
    FORWARD(c, inner.fmi2SetReal(g->inner, vr, n, v));
}

EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 const fmi2Integer v[])
{
    FORWARD(c, inner.fmi2SetInteger(g->inner, vr, n, v));
}

EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                 const fmi2Boolean v[])
{
    FORWARD(c, inner.fmi2SetBoolean(g->inner, vr, n, v));
}

EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                const fmi2String v[])
{
    size_t i;
    Guard *g = (Guard *)c;
    /* pythonfmu would hand a NULL string to Python's C API: refuse it here. */
    for (i = 0; g && i < n; ++i) {
        if (!v || !v[i]) {
            host_log(g, fmi2Error, "fmi2SetString: NULL string value refused");
            return fmi2Error;
        }
    }
    FORWARD(c, inner.fmi2SetString(g->inner, vr, n, v));
}

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    FORWARD(c, inner.fmi2GetFMUstate(g->inner, s));
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    if (!s) {
        if (c)
            host_log((Guard *)c, fmi2Error, "fmi2SetFMUstate: NULL state refused");
        return fmi2Error;
    }
    FORWARD(c, inner.fmi2SetFMUstate(g->inner, s));
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    if (!s || !*s)
        return fmi2OK;
    FORWARD(c, inner.fmi2FreeFMUstate(g->inner, s));
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    FORWARD(c, inner.fmi2SerializedFMUstateSize(g->inner, s, size));
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size)
{
    FORWARD(c, inner.fmi2SerializeFMUstate(g->inner, s, b, size));
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size,
                                          fmi2FMUstate *s)
{
    FORWARD(c, inner.fmi2DeSerializeFMUstate(g->inner, b, size, s));
}

EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                               const fmi2ValueReference z[], size_t nz,
                                               const fmi2Real dz[], fmi2Real du[])
{
    (void)u; (void)nu; (void)z; (void)nz; (void)dz; (void)du;
    if (c)
        host_log((Guard *)c, fmi2Error, "fmi2GetDirectionalDerivative is not provided by this FMU");
    return fmi2Error;
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                              const fmi2Integer order[], const fmi2Real v[])
{
    (void)vr; (void)n; (void)order; (void)v;
    if (c)
        host_log((Guard *)c, fmi2Error, "fmi2SetRealInputDerivatives is not provided by this FMU");
    return fmi2Error;
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                               const fmi2Integer order[], fmi2Real v[])
{
    (void)vr; (void)n; (void)order; (void)v;
    if (c)
        host_log((Guard *)c, fmi2Error, "fmi2GetRealOutputDerivatives is not provided by this FMU");
    return fmi2Error;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior)
{
    FORWARD(c, inner.fmi2DoStep(g->inner, t, h, noSetPrior));
}

EXPORT fmi2Status fmi2CancelStep(fmi2Component c)
{
    (void)c;
    return fmi2Error;
}

EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    (void)s;
    if (!c || !value)
        return fmi2Error;
    *value = fmi2OK;
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    FORWARD(c, inner.fmi2GetRealStatus(g->inner, s, value));
}

EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}

EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    FORWARD(c, inner.fmi2GetBooleanStatus(g->inner, s, value));
}

EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)c; (void)s; (void)value;
    return fmi2Discard;
}
