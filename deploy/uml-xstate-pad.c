/* LD_PRELOAD shim for user-mode Linux on hosts with a large XSAVE area (AMX: 11008 bytes).
 * UML sets a process's FPU state with PTRACE_SETREGSET(NT_X86_XSTATE) from a buffer sized for
 * older CPUs; the host kernel refuses any length but its own (EFAULT), and init dies of SIGSEGV.
 * A short write is padded here to the host's size with the rest of the task's current state. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <elf.h>
#include <stdarg.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/types.h>
#include <sys/uio.h>

typedef long (*ptrace_fn)(int, pid_t, void *, void *);

long ptrace(enum __ptrace_request request, ...) {
    va_list ap;
    va_start(ap, request);
    pid_t pid = va_arg(ap, pid_t);
    void *addr = va_arg(ap, void *);
    void *data = va_arg(ap, void *);
    va_end(ap);
    static ptrace_fn real;
    if (!real) real = (ptrace_fn)dlsym(RTLD_NEXT, "ptrace");
    /* The host's size, learnt at the first write: UML writes the FPU state at every switch to a
     * guest process, so where its buffer is already that size the write goes straight through. */
    static size_t host_size;
    if (request == PTRACE_SETREGSET && (long)addr == NT_X86_XSTATE && data) {
        static __thread unsigned char full[65536] __attribute__((aligned(64)));
        struct iovec *iov = data;
        struct iovec whole = {full, sizeof full};
        if ((host_size == 0 || iov->iov_len < host_size)
            && real(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &whole) == 0) {
            host_size = whole.iov_len;
            if (iov->iov_len < host_size) {
                memcpy(full, iov->iov_base, iov->iov_len);
                return real(request, pid, addr, &whole);
            }
        }
    }
    return real(request, pid, addr, data);
}
