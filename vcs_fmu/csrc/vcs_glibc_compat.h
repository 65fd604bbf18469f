/*
 * Binds the libm functions whose default version is newer than glibc 2.28 to their
 * older versions, so the FMU's binary loads on hosts as old as manylinux_2_28
 * (RHEL 8, Ubuntu 18.04) and on any newer one.  Force-included (gcc/clang
 * -include) into every source of an FMU built on Linux with glibc.
 *
 * exp, exp2, log, log2 and pow got a new default version at GLIBC_2.29 that only drops the SVID
 * error-handling wrapper: the older versions return the same bits (exp and pow
 * checked on glibc 2.35 over 2e7 arguments each).  hypot (GLIBC_2.35) is not used (see c_abs in
 * vcs_lowpass.c).  tests/test_fmu_portability.py reads the binary's symbol versions.
 */
#ifndef VCS_GLIBC_COMPAT_H
#define VCS_GLIBC_COMPAT_H

#if defined(__linux__)
#include <math.h> /* defines __GLIBC__ on glibc systems */
#if defined(__GLIBC__)
#if defined(__x86_64__)
#define VCS_GLIBC_BASE "GLIBC_2.2.5"
#elif defined(__aarch64__)
#define VCS_GLIBC_BASE "GLIBC_2.17"
#elif defined(__i386__)
#define VCS_GLIBC_BASE "GLIBC_2.0"
#endif
#ifdef VCS_GLIBC_BASE
__asm__(".symver exp,exp@" VCS_GLIBC_BASE);
__asm__(".symver pow,pow@" VCS_GLIBC_BASE);
__asm__(".symver log,log@" VCS_GLIBC_BASE);
__asm__(".symver exp2,exp2@" VCS_GLIBC_BASE);
__asm__(".symver log2,log2@" VCS_GLIBC_BASE);
#endif
#endif
#endif

#endif /* VCS_GLIBC_COMPAT_H */
