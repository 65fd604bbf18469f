/*
 * The FMU's variable table, read at instantiation from resources/vcs_variables.txt
 * (written by fmu_build from the same list as modelDescription.xml): the joints, the
 * capacities, the instantiation token, one row per value reference and the start
 * values.  One binary serves every number of joints: its arrays are sized from this.
 *
 *   vcs-fmu-variables 1
 *   token {...}
 *   n_joints N
 *   buffer_capacity B
 *   envelope_capacity E
 *   variables V
 *   <vr> <name> <first joint> <count> <first start value or -1>    (V rows)
 *   starts S
 *   <value>                                                         (S values, %.17g)
 */
#include "vcs_model.h"

#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define FORMAT_LINE "vcs-fmu-variables"
#define FORMAT_VERSION 1
#define MAX_VARIABLES 1000000

/* The path of the table from a resources folder.  FMI 2 passes a URI: "file:" with an
 * empty or "localhost" authority, its percent escapes decoded (a location that is not a
 * file: URI is taken as a path).  FMI 3 passes a native path: taken as it is, so a folder
 * named "a%20b" stays that. */
static int table_path(const char *resources, int is_uri, char *out, size_t size) {
    const char *s = resources;
    int decode = 0;
    size_t n = 0;
    if (is_uri && strncmp(s, "file:", 5) == 0) {
        decode = 1;
        s += 5;
        if (strncmp(s, "//", 2) == 0) {
            s += 2;
            if (strncmp(s, "localhost", 9) == 0) s += 9;
            if (*s != '/') return -1; /* a remote host */
        }
    }
    for (; *s != '\0'; s++) {
        int c = (unsigned char)*s;
        if (decode && c == '%' && isxdigit((unsigned char)s[1]) &&
            isxdigit((unsigned char)s[2])) {
            char hex[3] = {s[1], s[2], '\0'};
            c = (int)strtol(hex, NULL, 16);
            s += 2;
        }
        if (n + 1 >= size) return -1;
        out[n++] = (char)c;
    }
    if (n > 0 && out[n - 1] != '/' && out[n - 1] != '\\') {
        if (n + 1 >= size) return -1;
        out[n++] = '/';
    }
    if (n + sizeof "vcs_variables.txt" > size) return -1;
    memcpy(out + n, "vcs_variables.txt", sizeof "vcs_variables.txt");
    return 0;
}

/* FNV-1a (64 bits) of the file's bytes after its second line (the token line): what
 * fmu_build.model_description.table_digest computes, its low 48 bits the token's last
 * group, so a table edited after the build no longer matches its model description. */
static uint64_t table_digest(FILE *f) {
    uint64_t h = 0xcbf29ce484222325ULL;
    int c, lines = 0;
    while ((c = fgetc(f)) != EOF) {
        if (lines >= 2) {
            h ^= (uint64_t)(unsigned char)c;
            h *= 0x100000001b3ULL;
        } else if (c == '\n') {
            lines++;
        }
    }
    rewind(f);
    return h;
}

static int expect_key(FILE *f, const char *key, long *value) {
    char word[64];
    return fscanf(f, "%63s %ld", word, value) == 2 && strcmp(word, key) == 0 ? 0 : -1;
}

int vcs_variables_read(const char *resources, int is_uri, VcsAllocFn alloc, VcsFreeFn free_fn,
                       void *mem_env, VcsVariableTable *t, char *err, size_t err_len) {
    char path[4096], word[64];
    long version = 0, n_joints, buffer, envelope, n_vars, n_starts, i;
    FILE *f;
    memset(t, 0, sizeof *t);
    if (resources == NULL || table_path(resources, is_uri, path, sizeof path) != 0) {
        snprintf(err, err_len, "no usable resource location (%s)",
                 resources != NULL ? resources : "null");
        return -1;
    }
    f = fopen(path, "r");
    if (f == NULL) {
        snprintf(err, err_len, "cannot read %s", path);
        return -1;
    }
    t->digest = table_digest(f);
    if (fscanf(f, "%63s %ld", word, &version) != 2 || strcmp(word, FORMAT_LINE) != 0 ||
        version != FORMAT_VERSION ||
        fscanf(f, "%63s %63s", word, t->token) != 2 || strcmp(word, "token") != 0 ||
        expect_key(f, "n_joints", &n_joints) || expect_key(f, "buffer_capacity", &buffer) ||
        expect_key(f, "envelope_capacity", &envelope) || expect_key(f, "variables", &n_vars) ||
        n_joints < 1 || n_joints > 1000 || buffer < 1 || envelope < 0 || n_vars < 1 ||
        n_vars > MAX_VARIABLES) {
        snprintf(err, err_len, "%s: not a variable table of this binary (format %s %d)", path,
                 FORMAT_LINE, FORMAT_VERSION);
        fclose(f);
        return -1;
    }
    t->n_joints = (int32_t)n_joints;
    t->buffer_capacity = (int32_t)buffer;
    t->envelope_capacity = (int32_t)envelope;
    t->n_vars = (int32_t)n_vars;
    t->vars = (VcsVariableInfo *)alloc(mem_env, (size_t)n_vars, sizeof(VcsVariableInfo));
    if (t->vars == NULL) {
        snprintf(err, err_len, "out of memory");
        fclose(f);
        return -1;
    }
    for (i = 0; i < n_vars; i++) {
        VcsVariableInfo *v = &t->vars[i];
        unsigned long vr;
        long first, count, start;
        if (fscanf(f, "%lu %63s %ld %ld %ld", &vr, v->base, &first, &count, &start) != 5 ||
            vr != (unsigned long)i || first < 0 || count < 1 || first + count > n_joints) {
            snprintf(err, err_len, "%s: bad variable row %ld", path, i);
            goto fail;
        }
        v->vr = (uint32_t)vr;
        v->first = (int32_t)first;
        v->count = (int32_t)count;
        v->start = (int32_t)start;
    }
    if (expect_key(f, "starts", &n_starts) || n_starts < 0 || n_starts > MAX_VARIABLES) {
        snprintf(err, err_len, "%s: bad start values", path);
        goto fail;
    }
    t->n_starts = (int32_t)n_starts;
    t->starts = (double *)alloc(mem_env, (size_t)(n_starts > 0 ? n_starts : 1), sizeof(double));
    if (t->starts == NULL) {
        snprintf(err, err_len, "out of memory");
        goto fail;
    }
    for (i = 0; i < n_starts; i++) {
        if (fscanf(f, "%lg", &t->starts[i]) != 1) {
            snprintf(err, err_len, "%s: bad start value %ld", path, i);
            goto fail;
        }
    }
    for (i = 0; i < n_vars; i++) {
        const VcsVariableInfo *v = &t->vars[i];
        if (v->start >= 0 && (long)v->start + v->count > n_starts) {
            snprintf(err, err_len, "%s: start values of %s out of range", path, v->base);
            goto fail;
        }
    }
    fclose(f);
    return 0;
fail:
    fclose(f);
    vcs_variables_free(t, free_fn, mem_env);
    return -1;
}

void vcs_variables_free(VcsVariableTable *t, VcsFreeFn free_fn, void *mem_env) {
    if (t->vars != NULL) free_fn(mem_env, t->vars);
    if (t->starts != NULL) free_fn(mem_env, t->starts);
    t->vars = NULL;
    t->starts = NULL;
}
