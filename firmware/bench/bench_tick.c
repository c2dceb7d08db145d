/* bench_tick.c - instructions per control tick under QEMU, for `nervo bench firmware`
 * (host/bench_firmware.py, docs/bench_firmware.md): on mps2-an386 (Cortex-M4, ARMv7E-M) and, built
 * with -DNV_BENCH_MICROBIT, on the microbit (nRF51822, Cortex-M0: ARMv6-M, the OpenRB-150's
 * Cortex-M0+ instruction set).
 *
 * Method: QEMU runs with `-icount shift=0`, where the virtual clock advances exactly 1 ns per
 * guest instruction. A timer of the machine counts that virtual time: on mps2-an386 the CMSDK
 * APB timer 0 (0x40000000) counts down at the 25 MHz peripheral clock, 40 instructions a count;
 * on the microbit the nRF51 TIMER0 (0x40008000, 32-bit, prescaler 0) counts up at 16 MHz, 62.5
 * instructions a count. (The DWT cycle counter is not modelled by QEMU, and QEMU 7.2 here ships
 * no TCG plugins.) The image
 *   1. times a known loop of 2 instructions per iteration at two lengths K1 and K2: the count
 *      difference must be 2 (K2 - K1) instructions, which checks the 40-per-count scale and
 *      that nothing else runs meanwhile;
 *   2. times N iterations that call nv_ctrl_tick, and N that call a do-nothing function of the
 *      same signature through the same volatile pointer with the same terminal choice; the
 *      difference over N is what nv_ctrl_tick itself costs.
 * It prints one line "NVBENCH key=value ..." on UART0 and exits through semihosting with 0, or
 * with a code naming what failed (2: the baked gait was refused).
 *
 * The gait comes from bench_gait.h, written by `nervo export` (symbol nv_baked_gait).
 */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "bench_gait.h"
#include "nv_crc.h"
#include "nv_ctrl.h"
#include "nv_gait.h"

#ifndef NV_BENCH_TICKS
#define NV_BENCH_TICKS 200u
#endif
#define NV_BENCH_TERMINAL_SETS 8u
#define NV_BENCH_LOOP_K1 1000u
#define NV_BENCH_LOOP_K2 101000u

#if defined(NV_BENCH_MICROBIT)
/* nRF51 TIMER0 (nRF51 reference manual, TIMER): TASKS_START +0x000, TASKS_CLEAR +0x00C,
 * TASKS_CAPTURE[0] +0x040, MODE +0x504 (0 timer), BITMODE +0x508 (3: 32 bits), PRESCALER +0x510
 * (0: 16 MHz), CC[0] +0x540. The counter is read by capturing it into CC[0]. */
#define TIMER0_BASE 0x40008000u
#define TIMER_REG(off) (*(volatile uint32_t *)(TIMER0_BASE + (off)))

static void timer_start(void)
{
    TIMER_REG(0x504) = 0u;
    TIMER_REG(0x508) = 3u;
    TIMER_REG(0x510) = 0u;
    TIMER_REG(0x00C) = 1u;
    TIMER_REG(0x000) = 1u;
}

static inline uint32_t timer_now(void)
{
    TIMER_REG(0x040) = 1u;
    return TIMER_REG(0x540);
}

static inline uint32_t timer_elapsed(uint32_t t0, uint32_t t1) { return t1 - t0; }   /* up */
#else
/* CMSDK APB timer 0 of the MPS2 FPGA images (ARM DDI 0479, "APB timer"): CTRL +0 (bit0 enable),
 * VALUE +4 (counts down), RELOAD +8. */
#define TIMER0_BASE 0x40000000u
#define TIMER_REG(off) (*(volatile uint32_t *)(TIMER0_BASE + (off)))

static void timer_start(void)
{
    TIMER_REG(0x0) = 0u;
    TIMER_REG(0x8) = 0xFFFFFFFFu;
    TIMER_REG(0x4) = 0xFFFFFFFFu;
    TIMER_REG(0x0) = 1u;
}

static inline uint32_t timer_now(void) { return TIMER_REG(0x4); }

static inline uint32_t timer_elapsed(uint32_t t0, uint32_t t1) { return t0 - t1; }   /* down */
#endif

/* Exactly 2 instructions per iteration (subs, bne); the constant entry and exit cancel out in
 * the K2 - K1 difference. */
__attribute__((noinline)) static void known_loop(uint32_t k)
{
#if defined(__ARM_ARCH_6M__)
    /* Thumb-1 (Cortex-M0+): GCC's inline assembly is in divided syntax, where SUB sets flags */
    __asm__ volatile("1: sub %0, #1\n\tbne 1b" : "+l"(k) : : "cc");
#else
    __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b" : "+l"(k) : : "cc");
#endif
}

