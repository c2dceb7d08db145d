/* uart_nrf51.c - the nRF51822 UART of QEMU's `microbit` machine (a Cortex-M0), behind the same
 * three calls as uart_cmsdk.c so syscalls.c prints through it unchanged; the base address
 * argument is ignored: the chip has one UART, at 0x40002000 (nRF51 reference manual, UART:
 * TASKS_STARTRX +0x000, TASKS_STARTTX +0x008, EVENTS_RXDRDY +0x108, EVENTS_TXDRDY +0x11C,
 * ENABLE +0x500 (4 = on), RXD +0x518, TXD +0x51C). QEMU's model sends a byte written to TXD at
 * once and raises TXDRDY. Used by the Cortex-M0 tick benchmark (firmware/bench/bench_tick.c). */
#include <stdbool.h>
#include <stdint.h>

#include "uart_cmsdk.h"

#define NRF_UART_BASE 0x40002000u
#define REG(off) (*(volatile uint32_t *)(NRF_UART_BASE + (off)))

void nv_uart_init(uint32_t base, uint32_t baud)
{
    (void)base;
    (void)baud;   /* QEMU's UART has no line rate */
    REG(0x500) = 4u;
    REG(0x008) = 1u;
    REG(0x000) = 1u;
}

void nv_uart_putc(uint32_t base, uint8_t c)
{
    (void)base;
    REG(0x11C) = 0u;
    REG(0x51C) = c;
    while (REG(0x11C) == 0u) {
    }
}

bool nv_uart_getc(uint32_t base, uint8_t *c)
{
    (void)base;
    if (REG(0x108) == 0u) return false;
    REG(0x108) = 0u;
    *c = (uint8_t)REG(0x518);
    return true;
}
