/* uart_cmsdk.h - the ARM CMSDK APB UART of the MPS2 boards (QEMU mps2-an385/an386).
 * Registers (docs/field_notes.md, checked on QEMU 7.2): DATA +0x0, STATE +0x4 (bit0 TX full, bit1 RX
 * full), CTRL +0x8 (bit0 TX enable, bit1 RX enable), BAUDDIV +0x10. Each -serial option of
 * QEMU maps the next UART: UART0 0x40004000, UART1 0x40005000, UART2 0x40006000. */
#ifndef NV_UART_CMSDK_H
#define NV_UART_CMSDK_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define NV_UART0_BASE 0x40004000u
#define NV_UART1_BASE 0x40005000u
#define NV_UART2_BASE 0x40006000u

void nv_uart_init(uint32_t base, uint32_t baud);
void nv_uart_putc(uint32_t base, uint8_t c);
bool nv_uart_getc(uint32_t base, uint8_t *c); /* non-blocking */

#endif
