/* Keeps every socket of a process it is preloaded into on loopback: a bind() to the wildcard address
 * (0.0.0.0 or ::) becomes a bind() to 127.0.0.1 or ::1.  Why: ArduPilot's SITL opens its MAVLink TCP
 * servers (5760 + 10 N ...) and its RC-input UDP port (5501 + 10 N) on every address, and nothing a
 * test opens may listen beyond this machine.  Built by tests/support/sitl_harness.py with the machine's gcc:
 *     gcc -shared -fPIC -O2 -o loopback_shim.so loopback_shim.c -ldl
 * and used as LD_PRELOAD=.../loopback_shim.so (the SITL builds are dynamically linked against libc). */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <netinet/in.h>
#include <string.h>
#include <sys/socket.h>

int bind(int fd, const struct sockaddr *addr, socklen_t len)
{
    static int (*real_bind)(int, const struct sockaddr *, socklen_t);
    if (!real_bind)
        real_bind = (int (*)(int, const struct sockaddr *, socklen_t))dlsym(RTLD_NEXT, "bind");
    if (addr && addr->sa_family == AF_INET && len >= (socklen_t)sizeof(struct sockaddr_in)) {
        struct sockaddr_in sin;
        memcpy(&sin, addr, sizeof sin);
        if (sin.sin_addr.s_addr == htonl(INADDR_ANY)) {
            sin.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
            return real_bind(fd, (const struct sockaddr *)&sin, sizeof sin);
        }
    } else if (addr && addr->sa_family == AF_INET6 && len >= (socklen_t)sizeof(struct sockaddr_in6)) {
        struct sockaddr_in6 sin6;
        memcpy(&sin6, addr, sizeof sin6);
        if (IN6_IS_ADDR_UNSPECIFIED(&sin6.sin6_addr)) {
            sin6.sin6_addr = in6addr_loopback;
            return real_bind(fd, (const struct sockaddr *)&sin6, sizeof sin6);
        }
    }
    return real_bind(fd, addr, len);
}
