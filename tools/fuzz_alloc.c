/* Counting allocator for the FMU fuzzer (tools/fmu_fuzz.py): linked into a fuzz build
 * with -Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc,--wrap=free, so every block the
 * FMU's own code allocates is counted, and a leak is a nonzero vcs_fuzz_live_blocks()
 * once every instance is freed. vcs_fuzz_calloc / vcs_fuzz_free are the FMI 2 memory
 * callbacks the fuzzer passes, counted the same way. */
#include <stddef.h>

#define VCS_FUZZ_API __attribute__((visibility("default")))

void *__real_malloc(size_t size);
void *__real_calloc(size_t n, size_t size);
void *__real_realloc(void *p, size_t size);
void __real_free(void *p);

static long live_blocks;

void *__wrap_malloc(size_t size) {
    void *p = __real_malloc(size);
    if (p != NULL) live_blocks++;
    return p;
}

void *__wrap_calloc(size_t n, size_t size) {
    void *p = __real_calloc(n, size);
    if (p != NULL) live_blocks++;
    return p;
}

void *__wrap_realloc(void *p, size_t size) {
    void *q = __real_realloc(p, size);
    if (p == NULL && q != NULL) live_blocks++;
    return q;
}

void __wrap_free(void *p) {
    if (p != NULL) live_blocks--;
    __real_free(p);
}

VCS_FUZZ_API void *vcs_fuzz_calloc(size_t n, size_t size) { return __wrap_calloc(n, size); }
VCS_FUZZ_API void vcs_fuzz_free(void *p) { __wrap_free(p); }
VCS_FUZZ_API long vcs_fuzz_live_blocks(void) { return live_blocks; }