static uint32_t time_known_loop(uint32_t k)
{
    uint32_t t0 = timer_now();
    known_loop(k);
    uint32_t t1 = timer_now();
    return timer_elapsed(t0, t1);
}

typedef void (*tick_fn)(nv_ctrl_t *c, const q16_t *terminals, q16_t *targets_rad);

__attribute__((noinline)) static void no_tick(nv_ctrl_t *c, const q16_t *terminals, q16_t *targets_rad)
{
    (void)c;
    (void)terminals;
    (void)targets_rad;
    __asm__ volatile("" : : : "memory");
}

static nv_ctrl_t ctrl;
static q16_t terminals[NV_BENCH_TERMINAL_SETS][NV_MAX_TERMINALS];
static q16_t targets_rad[NV_MAX_JOINTS];

static uint32_t time_ticks(tick_fn volatile *fn, uint32_t n)
{
    uint32_t t0 = timer_now();
    for (uint32_t i = 0; i < n; i++) (*fn)(&ctrl, terminals[i % NV_BENCH_TERMINAL_SETS], targets_rad);
    uint32_t t1 = timer_now();
    return timer_elapsed(t0, t1);
}

int main(void)
{
    static nv_gait_decoded_t scratch;
    nv_gait_detail_t detail;
    nv_gait_err_t e = nv_gait_load_ex(nv_baked_gait, NV_BAKED_GAIT_LEN, NULL, &ctrl, &detail, &scratch);
    if (e != NV_GAIT_OK) {
        char text[160];
        printf("NVBENCH error=gait %s\n", nv_gait_describe(e, &detail, text, sizeof text));
        return 2;
    }
    /* Terminals in [-2, 2) from a fixed LCG (Numerical Recipes constants): sensor values of the
     * normalised scale, different each tick so H and Max take both branches. */
    uint32_t s = 12345u;
    for (uint32_t k = 0; k < NV_BENCH_TERMINAL_SETS; k++)
        for (uint32_t i = 0; i < NV_MAX_TERMINALS; i++) {
            s = s * 1664525u + 1013904223u;
            terminals[k][i] = (q16_t)((int32_t)(s >> 14) - (2 << 16));
        }
    timer_start();
    uint32_t k1 = time_known_loop(NV_BENCH_LOOP_K1);
    uint32_t k2 = time_known_loop(NV_BENCH_LOOP_K2);
    /* warm nothing (QEMU has no caches), but run both loops once so any first-call cost of the
     * translation is out of the timed runs in every case */
    tick_fn volatile fn = no_tick;
    (void)time_ticks(&fn, 1u);
    uint32_t empty = time_ticks(&fn, NV_BENCH_TICKS);
    fn = nv_ctrl_tick;
    (void)time_ticks(&fn, 1u);
    nv_ctrl_reset(&ctrl);
    uint32_t full = time_ticks(&fn, NV_BENCH_TICKS);
    /* the state after the timed ticks: equal on every target, or the arithmetic differs */
    uint32_t crc = nv_crc32(0, (const uint8_t *)ctrl.cpg.x, ctrl.cpg.n * sizeof(q16_t));
    crc = nv_crc32(crc, (const uint8_t *)ctrl.cpg.v, ctrl.cpg.n * sizeof(q16_t));
    crc = nv_crc32(crc, (const uint8_t *)ctrl.cpg.x_frac, ctrl.cpg.n * sizeof(int16_t));
    crc = nv_crc32(crc, (const uint8_t *)ctrl.cpg.v_frac, ctrl.cpg.n * sizeof(int16_t));
    crc = nv_crc32(crc, (const uint8_t *)targets_rad, ctrl.n_joints * sizeof(q16_t));
    printf("NVBENCH ticks=%lu full_counts=%lu empty_counts=%lu loop_k1=%lu loop_k1_counts=%lu "
           "loop_k2=%lu loop_k2_counts=%lu joints=%u neurons=%u terminals=%u target0=%ld "
           "state_crc=%lu\n",
           (unsigned long)NV_BENCH_TICKS, (unsigned long)full, (unsigned long)empty,
           (unsigned long)NV_BENCH_LOOP_K1, (unsigned long)k1, (unsigned long)NV_BENCH_LOOP_K2,
           (unsigned long)k2, (unsigned)ctrl.n_joints, (unsigned)ctrl.cpg.n,
           (unsigned)ctrl.n_terminals, (long)targets_rad[0], (unsigned long)crc);
    return 0;
}
