/* hal_mps2_lockstep.c - hal.h on QEMU's mps2-an386 (Cortex-M4) in lockstep with a simulator:
 * the same board as hal_mps2.c (UART0 stdout; UART1 host link, UART2 servo bus and RAM storage
 * from mps2_io.c),
 * but the clock is the simulator's, read over UART3 (0x40007000, QEMU's 4th -serial) with the
 * line protocol of docs/hil_clock.md (`nvclock 1`, `wait <seq> <deadline_us>`, `time <seq>
 * <now_us>`). Timer0 is not used: QEMU's guest time depends on how fast the host runs, the
 * simulator's does not. Build: make firmware-qemu-lockstep (build/mps2/nervo-fw-lockstep.elf).
 *
 * While it waits for a `time` line, the port keeps draining the bus and link UARTs into its
 * rings: a CMSDK UART holds one byte, and QEMU hands the next one over only when the guest
 * has read it, so the simulator can see (its socket's send queue empties) that every reply
 * byte it sent before `time` has reached the board before it sends `time`
 * (sim/robot/virtual_robot_qemu.py). That keeps a run repeatable whatever the host's load.
 *
 * A protocol error prints on UART0 and ends QEMU with exit code 4 (semihosting), as the posix
 * port exits 4; the watchdog ends it with code 3, as the posix port does, since a reset would
 * start a new clock hello that the simulator is not expecting. docs/bench_bus.md "QEMU".
 *
 * Clock protocol 2, as the posix port: the IMU is asked for with `imu <seq>` on the same
 * channel and answered with its four values, `none` (the simulated body has none: START then
 * refuses an IMU gait, as a board without one does) or `fail` (docs/hil_clock.md). */
#include <stdio.h>
#include <string.h>

#include "hal.h"
#include "mps2_io.h"

#define UART_STATE(base) NV_MPS2_REG((base) + 0x04u)
#define UART_DATA(base) NV_MPS2_UART_DATA(base)
#define STATE_TX_FULL 0x1u

/* mps2-an386 (QEMU hw/arm/mps2.c): UART3 follows UART2 at the next 4 KiB page */
#define NV_UART3_BASE 0x40007000u
#define CLOCK_UART NV_UART3_BASE
/* the clock UART carries short ASCII lines; its baud is not modelled by QEMU */
#define CLOCK_BAUD 115200u

void nv_semihost_exit(int code);   /* startup_mps2.c */

static uint64_t sim_time_us;
static uint32_t clock_seq;
static int imu_known = -1;   /* -1 not asked yet, 0 none, 1 the simulated body has an IMU */
static uint32_t wd_timeout_us, wd_last_kick_us;
static bool wd_armed;

/* ---- the clock side channel (docs/hil_clock.md) ---- */

static void clock_fail(const char *what)
{
    printf("nervo-fw: lockstep clock: %s\n", what);
    nv_semihost_exit(4);
}

static void clock_send(const char *line)
{
    for (const char *p = line; *p; p++) {
        while (UART_STATE(CLOCK_UART) & STATE_TX_FULL) mps2_drain_uarts();
        UART_DATA(CLOCK_UART) = (uint8_t)*p;
    }
}

/* Decimal digits of v at the end of buf (no printf: newlib-nano has no %llu). */
static char *u64_text(char *end, uint64_t v)
{
    *--end = '\0';
    do {
        *--end = (char)('0' + (int)(v % 10u));
        v /= 10u;
    } while (v != 0u);
    return end;
}

/* One decimal field at *p, then one space or the end; false if it is not one. */
static bool parse_u64(const char **p, uint64_t *out)
{
    const char *s = *p;
    uint64_t v = 0;
    if (*s < '0' || *s > '9') return false;
    while (*s >= '0' && *s <= '9') {
        uint64_t d = (uint64_t)(*s - '0');
        if (v > (UINT64_MAX - d) / 10u) return false;
        v = v * 10u + d;
        s++;
    }
    if (*s == ' ') s++;
    else if (*s != '\0') return false;
    *p = s;
    *out = v;
    return true;
}

/* Blocks for one line from the simulator (without its '\n'), draining the other UARTs. */
static void clock_read_line(char *line, size_t cap)
{
    size_t n = 0;
    for (;;) {
        uint8_t c;
        mps2_drain_uarts();
        if (!nv_uart_getc(CLOCK_UART, &c)) continue;
        if (c == '\n') break;
        if (n + 1 >= cap) clock_fail("line too long from the simulator (docs/hil_clock.md)");
        line[n++] = (char)c;
    }
    line[n] = '\0';
}

