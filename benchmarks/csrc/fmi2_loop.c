/*
 * The C side of one sample per doStep, without Python: loads an FMI 2.0
 * co-simulation binary, and per sample sets the inputs (one fmi2SetReal for
 * both current vectors, one fmi2SetBoolean), calls fmi2DoStep and gets every
 * output (fmi2GetReal, fmi2GetBoolean, fmi2GetInteger).  Prints the CPU time
 * per sample in ns.  Compiled and run by benchmarks/fmu_speed.py.
 *
 * usage: fmi2_loop BINARY GUID RESOURCE_URI T N_IN_REAL N_OUT_REAL N_OUT_BOOL
 *        N_OUT_INT < value references (in-real, adapt, out-real, out-bool,
 *        out-int) and T x N_IN_REAL input values, whitespace separated
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env; (void)name; (void)category;
    if (status >= fmi2Error) fprintf(stderr, "FMU: %s\n", message);
}

static double cpu_now(void) {
    struct timespec t;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

#define LOAD(type, name) type *name = (type *)dlsym(h, #name); if (!name) return 2

int main(int argc, char **argv) {
    long T, k;
    int n_in, n_or, n_ob, n_oi, i;
    void *h;
    fmi2ValueReference *vr_in, vr_req, *vr_or, *vr_ob, *vr_oi;
    double *inputs, *out_r, t = 0.0, dt = 0.001, t0, t1, check = 0.0;
    fmi2Boolean *out_b, req = fmi2False;
    fmi2Integer *out_i;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    if (argc != 9) return 1;
    h = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (h == NULL) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    T = atol(argv[4]); n_in = atoi(argv[5]); n_or = atoi(argv[6]); n_ob = atoi(argv[7]);
    n_oi = atoi(argv[8]);
    vr_in = malloc(sizeof *vr_in * n_in); vr_or = malloc(sizeof *vr_or * n_or);
    vr_ob = malloc(sizeof *vr_ob * n_ob); vr_oi = malloc(sizeof *vr_oi * n_oi);
    out_r = malloc(sizeof *out_r * n_or); out_b = malloc(sizeof *out_b * n_ob);
    out_i = malloc(sizeof *out_i * n_oi); inputs = malloc(sizeof *inputs * T * n_in);
    for (i = 0; i < n_in; i++) if (scanf("%u", &vr_in[i]) != 1) return 3;
    if (scanf("%u", &vr_req) != 1) return 3;
    for (i = 0; i < n_or; i++) if (scanf("%u", &vr_or[i]) != 1) return 3;
    for (i = 0; i < n_ob; i++) if (scanf("%u", &vr_ob[i]) != 1) return 3;
    for (i = 0; i < n_oi; i++) if (scanf("%u", &vr_oi[i]) != 1) return 3;
    for (k = 0; k < T * n_in; k++) if (scanf("%lf", &inputs[k]) != 1) return 3;
    {
        LOAD(fmi2InstantiateTYPE, fmi2Instantiate);
        LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment);
        LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode);
        LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode);
        LOAD(fmi2SetRealTYPE, fmi2SetReal);
        LOAD(fmi2SetBooleanTYPE, fmi2SetBoolean);
        LOAD(fmi2DoStepTYPE, fmi2DoStep);
        LOAD(fmi2GetRealTYPE, fmi2GetReal);
        LOAD(fmi2GetBooleanTYPE, fmi2GetBoolean);
        LOAD(fmi2GetIntegerTYPE, fmi2GetInteger);
        LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance);
        c = fmi2Instantiate("loop", fmi2CoSimulation, argv[2], argv[3], &cb, fmi2False,
                            fmi2False);
        if (c == NULL) return 4;
        if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning ||
            fmi2EnterInitializationMode(c) > fmi2Warning ||
            fmi2ExitInitializationMode(c) > fmi2Warning) return 5;
        t0 = cpu_now();
        for (k = 0; k < T; k++) {
            req = k >= 1000 ? fmi2True : fmi2False;
            if (fmi2SetReal(c, vr_in, (size_t)n_in, inputs + k * n_in) > fmi2Warning ||
                fmi2SetBoolean(c, &vr_req, 1, &req) > fmi2Warning ||
                fmi2DoStep(c, t, dt, fmi2True) > fmi2Warning ||
                fmi2GetReal(c, vr_or, (size_t)n_or, out_r) > fmi2Warning ||
                fmi2GetBoolean(c, vr_ob, (size_t)n_ob, out_b) > fmi2Warning ||
                fmi2GetInteger(c, vr_oi, (size_t)n_oi, out_i) > fmi2Warning) return 6;
            check += out_r[0] + out_b[0] + out_i[0];
            t += dt;
        }
        t1 = cpu_now();
        fmi2FreeInstance(c);
    }
    printf("%.1f %.17g\n", 1e9 * (t1 - t0) / (double)T, check);
    return 0;
}
