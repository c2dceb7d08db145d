/* hal_posix.c - hal.h on a PC, for hardware-in-the-loop: the servo bus and the host link are
 * file descriptors (ptys, sockets, a USB serial adapter), the storage is a file, and the clock
 * is either CLOCK_MONOTONIC or, in lockstep, the simulator's (docs/hil_clock.md): then
 * hal_wait_until_us() asks the simulator to advance to the deadline and blocks until it says
 * the time has come, so no run depends on how fast this machine is. */
#include "hal_posix.h"

#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "hal.h"

static hal_posix_config_t cfg = {.bus_fd = -1, .link_rfd = 0, .link_wfd = 1, .clock_fd = -1,
                                 .storage_path = "nervo-storage.bin", .storage_bytes = 65536};
static int storage_fd = -1;
static char error_text[200];

/* clock: realtime origin, or the simulator's time */
static struct timespec t0;
static uint64_t sim_time_us;
static uint32_t clock_seq;
static int imu_known = -1;   /* -1 not asked yet, 0 none, 1 the simulated body has an IMU */

/* watchdog, checked against this port's clock on every call that can wait */
static uint32_t wd_timeout_us;
static uint32_t wd_last_kick_us;
static bool wd_armed;

void hal_posix_configure(const hal_posix_config_t *c) { cfg = *c; }
const char *hal_posix_error(void) { return error_text; }

static void set_nonblocking_raw(int fd)
{
    if (fd < 0) return;
    int fl = fcntl(fd, F_GETFL);
    if (fl >= 0) (void)fcntl(fd, F_SETFL, fl | O_NONBLOCK);
    struct termios tio;
    if (isatty(fd) && tcgetattr(fd, &tio) == 0) {
        cfmakeraw(&tio);   /* a pty must not echo, translate CR/LF or buffer lines */
        (void)tcsetattr(fd, TCSANOW, &tio);
    }
}

/* ---- lockstep clock side channel (docs/hil_clock.md) ---- */

static void clock_fail(const char *what)
{
    fprintf(stderr, "nervo-fw: lockstep clock: %s\n", what);
    exit(4);
}

static void clock_send(const char *line)
{
    size_t n = strlen(line), done = 0;
    while (done < n) {
        ssize_t w = write(cfg.clock_fd, line + done, n - done);
        if (w < 0 && errno == EINTR) continue;
        if (w <= 0) {
            /* closed while we write is the same end of the run as closed while we read
             * (docs/hil_clock.md): exit 0, not the protocol-error code */
            fprintf(stderr, "nervo-fw: the simulator closed the clock channel: exiting\n");
            exit(0);
        }
        done += (size_t)w;
    }
}

/* One line from the simulator, without its '\n'. */
static void clock_read_line(char *line, size_t cap)
{
    size_t n = 0;
    for (;;) {
        char c;
        ssize_t r = read(cfg.clock_fd, &c, 1);
        if (r < 0 && errno == EINTR) continue;
        if (r < 0 && errno == EAGAIN) {
            struct pollfd p = {.fd = cfg.clock_fd, .events = POLLIN};
            (void)poll(&p, 1, -1);
            continue;
        }
        if (r <= 0) {
            fprintf(stderr, "nervo-fw: the simulator closed the clock channel: exiting\n");
            exit(0);
        }
        if (c == '\n') break;
        if (n + 1 >= cap) clock_fail("line too long from the simulator (docs/hil_clock.md)");
        line[n++] = c;
    }
    line[n] = '\0';
}

/* One line "time <seq> <now_us>" with seq == clock_seq. */
static void clock_receive(void)
{
    char line[96];
    clock_read_line(line, sizeof line);
    unsigned long seq;
    unsigned long long now;
    char extra;
    if (sscanf(line, "time %lu %llu %c", &seq, &now, &extra) != 2)
        clock_fail("bad line from the simulator: expected \"time <seq> <now_us>\"");
    if (seq != clock_seq) clock_fail("the simulator answered another request (sequence mismatch)");
    if (now < sim_time_us) clock_fail("the simulator's time went backwards");
    sim_time_us = now;
}