/* One signed decimal field at *p (an optional '-'), then one space or the end. */
static bool parse_i64(const char **p, int64_t *out)
{
    const char *s = *p;
    bool neg = *s == '-';
    if (neg) s++;
    uint64_t v;
    if (!parse_u64(&s, &v) || v > (uint64_t)INT64_MAX) return false;
    *p = s;
    *out = neg ? -(int64_t)v : (int64_t)v;
    return true;
}

/* Blocks for one line "time <seq> <now_us>" answering clock_seq, draining the other UARTs. */
static void clock_receive(void)
{
    char line[64];
    clock_read_line(line, sizeof line);
    uint64_t seq, now;
    const char *p = line + 5;
    if (strncmp(line, "time ", 5) != 0 || !parse_u64(&p, &seq) || !parse_u64(&p, &now) ||
        *p != '\0' || p[-1] == ' ')
        clock_fail("bad line from the simulator: expected \"time <seq> <now_us>\"");
    if (seq != clock_seq) clock_fail("the simulator answered another request (sequence mismatch)");
    if (now < sim_time_us) clock_fail("the simulator's time went backwards");
    sim_time_us = now;
}

static void watchdog_check(uint32_t now)
{
    if (wd_armed && (uint32_t)(now - wd_last_kick_us) > wd_timeout_us) {
        printf("nervo-fw: watchdog: the main loop stopped kicking; exiting\n");
        nv_semihost_exit(3);
    }
}

/* ---- hal.h ---- */

bool hal_init(void)
{
    mps2_io_init();
    nv_uart_init(CLOCK_UART, CLOCK_BAUD);
    clock_seq = 0;
    clock_send("nvclock 2\n");
    clock_receive();
    return true;
}

uint32_t hal_time_us(void)
{
    mps2_drain_uarts();
    uint32_t t = (uint32_t)sim_time_us;
    watchdog_check(t);
    return t;
}

void hal_wait_until_us(uint32_t deadline_us)
{
    uint32_t now = hal_time_us();
    int32_t left = (int32_t)(deadline_us - now);
    if (left <= 0) return;
    char line[48], num[24];
    clock_seq++;
    strcpy(line, "wait ");
    strcat(line, u64_text(num + sizeof num, clock_seq));
    strcat(line, " ");
    strcat(line, u64_text(num + sizeof num, sim_time_us + (uint64_t)left));
    strcat(line, "\n");
    clock_send(line);
    clock_receive();
}

void hal_watchdog_start(uint32_t timeout_ms)
{
    wd_armed = false;
    wd_timeout_us = timeout_ms * 1000u;
    wd_last_kick_us = (uint32_t)sim_time_us;
    wd_armed = timeout_ms != 0;
}

void hal_watchdog_kick(void) { wd_last_kick_us = (uint32_t)sim_time_us; }

/* "imu <seq>" and its answer (top of this file; docs/hil_clock.md). Time does not pass.
 * Returns 1 for a reading, 0 for none, -1 for fail. */
static int imu_request(int16_t out_deg16[4])
{
    char line[96], num[24];
    clock_seq++;
    strcpy(line, "imu ");
    strcat(line, u64_text(num + sizeof num, clock_seq));
    strcat(line, "\n");
    clock_send(line);
    clock_read_line(line, sizeof line);
    const char *p = line + 4;
    uint64_t seq;
    if (strncmp(line, "imu ", 4) != 0 || !parse_u64(&p, &seq) || p[-1] != ' ')
        clock_fail("bad line from the simulator: expected \"imu <seq> ...\"");
    if (seq != clock_seq) clock_fail("the simulator answered another request (sequence mismatch)");
    if (strcmp(p, "none") == 0) return 0;
    if (strcmp(p, "fail") == 0) return -1;
    for (int k = 0; k < 4; k++) {
        int64_t v = 0;
        if (!parse_i64(&p, &v) || (k < 3 && p[-1] != ' '))
            clock_fail("bad line from the simulator: expected \"imu <seq> <pitch> <roll> "
                       "<pitch_rate> <roll_rate>\"");
        if (v < INT16_MIN || v > INT16_MAX)
            clock_fail("an IMU value from the simulator is outside -32768..32767");
        out_deg16[k] = (int16_t)v;
    }
    if (*p != '\0' || p[-1] == ' ') clock_fail("bad line from the simulator: extra after the IMU values");
    return 1;
}

bool hal_imu_present(void)
{
    if (imu_known < 0) {
        int16_t v[4];
        imu_known = imu_request(v) != 0;
    }
    return imu_known == 1;
}

bool hal_imu_read(int16_t out_deg16[4])
{
    if (imu_known == 0) return false;
    int r = imu_request(out_deg16);
    if (r == 0) imu_known = 0;
    return r == 1;
}
