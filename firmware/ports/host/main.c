/* The host port: the firmware core as a Linux process. It speaks the board protocol on a
 * pseudo-terminal (--pty: prints "pty /dev/pts/N" on stdout, open it as a serial URL) or on
 * stdin/stdout (the default; a launcher may pass a pty master as both), and its analog side is answered by the simulated chip through the
 * analog bridge (firmware/BRIDGE.md) on a TCP socket (--bridge PORT or NF_BRIDGE_PORT) or an
 * inherited connected socket (--bridge-fd FD).
 *
 * Time is virtual like the qemu-mps2 port's: the monotonic clock plus an offset that jumps to
 * each pulse-timer deadline, so pulse widths are exact and a 1 s pulse costs no wall time,
 * while host silence (the watchdog) is measured on the real clock. */
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "analog_board.h"
#include "analog_bridge.h"
#include "hal.h"
#include "nf_core.h"

static int link_in = -1;  /* host protocol, read side */
static int link_out = -1; /* host protocol, write side */
static int bridge_fd = -1;
static uint64_t boot_ns;
static uint64_t virt_ns;
static int timer_armed;
static uint64_t timer_deadline;
static volatile sig_atomic_t stop_requested;

static void bridge_flush(void);

#ifdef NF_HOST_LIBRARY
/* Library build (libnf_host.so): the analog bridge runs in the caller's process and is
 * reached by a function call instead of a socket; see nf_host_run() below. */
typedef size_t (*nf_host_exchange_fn)(const uint8_t *out, size_t out_len, uint8_t *in,
                                      size_t in_cap);
static nf_host_exchange_fn exchange;
#endif

static void die(const char *what)
{
    fprintf(stderr, "error: %s: %s\n", what, strerror(errno));
    exit(2);
}

/* ----- time ------------------------------------------------------------------------------ */
static uint64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

/* Held still from the moment a gate is about to be driven until the core's operation is
 * over (as on qemu-mps2): a pulse then lasts exactly its width in virtual time, however long
 * the process takes between the switch edges (without it a loaded machine made 100 us pulses
 * 0.5-2.5 us short). */
static int clock_held;
static uint64_t held_ns;

uint64_t hal_time_ns(void)
{
    return clock_held ? held_ns : mono_ns() - boot_ns + virt_ns;
}

void nf_port_hold_clock(void)
{
    if (!clock_held) {
        held_ns = hal_time_ns();
        clock_held = 1;
    }
}

/* Real time runs again, from where it stood, once no operation is in flight. */
static void release_clock(void)
{
    if (clock_held && !nf_core_busy()) {
        uint64_t now = mono_ns() - boot_ns + virt_ns;
        clock_held = 0;
        if (now > held_ns) {
            boot_ns += now - held_ns; /* the held time did not pass */
        } else {
            virt_ns += held_ns - now;
        }
    }
}

void hal_delay_ns(uint64_t ns)
{
    virt_ns += ns; /* simulated TIAs settle in simulated time */
    held_ns += clock_held ? ns : 0u;
}

void hal_idle_ns(uint64_t ns)
{
    nf_bridge_skip_ns(ns);
}

uint8_t hal_capabilities(void)
{
    return NF_CAP_VIRTUAL_TIME;
}

void hal_timer_start_ns(uint64_t ns)
{
    timer_deadline = hal_time_ns() + ns;
    timer_armed = 1;
}

void hal_timer_cancel(void)
{
    timer_armed = 0;
}

void hal_wdt_kick(void)
{
    /* no MCU watchdog in a process; the core's host watchdog still runs */
}

/* ----- byte streams ---------------------------------------------------------------------- */
static void write_all(int fd, const uint8_t *buf, size_t n, const char *what)
{
    while (n > 0) {
        ssize_t w = write(fd, buf, n);
        if (w < 0) {
            if (errno == EINTR) {
                continue;
            }
            if (errno == EAGAIN) {
                struct pollfd p = {fd, POLLOUT, 0};
                poll(&p, 1, 100);
                continue;
            }
            die(what);
        }
        buf += w;
        n -= (size_t)w;
    }
}

