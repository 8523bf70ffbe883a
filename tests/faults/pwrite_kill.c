/* LD_PRELOAD shim for the kill tests: once armed with faults_arm(n), the process kills
 * itself (SIGKILL) just before its n-th pwrite from then on, i.e. inside an HDF5 flush,
 * between two of the system calls that write the file. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <signal.h>
#include <sys/types.h>
#include <unistd.h>

static long remaining = -1; /* < 0: disarmed */
static long seen = 0;       /* pwrites since the last faults_arm / faults_count reset */

void faults_arm(long n) { remaining = n; seen = 0; }
void faults_disarm(void) { remaining = -1; }
long faults_count(void) { return seen; }

static void tick(void) {
    seen++;
    if (remaining > 0 && --remaining == 0) kill(getpid(), SIGKILL);
}

ssize_t pwrite(int fd, const void *buf, size_t n, off_t off) {
    static ssize_t (*real)(int, const void *, size_t, off_t);
    if (!real) real = dlsym(RTLD_NEXT, "pwrite");
    tick();
    return real(fd, buf, n, off);
}

ssize_t pwrite64(int fd, const void *buf, size_t n, off_t off) {
    static ssize_t (*real)(int, const void *, size_t, off_t);
    if (!real) real = dlsym(RTLD_NEXT, "pwrite64");
    tick();
    return real(fd, buf, n, off);
}
