/* hal_mps2.c - hal.h on QEMU's mps2-an386 (Cortex-M4), bare metal, no interrupts: the clock
 * and watchdog of the free-running image (the bus, link and storage are mps2_io.c's):
 *   UART0 (0x40004000) stdout (syscalls.c), UART1 (0x40005000) host link, UART2 (0x40006000)
 *   servo bus: QEMU maps its -serial options to UART0, 1, 2 in order;
 *   CMSDK APB Timer0 (0x40000000), free-running down from 0xFFFFFFFF at the 25 MHz
 *   peripheral clock, for hal_time_us;
 *   a RAM array for storage (lost at reset: this board has no flash for us to keep);
 *   a software watchdog that resets the core (AIRCR SYSRESETREQ) when the loop stops kicking.
 * The UARTs hold one received byte each, so every call here drains them into ring buffers
 * first: a byte waits in QEMU's chardev until the register is read, none is lost. */
#include <stdio.h>

#include "hal.h"
#include "mps2_io.h"

#define REG(addr) NV_MPS2_REG(addr)
#define TIMER0_CTRL   0x40000000u
#define TIMER0_VALUE  0x40000004u
#define TIMER0_RELOAD 0x40000008u
#define PCLK_PER_US   25u           /* 25 MHz */
#define SCB_AIRCR     0xE000ED0Cu
#define AIRCR_SYSRESETREQ 0x05FA0004u

static uint32_t last_count, rem_ticks, now_us;
static uint32_t wd_timeout_us, wd_last_kick_us;
static bool wd_armed;

/* Microseconds from the down-counter: called far more often than its 171 s wrap. */
static uint32_t clock_us(void)
{
    uint32_t c = REG(TIMER0_VALUE);
    rem_ticks += last_count - c;   /* a down-counter: elapsed = old - new (mod 2^32) */
    last_count = c;
    now_us += rem_ticks / PCLK_PER_US;
    rem_ticks %= PCLK_PER_US;
    return now_us;
}

bool hal_init(void)
{
    REG(TIMER0_CTRL) = 0;
    REG(TIMER0_RELOAD) = 0xFFFFFFFFu;
    REG(TIMER0_VALUE) = 0xFFFFFFFFu;
    REG(TIMER0_CTRL) = 1u;   /* enable, no interrupt */
    last_count = REG(TIMER0_VALUE);
    mps2_io_init();
    return true;
}

uint32_t hal_time_us(void)
{
    mps2_drain_uarts();
    uint32_t t = clock_us();
    if (wd_armed && (uint32_t)(t - wd_last_kick_us) > wd_timeout_us) {
        printf("nervo-fw: watchdog: the main loop stopped kicking; resetting\n");
        REG(SCB_AIRCR) = AIRCR_SYSRESETREQ;
        for (;;) {
        }
    }
    return t;
}

void hal_wait_until_us(uint32_t deadline_us)
{
    while ((int32_t)(hal_time_us() - deadline_us) < 0) {
    }
}

void hal_watchdog_start(uint32_t timeout_ms)
{
    wd_timeout_us = timeout_ms * 1000u;
    wd_last_kick_us = clock_us();
    wd_armed = timeout_ms != 0;
}

void hal_watchdog_kick(void) { wd_last_kick_us = clock_us(); }

/* mps2-an386 in QEMU has no IMU; the lockstep build (hal_mps2_lockstep.c) asks the simulator */
bool hal_imu_present(void) { return false; }

bool hal_imu_read(int16_t out_deg16[4])
{
    (void)out_deg16;
    return false;
}