/* Like a UART, the link never holds the firmware up: a host that stops reading loses bytes
 * (and retries), while pulses, the watchdog and the gates keep running. */
static unsigned long link_bytes_dropped;
static int link_congested; /* the last write gave up: drop at once until one goes through */

void hal_uart_write(const uint8_t *buf, size_t n)
{
    bridge_flush(); /* the gates' state reaches the physics before the host hears back */
    uint64_t give_up = mono_ns() + (link_congested ? 0u : 20000000ull);
    while (n > 0) {
        ssize_t w = write(link_out, buf, n);
        if (w > 0) {
            buf += w;
            n -= (size_t)w;
            continue;
        }
        if (w < 0 && errno == EINTR) {
            continue;
        }
        if (w < 0 && errno != EAGAIN && errno != EIO) {
            die("host link write");
        }
        if (mono_ns() >= give_up) {
            link_bytes_dropped += n;
            link_congested = 1;
            return;
        }
        struct pollfd p = {link_out, POLLOUT, 0};
        poll(&p, 1, 5);
    }
    link_congested = 0;
}

/* Posted bridge writes (DAC codes, switch edges) are collected and sent in one write when
 * the firmware next waits for an answer or goes idle: one syscall per frame, not forty. The
 * order of the stream is unchanged and every frame carries its own time stamp. */
static uint8_t bridge_out[64 * 1024]; /* > any single bridge frame (u16 length) */
static size_t bridge_out_len;

static uint8_t bridge_in[4096];
static size_t bridge_in_pos, bridge_in_len;

static void bridge_flush(void)
{
    if (!bridge_out_len) {
        return;
    }
#ifdef NF_HOST_LIBRARY
    if (exchange) {
        if (bridge_in_pos == bridge_in_len) {
            bridge_in_pos = bridge_in_len = 0;
        }
        bridge_in_len += exchange(bridge_out, bridge_out_len, bridge_in + bridge_in_len,
                                  sizeof bridge_in - bridge_in_len);
        bridge_out_len = 0;
        return;
    }
#endif
    write_all(bridge_fd, bridge_out, bridge_out_len, "analog bridge write");
    bridge_out_len = 0;
}

void nf_bridge_port_write(const uint8_t *buf, uint16_t n)
{
    if (bridge_out_len + n > sizeof bridge_out) {
        bridge_flush();
    }
    memcpy(bridge_out + bridge_out_len, buf, n);
    bridge_out_len += n;
}

/* Answers are read in whole chunks and handed out from a buffer (bridge_in, above): the
 * bridge client asks for a header, then byte by byte, and one read() per byte would
 * dominate a frame's cost. */

int nf_bridge_port_read(uint8_t *buf, uint16_t n)
{
    bridge_flush();
#ifdef NF_HOST_LIBRARY
    if (exchange) {
        /* the bridge answered everything it was sent during the flush */
        if (bridge_in_len - bridge_in_pos < n) {
            return -1;
        }
        memcpy(buf, bridge_in + bridge_in_pos, n);
        bridge_in_pos += n;
        return 0;
    }
#endif
    int64_t deadline_ms = -1;
    while (n > 0) {
        if (bridge_in_pos == bridge_in_len) {
            struct timespec ts;
            clock_gettime(CLOCK_MONOTONIC, &ts);
            int64_t now_ms = (int64_t)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
            if (deadline_ms < 0) {
                deadline_ms = now_ms + (int64_t)(NF_BRIDGE_TIMEOUT_NS / 1000000u);
            }
            if (now_ms >= deadline_ms) {
                return -1;
            }
            struct pollfd pfd = {bridge_fd, POLLIN, 0};
            int ready = poll(&pfd, 1, (int)(deadline_ms - now_ms));
            if (ready == 0 || (ready < 0 && errno == EINTR)) {
                continue;
            }
            ssize_t r = read(bridge_fd, bridge_in, sizeof bridge_in);
            if (r == 0) {
                fprintf(stderr, "error: the analog bridge closed the connection\n");
                exit(2);
            }
            if (r < 0) {
                if (errno == EINTR) {
                    continue;
                }
                die("analog bridge read");
            }
            bridge_in_pos = 0;
            bridge_in_len = (size_t)r;
        }
        size_t take = bridge_in_len - bridge_in_pos;
        if (take > n) {
            take = n;
        }
        memcpy(buf, bridge_in + bridge_in_pos, take);
        bridge_in_pos += take;
        buf += take;
        n = (uint16_t)(n - take);
    }
    return 0;
}

