/* hal_arduino.h - board selection and per-board numbers of the Arduino port (PlatformIO envs
 * teensy41, esp32dev, openrb150; docs/boards/<board>.md). Exactly one NV_BOARD_* comes from
 * platformio.ini's build_flags; every number below can be overridden with a -D flag.
 *
 *   board        servo bus                               storage                   host link
 *   teensy41     Serial1, SERIAL_HALF_DUPLEX (pin 1)     LittleFS file, 32 KB      USB Serial
 *   esp32        HardwareSerial(2) + direction pin       NVS (Preferences), 8 KB   Serial (USB-UART)
 *   openrb150    Serial1 = DXL port (SERCOM2 PA12/PA13), 8 KB of program flash     USB Serial
 *                automatic direction, power FET on PA28  (NVMCTRL, 256 B rows)
 */
#ifndef NV_HAL_ARDUINO_H
#define NV_HAL_ARDUINO_H

#include <stdint.h>

#if (defined(NV_BOARD_TEENSY41) + defined(NV_BOARD_ESP32) + defined(NV_BOARD_OPENRB150)) != 1
#error "define exactly one of NV_BOARD_TEENSY41, NV_BOARD_ESP32, NV_BOARD_OPENRB150 (platformio.ini build_flags)"
#endif

/* Bus speed until the servo map's baud code sets it (hal_bus_set_baud at START). 1 Mbps is the
 * XL330/XL430 rate the bodies' manifests use; the OpenRB-150 DXL port tops out there
 * (docs/field_notes.md "DYNAMIXEL"). */
#ifndef NV_BUS_BAUD_DEFAULT
#define NV_BUS_BAUD_DEFAULT 1000000u
#endif
/* USB CDC ignores it; on an ESP32 board with a USB-UART chip it is the real rate and must
 * match `nervo ... --baud` (default 115200). */
#ifndef NV_LINK_BAUD
#define NV_LINK_BAUD 115200u
#endif

/* Echo filter (hal_arduino.cpp): the longest packet whose echo is matched and dropped. The
 * app's longest packet is a Sync Write of 16 X-series goals: 14 + 16 * 5 = 94 bytes. */
#ifndef NV_BUS_ECHO_MAX
#define NV_BUS_ECHO_MAX 128u
#endif
/* Received bus bytes waiting for hal_bus_read, after the echo filter. */
#ifndef NV_BUS_RXQ_BYTES
#define NV_BUS_RXQ_BYTES 512u
#endif

#if defined(NV_BOARD_TEENSY41)
#define NV_BOARD_NAME "teensy41"
/* Gait storage: one file of this size in a LittleFS on the last NV_TEENSY_LFS_BYTES of the
 * program flash (LittleFS_Program; 64 KB units). 32 KB holds the servo map and two slots of
 * the largest image the app accepts (NV_APP_MAX_IMAGE, 8 KB), checked in nervo_main.cpp. */
#ifndef NV_TEENSY_STORAGE_BYTES
#define NV_TEENSY_STORAGE_BYTES 32768u
#endif
#ifndef NV_TEENSY_LFS_BYTES
#define NV_TEENSY_LFS_BYTES 131072u
#endif
/* A file is byte-writable and each write is committed whole: no erase unit for the app. */
#define NV_STORAGE_ERASE_BLOCK 1u
/* -1: Serial1 single-wire half-duplex on pin 1. A pin number: Serial1 full duplex (RX 0, TX 1)
 * into a 74LVC2G241-style buffer whose direction input is that pin (Serial1.transmitterEnable). */
#ifndef NV_TEENSY_BUS_DIR_PIN
#define NV_TEENSY_BUS_DIR_PIN -1
#endif
/* The UART interrupt moves every byte: a little slack for the ISR and the USB stack. */
#ifndef NV_BUS_MARGIN_US
#define NV_BUS_MARGIN_US 200u
#endif

#elif defined(NV_BOARD_ESP32)
#define NV_BOARD_NAME "esp32"
/* Pins of the servo bus UART and the transceiver's DE/RE (74LVC2G241 or MAX485 style):
 * docs/boards/esp32.md. GPIO 16/17 are UART2's default pins on ESP32-DevKitC. */