/* The IMU over the clock channel (protocol 2): "imu <seq>" asks, the simulator answers
 * "imu <seq> <pitch> <roll> <pitch_rate> <roll_rate>" (BNO055 units), "imu <seq> none" (the
 * body has no IMU) or "imu <seq> fail" (this read failed). Time does not pass. Returns 1 for a
 * reading, 0 for none, -1 for fail. */
static int imu_request(int16_t out_deg16[4])
{
    char line[128];
    clock_seq++;
    snprintf(line, sizeof line, "imu %" PRIu32 "\n", clock_seq);
    clock_send(line);
    clock_read_line(line, sizeof line);
    unsigned long seq;
    long v[4];
    char word[8], extra;
    int k = sscanf(line, "imu %lu %ld %ld %ld %ld %c", &seq, &v[0], &v[1], &v[2], &v[3], &extra);
    if (k == 5) {
        if (seq != clock_seq) clock_fail("the simulator answered another request (sequence mismatch)");
        for (int i = 0; i < 4; i++) {
            if (v[i] < INT16_MIN || v[i] > INT16_MAX)
                clock_fail("an IMU value from the simulator is outside -32768..32767");
            out_deg16[i] = (int16_t)v[i];
        }
        return 1;
    }
    if (sscanf(line, "imu %lu %7s %c", &seq, word, &extra) == 2 &&
        (strcmp(word, "none") == 0 || strcmp(word, "fail") == 0)) {
        if (seq != clock_seq) clock_fail("the simulator answered another request (sequence mismatch)");
        return word[0] == 'n' ? 0 : -1;
    }
    clock_fail("bad line from the simulator: expected \"imu <seq> <pitch> <roll> <pitch_rate> "
               "<roll_rate>\", \"imu <seq> none\" or \"imu <seq> fail\"");
    return -1;
}

static void watchdog_check(uint32_t now)
{
    if (wd_armed && (uint32_t)(now - wd_last_kick_us) > wd_timeout_us) {
        fprintf(stderr, "nervo-fw: watchdog: no kick for %" PRIu32 " ms: the main loop hung; exiting\n",
                (uint32_t)(now - wd_last_kick_us) / 1000u);
        exit(3);
    }
}

/* ---- hal.h ---- */

bool hal_init(void)
{
    clock_gettime(CLOCK_MONOTONIC, &t0);
    storage_fd = open(cfg.storage_path, O_RDWR | O_CREAT, 0644);
    if (storage_fd < 0) {
        snprintf(error_text, sizeof error_text, "cannot open storage file %s: %s",
                 cfg.storage_path, strerror(errno));
        return false;
    }
    struct stat st;
    if (fstat(storage_fd, &st) == 0 && (uint64_t)st.st_size < cfg.storage_bytes) {
        /* a new (or short) file reads as erased flash: 0xFF */
        uint8_t ff[256];
        memset(ff, 0xFF, sizeof ff);
        for (off_t off = st.st_size; off < (off_t)cfg.storage_bytes; off += (off_t)sizeof ff) {
            size_t n = (size_t)((off_t)cfg.storage_bytes - off);
            if (n > sizeof ff) n = sizeof ff;
            if (pwrite(storage_fd, ff, n, off) != (ssize_t)n) {
                snprintf(error_text, sizeof error_text, "cannot extend storage file %s: %s",
                         cfg.storage_path, strerror(errno));
                return false;
            }
        }
    }
    set_nonblocking_raw(cfg.bus_fd);
    set_nonblocking_raw(cfg.link_rfd);
    if (cfg.link_wfd != cfg.link_rfd) set_nonblocking_raw(cfg.link_wfd);
    if (cfg.clock_fd >= 0) {
        clock_seq = 0;
        clock_send("nvclock 2\n");
        clock_receive();
    }
    return true;
}

uint32_t hal_time_us(void)
{
    uint32_t now;
    if (cfg.clock_fd >= 0) {
        now = (uint32_t)sim_time_us;
    } else {
        struct timespec t;
        clock_gettime(CLOCK_MONOTONIC, &t);
        int64_t us = (int64_t)(t.tv_sec - t0.tv_sec) * 1000000 + (t.tv_nsec - t0.tv_nsec) / 1000;
        now = (uint32_t)us;
    }
    watchdog_check(now);
    return now;
}