uint64_t nf_bridge_port_time_ns(void)
{
    return hal_time_ns();
}

static int connect_bridge(const char *port_text)
{
    char *end = NULL;
    long port = strtol(port_text, &end, 10);
    if (!end || *end || port <= 0 || port > 65535) {
        fprintf(stderr, "error: bridge port must be a number 1..65535, got '%s'\n", port_text);
        exit(2);
    }
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    if (fd < 0) {
        die("socket");
    }
    struct sockaddr_in addr;
    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_port = htons((uint16_t)port);
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (connect(fd, (struct sockaddr *)&addr, sizeof addr) != 0) {
        fprintf(stderr, "error: cannot reach the analog bridge on 127.0.0.1:%ld: %s\n", port,
                strerror(errno));
        exit(2);
    }
    int one = 1;
    setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one); /* edges are tiny writes */
    return fd;
}

static int open_pty(void)
{
    int master = posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0 || grantpt(master) != 0 || unlockpt(master) != 0) {
        die("pseudo-terminal");
    }
    const char *name = ptsname(master);
    if (!name) {
        die("ptsname");
    }
    /* Hold the slave open ourselves, raw: the line discipline must not echo or translate
     * bytes, and a client closing its end must not hang up the master. */
    int slave = open(name, O_RDWR | O_NOCTTY);
    if (slave < 0) {
        die("open pty slave");
    }
    struct termios t;
    if (tcgetattr(slave, &t) == 0) {
        cfmakeraw(&t);
        tcsetattr(slave, TCSANOW, &t);
    }
    printf("pty %s\n", name);
    fflush(stdout);
    return master;
}

static void on_signal(int sig)
{
    (void)sig;
    stop_requested = 1;
}

static void usage(void)
{
    fprintf(stderr,
            "usage: nf_host [--pty | --stdio] [--bridge PORT | --bridge-fd FD]\n"
            "  --pty          serve the board protocol on a new pseudo-terminal (path on stdout)\n"
            "  --stdio        serve it on stdin/stdout (the default; stdin may be a pty master)\n"
            "  --bridge PORT  analog bridge on 127.0.0.1:PORT (default: $NF_BRIDGE_PORT)\n"
            "  --bridge-fd FD analog bridge on an inherited connected socket (a launcher's\n"
            "                 socketpair: no TCP stack between the firmware and the bridge)\n");
}

static int host_main(int argc, char **argv)
{
    int use_pty = 0;
    const char *bridge_port = getenv("NF_BRIDGE_PORT");
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--pty")) {
            use_pty = 1;
        } else if (!strcmp(argv[i], "--stdio")) {
            use_pty = 0;
        } else if (!strcmp(argv[i], "--bridge") && i + 1 < argc) {
            bridge_port = argv[++i];
        } else if (!strcmp(argv[i], "--bridge-fd") && i + 1 < argc) {
            char *end = NULL;
            long fd = strtol(argv[++i], &end, 10);
            if (!end || *end || fd < 0) {
                fprintf(stderr, "error: --bridge-fd needs a descriptor number\n");
                return 2;
            }
            bridge_fd = (int)fd;
        } else if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            usage();
            return 0;
        } else {
            fprintf(stderr, "error: unknown argument '%s'\n", argv[i]);
            usage();
            return 2;
        }
    }