#ifndef NV_ESP32_BUS_RX_PIN
#define NV_ESP32_BUS_RX_PIN 16
#endif
#ifndef NV_ESP32_BUS_TX_PIN
#define NV_ESP32_BUS_TX_PIN 17
#endif
#ifndef NV_ESP32_BUS_DIR_PIN
#define NV_ESP32_BUS_DIR_PIN 4
#endif
/* Level of the direction pin that enables the driver (DE high on a MAX485). */
#ifndef NV_ESP32_BUS_DIR_TX_LEVEL
#define NV_ESP32_BUS_DIR_TX_LEVEL 1
#endif
/* Storage kept in NVS, as 256-byte blobs ("p0", "p1", ...): 8 KB in the default 20 KB NVS
 * partition leaves NVS room to rewrite a page before it reclaims the old one. */
#ifndef NV_ESP32_STORAGE_BYTES
#define NV_ESP32_STORAGE_BYTES 8192u
#endif
#define NV_ESP32_PAGE_BYTES 256u
/* Every NVS blob write is atomic, so a page is the unit a power cut can tear; the app sees a
 * byte-writable store. */
#define NV_STORAGE_ERASE_BLOCK 1u
/* The UART driver hands bytes over after an RX FIFO timeout and through a FreeRTOS queue. */
#ifndef NV_BUS_MARGIN_US
#define NV_BUS_MARGIN_US 1000u
#endif

#elif defined(NV_BOARD_OPENRB150)
#define NV_BOARD_NAME "openrb150"
/* SAMD21G18A NVM (datasheet, NVMCTRL): 64-byte pages, erased in rows of 4 pages. */
#define NV_SAMD_PAGE_BYTES 64u
#define NV_SAMD_ROW_BYTES 256u
#ifndef NV_SAMD_STORAGE_BYTES
#define NV_SAMD_STORAGE_BYTES 8192u
#endif
/* The app puts each servo-map copy and each slot header in rows of their own. */
#define NV_STORAGE_ERASE_BLOCK NV_SAMD_ROW_BYTES
/* The DYNAMIXEL power FET, PA28 (BDPIN_DXL_PWR_EN = 31 in ROBOTIS' variant, high = on). The DXL
 * port itself is that variant's Serial1 (SERCOM2, PA12/PA13). */
#ifndef NV_OPENRB_DXL_PWR_PIN
#define NV_OPENRB_DXL_PWR_PIN 31u
#endif
/* The board switches the bus direction in hardware (Dynamixel2Arduino: DXL_DIR_PIN -1 on
 * OpenRB-150). A board revision that needs a pin gets -DNV_OPENRB_DXL_DIR_PIN=n. */
#ifndef NV_OPENRB_DXL_DIR_PIN
#define NV_OPENRB_DXL_DIR_PIN -1
#endif
#ifndef NV_BUS_MARGIN_US
#define NV_BUS_MARGIN_US 300u
#endif
#endif

/* Every board: flash or EEPROM writes stall the CPU (Teensy's LittleFS erases a flash
 * sector now and then, ESP32 NVS turns the flash cache off, SAMD21 NVM blocks flash reads), so
 * uploads are refused while the robot moves (docs/firmware.md "Uploads and ACTIVATE"). */
#define NV_UPLOAD_WHILE_RUNNING false

/* Longest idle of one poll when nothing is due (link latency only; ticks are on time). */
#ifndef NV_IDLE_US
#define NV_IDLE_US 500u
#endif

/* A BNO055 IMU on the board's I2C pins (Wire), read by hal_imu_read: 1 compiles the driver in
 * (hal_arduino.cpp), 0 leaves it out and the board has no IMU. On by default on the OpenRB-150,
 * the biped_xl330's board (docs/servo_robots.md); -DNV_IMU_BNO055=0 or =1 in platformio.ini
 * overrides it. A board built with it and no BNO055 fitted reports no IMU (the chip ID check at
 * hal_init fails), so a gait reading the IMU is refused at START. */
#ifndef NV_IMU_BNO055
#if defined(NV_BOARD_OPENRB150)
#define NV_IMU_BNO055 1
#else
#define NV_IMU_BNO055 0
#endif
#endif
/* Its 7-bit I2C address: 0x28 with COM3 (ADR) low, 0x29 high (datasheet section 4.6). */
#ifndef NV_BNO055_ADDR
#define NV_BNO055_ADDR 0x28u
#endif

/* HAL watchdog: a timeout without hal_watchdog_kick resets the board. */
#ifndef NV_WATCHDOG_CHECK_MS
#define NV_WATCHDOG_CHECK_MS 50u
#endif

#endif /* NV_HAL_ARDUINO_H */
