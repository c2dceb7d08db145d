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
 * (sim/virtual_robot_qemu.py). That keeps a run repeatable whatever the host's load.
 *
 * A protocol error prints on UART0 and ends QEMU with exit code 4 (semihosting), as the posix
 * port exits 4; the watchdog ends it with code 3, as the posix port does, since a reset would
 * start a new clock hello that the simulator is not expecting. docs/bench_bus.md "QEMU".
 *
 * This port speaks clock protocol 1 (no `imu` lines): hal_imu_present() is false, so the QEMU
 * image refuses a gait that reads the IMU at START, as a board without one does. The posix port
 * speaks protocol 2 and reads the simulated IMU (docs/hil_clock.md). */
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

/* Blocks for one line "time <seq> <now_us>" answering clock_seq, draining the other UARTs. */
static void clock_receive(void)
{
    char line[64];
    size_t n = 0;
    for (;;) {
        uint8_t c;
        mps2_drain_uarts();
        if (!nv_uart_getc(CLOCK_UART, &c)) continue;
        if (c == '\n') break;
        if (n + 1 >= sizeof line) clock_fail("line too long: expected \"time <seq> <now_us>\"");
        line[n++] = (char)c;
    }
    line[n] = '\0';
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
    clock_send("nvclock 1\n");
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

/* protocol 1 carries no IMU (see the top of this file) */
bool hal_imu_present(void) { return false; }

bool hal_imu_read(int16_t out_deg16[4])
{
    (void)out_deg16;
    return false;
}