#ifdef NF_HOST_LIBRARY
    const int in_process = exchange != NULL;
#else
    const int in_process = 0;
#endif
    if (!in_process && bridge_fd < 0 && (!bridge_port || !*bridge_port)) {
        fprintf(stderr, "error: no analog bridge: pass --bridge PORT or set NF_BRIDGE_PORT "
                        "(python -m neuroflow_hil.firmware.bridge prints its port)\n");
        return 2;
    }
    signal(SIGPIPE, SIG_IGN);
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGHUP, &sa, NULL);

    boot_ns = mono_ns();
    if (!in_process && bridge_fd < 0) {
        bridge_fd = connect_bridge(bridge_port);
    }
    uint8_t channels = 0;
    if (nf_bridge_hello(&channels) != 0) {
        fprintf(stderr, "error: the analog bridge did not answer HELLO (version mismatch?)\n");
        return 2;
    }
    if (channels != NF_BOARD_CHANNELS) {
        fprintf(stderr, "error: the analog bridge models %u channels, this firmware's board "
                        "(%s) has %u\n", channels, NF_BOARD_NAME, (unsigned)NF_BOARD_CHANNELS);
        return 2;
    }
    nf_board_init();
    if (use_pty) {
        link_in = link_out = open_pty();
    } else {
        link_in = STDIN_FILENO;
        link_out = STDOUT_FILENO;
    }
    int fl = fcntl(link_out, F_GETFL);
    if (fl >= 0) {
        fcntl(link_out, F_SETFL, fl | O_NONBLOCK);
    }
    nf_core_init();

    uint8_t chunk[4096];
    while (!stop_requested) {
        int wait_ms = timer_armed ? 0 : 1; /* 1 ms: the watchdog's resolution */
        struct pollfd p = {link_in, POLLIN, 0};
        int ready = poll(&p, 1, wait_ms);
        if (ready < 0 && errno != EINTR) {
            die("poll");
        }
        if (ready > 0 && (p.revents & (POLLIN | POLLHUP | POLLERR))) {
            ssize_t n = read(link_in, chunk, sizeof chunk);
            if (n > 0) {
                nf_core_rx(chunk, (size_t)n);
            } else if (!use_pty && (n == 0 || (n < 0 && errno == EIO))) {
                break; /* stdin closed, or the pty's last user hung up: the host is gone */
            } else if (n < 0 && errno != EAGAIN && errno != EINTR && errno != EIO) {
                die("host link read");
            }
        }
        if (timer_armed) {
            uint64_t now = hal_time_ns();
            if (timer_deadline > now) {
                virt_ns += timer_deadline - now; /* virtual time: jump to the deadline */
                held_ns += clock_held ? timer_deadline - now : 0u;
            }
            timer_armed = 0;
            nf_core_timer_expired();
        }
        if (!nf_core_busy()) {
            nf_bridge_poll(); /* a stream that lost step during an operation */
        }
        release_clock();
        nf_core_poll();
        bridge_flush();
    }
    nf_core_safe();
    bridge_flush();
    if (link_bytes_dropped) {
        fprintf(stderr, "host link: %lu reply bytes dropped (the host stopped reading)\n",
                link_bytes_dropped);
    }
    return 0;
}

#ifdef NF_HOST_LIBRARY
/* The host port with its analog bridge in the caller's process: `exchange` gets the bridge
 * frames the firmware has posted (firmware/BRIDGE.md) and writes the answers to `in`, as the
 * bridge would send them on its socket; argv as for the program (--pty / --stdio). One
 * function call per frame instead of two hand-overs between processes. */
int nf_host_run(int argc, char **argv, nf_host_exchange_fn fn)
{
    exchange = fn;
    return host_main(argc, argv);
}
#else
int main(int argc, char **argv)
{
    return host_main(argc, argv);
}
#endif
