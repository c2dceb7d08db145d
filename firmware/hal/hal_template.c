/* hal_template.c - a new port starts here. Copy this file to firmware/hal/<port>/hal_<port>.c
 * and fill in every function; each comment repeats the contract from hal.h and says what the
 * posix and bare-metal ports do. This file compiles as it is (make cross checks it), so a port
 * that starts from it always links. */
#include "hal.h"

bool hal_init(void)
{
    /* Clock, UARTs, storage. posix: open the bus and link ptys named on the command line. */
    return true;
}

uint32_t hal_time_us(void)
{
    /* Monotonic microseconds, wrapping at 2^32. A free-running hardware timer is ideal;
     * posix HIL: the simulator's clock. */
    return 0;
}

void hal_wait_until_us(uint32_t deadline_us)
{
    /* Idle until (int32_t)(hal_time_us() - deadline_us) >= 0: the subtraction is wrap-safe. */
    while ((int32_t)(hal_time_us() - deadline_us) < 0) {
    }
}

bool hal_bus_set_baud(uint32_t baud)
{
    /* Reconfigure the servo UART. Return false for a rate the UART cannot make within 2 %. */
    (void)baud;
    return false;
}

void hal_bus_write(const uint8_t *data, size_t len)
{
    /* Direction pin to TX, send all bytes, wait for the last stop bit, direction back to RX.
     * A half-duplex bus echoes what we send on some boards: discard the echo here. */
    (void)data;
    (void)len;
}

size_t hal_bus_read(uint8_t *buf, size_t cap)
{
    /* Copy what the UART has received, up to cap bytes, without waiting. */
    (void)buf;
    (void)cap;
    return 0;
}

size_t hal_link_write(const uint8_t *data, size_t len)
{
    /* USB serial to the host. Non-blocking: return how many bytes were accepted. */
    (void)data;
    (void)len;
    return 0;
}

size_t hal_link_read(uint8_t *buf, size_t cap)
{
    (void)buf;
    (void)cap;
    return 0;
}

uint32_t hal_storage_size(void)
{
    /* Bytes of persistent storage for the gait slots (EEPROM, NVS, emulated flash, a file). */
    return 0;
}

bool hal_storage_read(uint32_t offset, uint8_t *buf, size_t len)
{
    (void)offset;
    (void)buf;
    (void)len;
    return false;
}

bool hal_storage_write(uint32_t offset, const uint8_t *data, size_t len)
{
    /* Durable when it returns true. Erase-before-write devices erase here. */
    (void)offset;
    (void)data;
    (void)len;
    return false;
}

bool hal_imu_present(void)
{
    /* true only if an IMU answered at hal_init (a board without one: return false). posix
     * HIL: asks the simulator (docs/hil_clock.md, `imu` lines). */
    return false;
}

bool hal_imu_read(int16_t out_deg16[4])
{
    /* pitch, roll (1/16 degree), pitch rate, roll rate (1/16 degree/s), BNO055 units, the
     * simulator's axes (hal.h). false on no IMU or a failed read: the loop holds the last
     * values and stops after bus_fail_limit failures in a row (docs/firmware.md). */
    (void)out_deg16;
    return false;
}

void hal_watchdog_start(uint32_t timeout_ms)
{
    /* Hardware watchdog with this timeout; posix: a deadline checked by the clock. */
    (void)timeout_ms;
}

void hal_watchdog_kick(void)
{
}

const char *hal_board_name(void)
{
    return "template";
}
