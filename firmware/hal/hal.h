/* hal.h - the only way from firmware/core to hardware.
 *
 * Ports live in firmware/hal/<port>/ (posix, baremetal, arduino); hal_template.c beside this
 * file compiles and shows a new port's author exactly what to fill in. Every function is
 * called from one thread (the main loop); none may block longer than its comment says.
 * Units are in the names.
 */
#ifndef NV_HAL_H
#define NV_HAL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* One-time setup of clock, UARTs, storage. Returns false if the board cannot run. */
bool hal_init(void);

/* Monotonic microseconds since hal_init. Wraps after 71 minutes; compare with subtraction.
 * In hardware-in-the-loop runs (posix port) this is the simulator's clock. */
uint32_t hal_time_us(void);

/* Sleep (or idle) until hal_time_us() reaches deadline_us (wrap-safe). In lockstep HIL runs this
 * is where simulated time advances. */
void hal_wait_until_us(uint32_t deadline_us);

/* --- servo bus (half-duplex TTL / RS-485) --- */

/* Set the bus baud rate in bits per second. Returns false if the port cannot do it. */
bool hal_bus_set_baud(uint32_t baud);
/* Transmit len bytes: switch the direction pin to TX, send, wait until the last stop bit has
 * left the wire, switch back to RX. Blocks for the transmission time only. */
void hal_bus_write(const uint8_t *data, size_t len);
/* Non-blocking read of up to cap received bytes; returns how many were copied (0 if none). */
size_t hal_bus_read(uint8_t *buf, size_t cap);

/* --- host link (USB serial) --- */

/* Non-blocking write; returns bytes accepted (may be fewer than len if the host is slow). */
size_t hal_link_write(const uint8_t *data, size_t len);
/* Non-blocking read of up to cap bytes; returns how many were copied. */
size_t hal_link_read(uint8_t *buf, size_t cap);

/* --- storage (gait slots) --- */

/* Size in bytes of the persistent area the core may use. */
uint32_t hal_storage_size(void);
/* Read len bytes at offset. Returns false on an out-of-range request or a device error. */
bool hal_storage_read(uint32_t offset, uint8_t *buf, size_t len);
/* Write len bytes at offset, durably (erase as needed). A power cut may stop it at any byte:
 * the core's slot layout is built for that. Returns false on error. */
bool hal_storage_write(uint32_t offset, const uint8_t *data, size_t len);

/* --- IMU (optional: a board without one returns false from both) --- */

/* True if this board has an IMU the control loop may read (decided once, e.g. a device that
 * answered at hal_init, or the simulator saying the body carries one). Called at START, never
 * in the tick; it may block as long as one hal_imu_read. */
bool hal_imu_present(void);
/* One reading, in BNO055 units (datasheet tables 3-22 and 3-29: 16 LSB per unit):
 *   out_deg16[0] pitch, [1] roll       Euler angles, 1/16 degree
 *   out_deg16[2] pitch rate, [3] roll rate   gyro, 1/16 degree per second
 * with the signs and axes of the simulator's IMU (sim/world/onboard_terminals.py: pitch about the
 * body's y axis, roll about its x axis, rates from the gyro's y and x). Called once per control
 * tick after the servos are read; blocks at most 1 ms (a 12-byte I2C burst at 400 kHz takes
 * about 0.35 ms). Returns false when there is no IMU or this read failed (bus error, no
 * answer); out_deg16 is then unspecified and the loop holds the last good values. */
bool hal_imu_read(int16_t out_deg16[4]);

/* --- watchdog --- */

/* Arm the watchdog with a timeout; a later hal_watchdog_kick must come sooner, or the board
 * resets (or, in the posix port, the process reports and exits). */
void hal_watchdog_start(uint32_t timeout_ms);
void hal_watchdog_kick(void);

/* A short board name for INFO, e.g. "teensy41", "posix", "mps2-an386". */
const char *hal_board_name(void);

#endif /* NV_HAL_H */