void hal_wait_until_us(uint32_t deadline_us)
{
    uint32_t now = hal_time_us();
    int32_t left = (int32_t)(deadline_us - now);
    if (left <= 0) return;
    if (cfg.clock_fd >= 0) {
        char line[64];
        clock_seq++;
        snprintf(line, sizeof line, "wait %" PRIu32 " %" PRIu64 "\n", clock_seq,
                 sim_time_us + (uint64_t)left);
        clock_send(line);
        clock_receive();
        return;
    }
    struct timespec d = {.tv_sec = left / 1000000, .tv_nsec = (long)(left % 1000000) * 1000};
    while (nanosleep(&d, &d) != 0 && errno == EINTR) {
    }
}

bool hal_bus_set_baud(uint32_t baud)
{
    /* a pty or a socket has no baud rate; a real adapter would be set with termios2 here */
    (void)baud;
    return true;
}

void hal_bus_write(const uint8_t *data, size_t len)
{
    size_t done = 0;
    while (cfg.bus_fd >= 0 && done < len) {
        ssize_t w = write(cfg.bus_fd, data + done, len - done);
        if (w > 0) {
            done += (size_t)w;
        } else if (w < 0 && (errno == EAGAIN || errno == EINTR)) {
            struct pollfd p = {.fd = cfg.bus_fd, .events = POLLOUT};
            (void)poll(&p, 1, 10);
        } else {
            return;   /* the bus is gone: the loop will see servos that do not answer */
        }
    }
}

size_t hal_bus_read(uint8_t *buf, size_t cap)
{
    if (cfg.bus_fd < 0) return 0;
    ssize_t r = read(cfg.bus_fd, buf, cap);
    return r > 0 ? (size_t)r : 0u;
}

size_t hal_link_write(const uint8_t *data, size_t len)
{
    if (cfg.link_wfd < 0) return len;
    ssize_t w = write(cfg.link_wfd, data, len);
    if (w >= 0) return (size_t)w;
    if (errno == EAGAIN || errno == EINTR) return 0;
    return len;   /* no host on the other end (EIO on a pty, EPIPE): drop, do not stall */
}

size_t hal_link_read(uint8_t *buf, size_t cap)
{
    if (cfg.link_rfd < 0) return 0;
    ssize_t r = read(cfg.link_rfd, buf, cap);
    return r > 0 ? (size_t)r : 0u;
}

uint32_t hal_storage_size(void) { return cfg.storage_bytes; }

bool hal_storage_read(uint32_t offset, uint8_t *buf, size_t len)
{
    if (offset > cfg.storage_bytes || len > cfg.storage_bytes - offset) return false;
    return pread(storage_fd, buf, len, (off_t)offset) == (ssize_t)len;
}

bool hal_storage_write(uint32_t offset, const uint8_t *data, size_t len)
{
    if (offset > cfg.storage_bytes || len > cfg.storage_bytes - offset) return false;
    /* in the kernel's page cache when pwrite returns: survives the process, as a board's
     * storage survives a reset (not a host power cut: there is no fsync per byte) */
    return pwrite(storage_fd, data, len, (off_t)offset) == (ssize_t)len;
}

void hal_watchdog_start(uint32_t timeout_ms)
{
    wd_armed = false;
    wd_timeout_us = timeout_ms * 1000u;
    wd_last_kick_us = hal_time_us();
    wd_armed = timeout_ms != 0;
}

void hal_watchdog_kick(void)
{
    wd_armed = false;   /* reading the clock must not fire the dog we are kicking */
    wd_last_kick_us = hal_time_us();
    wd_armed = wd_timeout_us != 0;
}

/* Without a clock channel there is no simulator, and a PC has no IMU of its own. */
bool hal_imu_present(void)
{
    if (cfg.clock_fd < 0) return false;
    if (imu_known < 0) {
        int16_t v[4];
        imu_known = imu_request(v) != 0;
    }
    return imu_known == 1;
}

bool hal_imu_read(int16_t out_deg16[4])
{
    if (cfg.clock_fd < 0 || imu_known == 0) return false;
    int r = imu_request(out_deg16);
    if (r == 0) imu_known = 0;
    return r == 1;
}

const char *hal_board_name(void) { return "posix"; }
