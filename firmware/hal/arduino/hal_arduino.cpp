/* hal_arduino.cpp - hal.h on Arduino cores, for PlatformIO: Teensy 4.1, ESP32, OpenRB-150
 * (board numbers and pins: hal_arduino.h; wiring and limits: docs/boards/<board>.md).
 *
 * Common to every board:
 *   - the clock is micros() (32 bits, wraps after 71 minutes, as hal.h says);
 *   - the host link is the USB serial port (Serial), never blocking: a write takes what
 *     availableForWrite() allows, the app's queue keeps the rest;
 *   - the servo bus is half-duplex: hal_bus_write drives the line, waits with flush() until
 *     the last stop bit has left, then lets go of it. Some boards hear their own bytes
 *     (Teensy's single-wire mode, a transceiver whose receiver is always on): the echo
 *     filter below drops exactly those bytes and nothing else;
 *   - a watchdog reset when the main loop stops kicking.
 */
#include <Arduino.h>
#include <string.h>

#include "hal_arduino.h"

#if defined(NV_BOARD_TEENSY41)
#include <LittleFS.h>
#elif defined(NV_BOARD_ESP32)
#include <Preferences.h>
#include <esp_system.h>
#include <esp_task_wdt.h>
#endif
#if NV_IMU_BNO055
#include <Wire.h>
#endif

extern "C" {
#include "hal.h"
}

/* ---------------------------------------------------------------------------------------
 * servo bus UART, per board
 * --------------------------------------------------------------------------------------- */

#if defined(NV_BOARD_TEENSY41)
/* Serial1 in the Teensy core's half-duplex mode: TX pin 1 is the bus DATA line, the LPUART
 * runs single-wire (LOOPS + RSRC) and turns the pin around itself, TXDIR set by write() and
 * cleared when the transmit-complete interrupt fires, which is also when flush() returns.
 * With -DNV_TEENSY_BUS_DIR_PIN=n the bus goes through an external buffer instead
 * (docs/boards/teensy41.md "Wiring"). */
#define BUS Serial1
static uint8_t bus_rx_extra[256];   /* the core's 64-byte RX buffer is short for a 104-byte reply */

static void bus_begin(uint32_t baud)
{
#if NV_TEENSY_BUS_DIR_PIN >= 0
    /* through a 74LVC2G241-style buffer: RX pin 0, TX pin 1, and the core drives the
     * direction pin high from the first byte until the transmit-complete interrupt */
    BUS.begin(baud, SERIAL_8N1);
    BUS.transmitterEnable(NV_TEENSY_BUS_DIR_PIN);
#else
    BUS.begin(baud, SERIAL_8N1 | SERIAL_HALF_DUPLEX);
#endif
    BUS.addMemoryForRead(bus_rx_extra, sizeof bus_rx_extra);
}
static void bus_tx_on(void) {}
static void bus_tx_off(void) {}

#elif defined(NV_BOARD_ESP32)
/* UART2 with an external transceiver: the direction pin enables the driver only while we
 * send. flush() waits for the UART's TX-done (the last stop bit), so the pin never cuts the
 * last byte short, and it is released before the servo's return delay (500 us default) ends. */
static HardwareSerial bus_uart(2);
#define BUS bus_uart
static bool bus_started;

static void bus_begin(uint32_t baud)
{
    if (bus_started) {
        BUS.updateBaudRate(baud);
        return;
    }
    BUS.setRxBufferSize(512);   /* before begin(): the driver allocates it there */
    BUS.begin(baud, SERIAL_8N1, NV_ESP32_BUS_RX_PIN, NV_ESP32_BUS_TX_PIN);
    bus_started = true;
}
static void bus_tx_on(void) { digitalWrite(NV_ESP32_BUS_DIR_PIN, NV_ESP32_BUS_DIR_TX_LEVEL ? HIGH : LOW); }
static void bus_tx_off(void) { digitalWrite(NV_ESP32_BUS_DIR_PIN, NV_ESP32_BUS_DIR_TX_LEVEL ? LOW : HIGH); }

#elif defined(NV_BOARD_OPENRB150)
/* ROBOTIS' own OpenRB-150 core (board package OpenRB-150:samd, ARDUINO_OpenRB): its Serial1 is
 * the DXL port, SERCOM2 on PA12 (TX, pad 0) / PA13 (RX, pad 1), and Wire is on SERCOM0, so the
 * servo bus and the IMU never share a SERCOM. Other SAMD21 board definitions (MKR Zero: Wire on
 * SERCOM2, Serial1 on SERCOM5) wire the chip differently and are refused. */
#if !defined(ARDUINO_OpenRB)
#error "NV_BOARD_OPENRB150 builds on ROBOTIS' OpenRB-150 core (board OpenRB-150:samd:OpenRB-150, which defines ARDUINO_OpenRB): docs/boards/openrb150.md"
#endif
#define BUS Serial1

static void bus_begin(uint32_t baud) { BUS.begin(baud); }
/* The direction pin is a preprocessor choice: pin_size_t is 8 bits in this core, so the -1 of
 * "no pin" must never reach digitalWrite. */
static void bus_tx_on(void)
{
#if NV_OPENRB_DXL_DIR_PIN >= 0
    digitalWrite(NV_OPENRB_DXL_DIR_PIN, HIGH);
#endif
}
static void bus_tx_off(void)
{
#if NV_OPENRB_DXL_DIR_PIN >= 0
    digitalWrite(NV_OPENRB_DXL_DIR_PIN, LOW);
#endif
}
#endif

/* ---------------------------------------------------------------------------------------
 * echo filter
 *
 * After a packet leaves, the UART may hold its echo. The echo is always the first thing on
 * the wire after our packet (a servo answers only after its return delay), and by the time
 * flush() returns it has been received whole. So: remember the packet; while bytes that
 * arrive match it in order, hold them back; a whole match is the echo and is dropped; the
 * first mismatch means there was no echo (a reply starts FF FF FD 00 ID like the request),
 * so the held bytes and the new one go to the app as they came. Held bytes are also handed
 * over when the echo window (two bytes' time after flush, plus the RX timeout margin) ends
 * without a full match. A status packet never equals its request (2.0: instruction 0x55),
 * so no reply is lost on a board without echo.
 * --------------------------------------------------------------------------------------- */

static uint8_t echo_buf[NV_BUS_ECHO_MAX];
static size_t echo_len, echo_pos;
static uint32_t echo_until_us;
static uint32_t bus_baud = NV_BUS_BAUD_DEFAULT;

/* bus_pump stops while fewer than NV_BUS_ECHO_MAX + 2 bytes are free, so the queue must be
 * well above that to take a whole 104-byte reply in one go */
static_assert(NV_BUS_RXQ_BYTES >= NV_BUS_ECHO_MAX + 128u, "NV_BUS_RXQ_BYTES too small for NV_BUS_ECHO_MAX");
static uint8_t rxq[NV_BUS_RXQ_BYTES];
static size_t rxq_head, rxq_n;

static void rxq_put(uint8_t b)
{
    if (rxq_n >= sizeof rxq) return;   /* cannot happen: bus_pump keeps room (see there) */
    rxq[(rxq_head + rxq_n) % sizeof rxq] = b;
    rxq_n++;
}

static void echo_release(void)
{
    for (size_t k = 0; k < echo_pos; k++) rxq_put(echo_buf[k]);
    echo_len = echo_pos = 0;
}

static void echo_feed(uint8_t b)
{
    if (echo_pos >= echo_len) {
        rxq_put(b);
    } else if (b == echo_buf[echo_pos]) {
        if (++echo_pos == echo_len) echo_len = echo_pos = 0;   /* the whole echo: dropped */
    } else {
        echo_release();
        rxq_put(b);
    }
}

/* Move UART bytes through the filter into rxq, keeping room for a release (echo_pos bytes)
 * plus the byte that caused it. */
static void echo_window_check(void)
{
    if (echo_len != 0 && (int32_t)(micros() - echo_until_us) >= 0) echo_release();
}

static void bus_pump(void)
{
    echo_window_check();   /* bytes that arrive after the window are never the echo */
    while (sizeof rxq - rxq_n > NV_BUS_ECHO_MAX + 1u && BUS.available() > 0) {
        int c = BUS.read();
        if (c < 0) break;
        echo_feed((uint8_t)c);
    }
    echo_window_check();
}

/* ---------------------------------------------------------------------------------------
 * storage, per board
 * --------------------------------------------------------------------------------------- */

#if defined(NV_BOARD_TEENSY41)
/* One file of NV_TEENSY_STORAGE_BYTES in a LittleFS on the top of the program flash
 * (LittleFS_Program, NV_TEENSY_LFS_BYTES of it). The app sees a byte-addressed store; each
 * hal_storage_write opens the file, writes and closes it, and littlefs commits a file's new
 * contents only at close (copy-on-write), so a power cut leaves the old bytes or the new ones.
 * The file is created filled with 0xFF (erased) on first use. */
static LittleFS_Program lfs;
static const char storage_file[] = "/nervo.bin";
static uint32_t storage_bytes(void) { return NV_TEENSY_STORAGE_BYTES; }
static bool storage_begin(void)
{
    if (!lfs.begin(NV_TEENSY_LFS_BYTES)) return false;
    File f = lfs.open(storage_file, FILE_WRITE);   /* creates it, positioned at its end */
    if (!f) return false;
    uint8_t erased[64];
    memset(erased, 0xFF, sizeof erased);
    bool ok = true;
    for (uint64_t n = f.size(); ok && n < NV_TEENSY_STORAGE_BYTES; n += sizeof erased) {
        size_t k = NV_TEENSY_STORAGE_BYTES - n < sizeof erased ? (size_t)(NV_TEENSY_STORAGE_BYTES - n)
                                                               : sizeof erased;
        ok = f.write(erased, k) == k;
    }
    f.close();
    return ok;
}
static bool storage_read(uint32_t off, uint8_t *buf, size_t len)
{
    File f = lfs.open(storage_file, FILE_READ);
    if (!f) return false;
    bool ok = f.seek(off, SeekSet) && f.read(buf, len) == len;
    f.close();
    return ok;
}
static bool storage_write(uint32_t off, const uint8_t *data, size_t len)
{
    File f = lfs.open(storage_file, FILE_WRITE_BEGIN);
    if (!f) return false;
    bool ok = f.seek(off, SeekSet) && f.write(data, len) == len;
    f.close();
    return ok;
}

#elif defined(NV_BOARD_ESP32)
/* NVS through Preferences, as fixed 256-byte pages, blob keys "p0".."p31". A page never
 * written reads as erased (0xFF). A write is read-modify-write of each page it touches;
 * NVS writes a blob's new copy before it retires the old one, so a power cut leaves each
 * page old or new, never half of each. */
static Preferences prefs;
static uint8_t page_buf[NV_ESP32_PAGE_BYTES];

static void page_key(uint32_t page, char key[8])
{
    key[0] = 'p';
    uint32_t n = page, d = 1;
    size_t k = 1;
    while (n / d >= 10u) d *= 10u;
    for (; d > 0; d /= 10u) key[k++] = (char)('0' + (n / d) % 10u);
    key[k] = '\0';
}
static bool page_load(uint32_t page)
{
    char key[8];
    page_key(page, key);
    size_t got = prefs.getBytes(key, page_buf, sizeof page_buf);
    if (got != sizeof page_buf) memset(page_buf, 0xFF, sizeof page_buf);   /* never written */
    return true;
}
static uint32_t storage_bytes(void) { return NV_ESP32_STORAGE_BYTES; }
static bool storage_begin(void) { return prefs.begin("nervo", false); }
static bool storage_read(uint32_t off, uint8_t *buf, size_t len)
{
    while (len > 0) {
        uint32_t page = off / NV_ESP32_PAGE_BYTES, in = off % NV_ESP32_PAGE_BYTES;
        size_t n = NV_ESP32_PAGE_BYTES - in;
        if (n > len) n = len;
        if (!page_load(page)) return false;
        memcpy(buf, page_buf + in, n);
        buf += n;
        off += (uint32_t)n;
        len -= n;
    }
    return true;
}
static bool storage_write(uint32_t off, const uint8_t *data, size_t len)
{
    while (len > 0) {
        uint32_t page = off / NV_ESP32_PAGE_BYTES, in = off % NV_ESP32_PAGE_BYTES;
        size_t n = NV_ESP32_PAGE_BYTES - in;
        if (n > len) n = len;
        if (!page_load(page)) return false;
        if (memcmp(page_buf + in, data, n) != 0) {
            char key[8];
            memcpy(page_buf + in, data, n);
            page_key(page, key);
            if (prefs.putBytes(key, page_buf, sizeof page_buf) != sizeof page_buf) return false;
        }
        data += n;
        off += (uint32_t)n;
        len -= n;
    }
    return true;
}

#elif defined(NV_BOARD_OPENRB150)
/* A reserved, row-aligned area of program flash, written through the NVMCTRL (SAMD21
 * datasheet, NVMCTRL: manual page writes, row erase). It is part of the firmware image, so
 * flashing a new firmware empties it (docs/boards/openrb150.md). Reads go through a volatile
 * pointer: the compiler must not fold them to the array's initial zeros. Zeros read as "no
 * map, no slot": the magic numbers fail. */
__attribute__((aligned(NV_SAMD_ROW_BYTES), used))
static const uint8_t flash_area[NV_SAMD_STORAGE_BYTES] = {0};
static uint8_t row_buf[NV_SAMD_ROW_BYTES];

static const volatile uint8_t *flash_at(uint32_t off) { return (const volatile uint8_t *)flash_area + off; }
static void nvm_wait(void)
{
    while (!NVMCTRL->INTFLAG.bit.READY) {
    }
}
static void nvm_cmd(uint32_t addr, uint32_t cmd)
{
    nvm_wait();
    NVMCTRL->ADDR.reg = addr / 2u;   /* the NVMCTRL addresses 16-bit words */
    NVMCTRL->CTRLA.reg = (uint16_t)(NVMCTRL_CTRLA_CMDEX_KEY | cmd);
    nvm_wait();
}
/* Erase one row and write it back from row_buf, page by page (32-bit writes only). */
static void row_program(uint32_t row_off)
{
    uint32_t addr = (uint32_t)(uintptr_t)flash_area + row_off;
    nvm_cmd(addr, NVMCTRL_CTRLA_CMD_ER);
    for (uint32_t p = 0; p < NV_SAMD_ROW_BYTES; p += NV_SAMD_PAGE_BYTES) {
        nvm_cmd(addr + p, NVMCTRL_CTRLA_CMD_PBC);   /* clear the page buffer */
        volatile uint32_t *dst = (volatile uint32_t *)(uintptr_t)(addr + p);
        for (uint32_t w = 0; w < NV_SAMD_PAGE_BYTES; w += 4u) {
            const uint8_t *s = row_buf + p + w;
            dst[w / 4u] = (uint32_t)s[0] | ((uint32_t)s[1] << 8) | ((uint32_t)s[2] << 16) |
                          ((uint32_t)s[3] << 24);
        }
        nvm_cmd(addr + p, NVMCTRL_CTRLA_CMD_WP);
    }
    nvm_cmd(addr, NVMCTRL_CTRLA_CMD_INVALL);   /* the NVM read cache may hold the old row */
}
static uint32_t storage_bytes(void) { return NV_SAMD_STORAGE_BYTES; }
static bool storage_begin(void)
{
    NVMCTRL->CTRLB.bit.MANW = 1;   /* pages are written by the WP command, not automatically */
    return true;
}
static bool storage_read(uint32_t off, uint8_t *buf, size_t len)
{
    for (size_t k = 0; k < len; k++) buf[k] = *flash_at(off + (uint32_t)k);
    return true;
}
/* Read-modify-write of every row the range touches: the row's other bytes are copied first,
 * so a power cut during one row's erase loses at most that row. The app's layout gives each
 * map copy and each slot header its own rows, so that loss is always in data that is not yet
 * valid (docs/storage.md). */
static bool storage_write(uint32_t off, const uint8_t *data, size_t len)
{
    while (len > 0) {
        uint32_t row = off - off % NV_SAMD_ROW_BYTES, in = off - row;
        size_t n = NV_SAMD_ROW_BYTES - in;
        if (n > len) n = len;
        for (uint32_t k = 0; k < NV_SAMD_ROW_BYTES; k++) row_buf[k] = *flash_at(row + k);
        if (memcmp(row_buf + in, data, n) != 0) {
            memcpy(row_buf + in, data, n);
            row_program(row);
            for (size_t k = 0; k < n; k++)
                if (*flash_at(off + (uint32_t)k) != data[k]) return false;   /* worn or locked */
        }
        data += n;
        off += (uint32_t)n;
        len -= n;
    }
    return true;
}
#endif

/* ---------------------------------------------------------------------------------------
 * watchdog
 * --------------------------------------------------------------------------------------- */

/* Two layers. The hardware watchdog of each chip resets the board when nothing kicks it, wherever
 * the program hangs (interrupts off included): SAMD21 WDT, ESP32 task watchdog on the loop task,
 * i.MX RT1062 WDOG1. Their steps are coarse (SAMD21: powers of two of 1/1024 s, ESP32: whole
 * seconds, WDOG1: 0.5 s), so each is set to the first step at or above the app's timeout. On top,
 * a software check resets at the app's exact timeout: in hal_time_us() (every wait reads it),
 * and on the Teensy also from a timer interrupt. */
static volatile uint32_t wd_timeout_us, wd_last_kick_us;
static volatile bool wd_armed;

static void board_reset(void)
{
#if defined(NV_BOARD_TEENSY41)
    SCB_AIRCR = 0x05FA0004u;   /* SYSRESETREQ (ARMv7-M AIRCR, VECTKEY 0x05FA) */
#elif defined(NV_BOARD_ESP32)
    esp_restart();
#elif defined(NV_BOARD_OPENRB150)
    NVIC_SystemReset();
#endif
    for (;;) {
    }
}

static void watchdog_check(uint32_t now_us)
{
    if (wd_armed && (uint32_t)(now_us - wd_last_kick_us) > wd_timeout_us) board_reset();
}

#if defined(NV_BOARD_TEENSY41)
/* A timer interrupt checks the kicks, so a main loop stuck anywhere (not only in a call that
 * reads the clock) still resets the board. */
static IntervalTimer wd_timer;
static void wd_isr(void) { watchdog_check(micros()); }

/* WDOG1 (i.MX RT1060 reference manual, WDOG): timeout (WT + 1) * 0.5 s, WDE is write-once (the
 * watchdog cannot be stopped once started: hal_watchdog_start(0) leaves it at its longest,
 * 128 s), serviced by 0x5555 then 0xAAAA in WSR. SRS and WDA at 1 leave the software reset and
 * the WDOG_B pin alone; the power-down counter (WMCR.PDE) is turned off. */
static void hw_watchdog_start(uint32_t timeout_ms)
{
    uint32_t half_s = timeout_ms == 0 ? 256u : (timeout_ms + 499u) / 500u;
    if (half_s < 1u) half_s = 1u;
    if (half_s > 256u) half_s = 256u;
    CCM_CCGR3 |= CCM_CCGR3_WDOG1(CCM_CCGR_ON);
    WDOG1_WMCR = 0;
    WDOG1_WCR = (uint16_t)(WDOG_WCR_WT(half_s - 1u) | WDOG_WCR_WDE | WDOG_WCR_SRS | WDOG_WCR_WDA);
    WDOG1_WSR = 0x5555u;
    WDOG1_WSR = 0xAAAAu;
}
static void hw_watchdog_kick(void)
{
    WDOG1_WSR = 0x5555u;
    WDOG1_WSR = 0xAAAAu;
}

#elif defined(NV_BOARD_ESP32)
/* The ESP-IDF task watchdog on the loop task (the task that calls hal_watchdog_start): a panic
 * and reset when it goes longer than the timeout without esp_task_wdt_reset(). */
static bool wd_task_added;
static void hw_watchdog_start(uint32_t timeout_ms)
{
    if (timeout_ms == 0) {
        if (wd_task_added) esp_task_wdt_delete(NULL);
        wd_task_added = false;
        return;
    }
    uint32_t s = (timeout_ms + 999u) / 1000u;
#if defined(ESP_IDF_VERSION_MAJOR) && ESP_IDF_VERSION_MAJOR >= 5
    esp_task_wdt_config_t cfg = {};
    cfg.timeout_ms = s * 1000u;
    cfg.trigger_panic = true;
    if (esp_task_wdt_reconfigure(&cfg) != ESP_OK) esp_task_wdt_init(&cfg);
#else
    esp_task_wdt_init(s, true);   /* IDF 4: also reconfigures a watchdog already running */
#endif
    if (!wd_task_added) wd_task_added = esp_task_wdt_add(NULL) == ESP_OK;
}
static void hw_watchdog_kick(void)
{
    if (wd_task_added) esp_task_wdt_reset();
}

#elif defined(NV_BOARD_OPENRB150)
/* SAMD21 WDT (datasheet, WDT and GCLK): clocked by generic clock generator 2 from the 32.768 kHz
 * ultra-low-power oscillator divided by 32 (2^(DIV+1), DIV = 4), 1.024 kHz; generator 2 is one
 * the Arduino core leaves unused. The period is 8 << PER cycles, PER 0 .. 11 (7.8 ms .. 16 s).
 * A clear must finish synchronising (a few WDT clocks) before the next is taken, so a kick while
 * one is pending is skipped: the pending one restarts the period anyway. */
static void hw_watchdog_start(uint32_t timeout_ms)
{
    WDT->CTRL.reg = 0;
    while (WDT->STATUS.bit.SYNCBUSY) {
    }
    if (timeout_ms == 0) return;
    GCLK->GENDIV.reg = GCLK_GENDIV_ID(2) | GCLK_GENDIV_DIV(4);
    GCLK->GENCTRL.reg = GCLK_GENCTRL_ID(2) | GCLK_GENCTRL_GENEN | GCLK_GENCTRL_SRC_OSCULP32K |
                        GCLK_GENCTRL_DIVSEL;
    while (GCLK->STATUS.bit.SYNCBUSY) {
    }
    GCLK->CLKCTRL.reg = GCLK_CLKCTRL_ID_WDT | GCLK_CLKCTRL_CLKEN | GCLK_CLKCTRL_GEN_GCLK2;
    uint32_t cycles = (timeout_ms * 1024u + 999u) / 1000u, per = 0;
    while (per < 11u && (8u << per) < cycles) per++;
    WDT->CONFIG.reg = (uint8_t)WDT_CONFIG_PER(per);
    WDT->CTRL.reg = WDT_CTRL_ENABLE;
    while (WDT->STATUS.bit.SYNCBUSY) {
    }
}
static void hw_watchdog_kick(void)
{
    if (!WDT->STATUS.bit.SYNCBUSY) WDT->CLEAR.reg = WDT_CLEAR_CLEAR_KEY;
}
#endif

/* ---------------------------------------------------------------------------------------
 * hal.h
 * --------------------------------------------------------------------------------------- */

/* ---------------------------------------------------------------------------------------
 * IMU: a Bosch BNO055 over I2C (datasheet BST-BNO055-DS000-14, section 4 register map)
 * --------------------------------------------------------------------------------------- */

#if NV_IMU_BNO055
#define BNO_CHIP_ID      0x00u   /* reads 0xA0 */
#define BNO_GYR_DATA_X   0x14u   /* gyro X, Y, Z at 0x14..0x19, then Euler heading, roll,
                                    pitch at 0x1A..0x1F: one 12-byte burst reads them all */
#define BNO_UNIT_SEL     0x3Bu
#define BNO_OPR_MODE     0x3Du
#define BNO_MODE_CONFIG  0x00u
#define BNO_MODE_NDOF    0x0Cu   /* fusion of accelerometer, gyro and magnetometer */

static bool imu_ok;

static void imu_wait_ms(uint32_t ms)
{
    uint32_t t0 = micros();
    while ((uint32_t)(micros() - t0) < ms * 1000u) {
    }
}

static bool bno_write(uint8_t reg, uint8_t v)
{
    Wire.beginTransmission((uint8_t)NV_BNO055_ADDR);
    Wire.write(reg);
    Wire.write(v);
    return Wire.endTransmission() == 0;
}

static bool bno_read(uint8_t reg, uint8_t *buf, uint8_t n)
{
    Wire.beginTransmission((uint8_t)NV_BNO055_ADDR);
    Wire.write(reg);
    if (Wire.endTransmission(false) != 0) return false;
    if (Wire.requestFrom((uint8_t)NV_BNO055_ADDR, n) != n) return false;
    for (uint8_t k = 0; k < n; k++) {
        int c = Wire.read();
        if (c < 0) return false;
        buf[k] = (uint8_t)c;
    }
    return true;
}

/* Chip ID, then CONFIG mode, units (UNIT_SEL 0: degrees, dps, Windows orientation: 16 LSB a
 * degree and a dps, tables 3-22 and 3-29), then NDOF. Switching from CONFIG takes 7 ms, to it
 * 19 ms (table 3-6); the chip needs 650 ms from power-on before it answers (table 0-2), which
 * the board's own boot and USB enumeration take. */
static bool imu_begin(void)
{
    Wire.begin();
    Wire.setClock(400000u);
    uint8_t id = 0;
    if (!bno_read(BNO_CHIP_ID, &id, 1) || id != 0xA0u) return false;
    if (!bno_write(BNO_OPR_MODE, BNO_MODE_CONFIG)) return false;
    imu_wait_ms(20);
    if (!bno_write(BNO_UNIT_SEL, 0x00u)) return false;
    if (!bno_write(BNO_OPR_MODE, BNO_MODE_NDOF)) return false;
    imu_wait_ms(10);
    return true;
}

bool hal_imu_present(void) { return imu_ok; }

bool hal_imu_read(int16_t out_deg16[4])
{
    uint8_t b[12];
    if (!imu_ok || !bno_read(BNO_GYR_DATA_X, b, sizeof b)) return false;
    /* little-endian signed words: gyro x, y, z, heading, roll, pitch */
    int16_t w[6];
    for (int k = 0; k < 6; k++) w[k] = (int16_t)(uint16_t)(b[2 * k] | (b[2 * k + 1] << 8));
    out_deg16[0] = w[5];   /* pitch */
    out_deg16[1] = w[4];   /* roll */
    out_deg16[2] = w[1];   /* pitch rate: about the y axis */
    out_deg16[3] = w[0];   /* roll rate: about the x axis */
    return true;
}
#else
bool hal_imu_present(void) { return false; }

bool hal_imu_read(int16_t out_deg16[4])
{
    (void)out_deg16;
    return false;
}
#endif

bool hal_init(void)
{
#if defined(NV_BOARD_ESP32)
    Serial.setRxBufferSize(1024);   /* a whole upload chunk frame (~270 bytes) and more */
#endif
    Serial.begin(NV_LINK_BAUD);
#if defined(NV_BOARD_ESP32)
    pinMode(NV_ESP32_BUS_DIR_PIN, OUTPUT);
    bus_tx_off();
#elif defined(NV_BOARD_OPENRB150)
    pinMode(NV_OPENRB_DXL_PWR_PIN, OUTPUT);
    digitalWrite(NV_OPENRB_DXL_PWR_PIN, HIGH);   /* servo power from VIN onto the DXL ports */
#if NV_OPENRB_DXL_DIR_PIN >= 0
    pinMode(NV_OPENRB_DXL_DIR_PIN, OUTPUT);
    bus_tx_off();
#endif
#endif
    bus_begin(bus_baud);
    echo_len = echo_pos = 0;
    rxq_head = rxq_n = 0;
#if NV_IMU_BNO055
    imu_ok = imu_begin();
#endif
    return storage_begin();
}

uint32_t hal_time_us(void)
{
    uint32_t now = micros();
    watchdog_check(now);
    return now;
}

void hal_wait_until_us(uint32_t deadline_us)
{
    while ((int32_t)(hal_time_us() - deadline_us) < 0) {
        bus_pump();   /* keep the UART's small buffer drained while we idle */
        yield();
    }
}

bool hal_bus_set_baud(uint32_t baud)
{
    /* the SAMD21 SERCOM, the ESP32 UART and the i.MX RT LPUART all make 9600 .. 1 Mbps
     * within 2 %; above that only the Teensy and the ESP32 do (OpenRB-150: 1 Mbps max) */
#if defined(NV_BOARD_OPENRB150)
    if (baud < 9600u || baud > 1000000u) return false;
#else
    if (baud < 9600u || baud > 4500000u) return false;
#endif
    if (baud == bus_baud) return true;
    BUS.flush();
    bus_baud = baud;
    bus_begin(baud);
    echo_len = echo_pos = 0;
    return true;
}

void hal_bus_write(const uint8_t *data, size_t len)
{
    bus_pump();   /* what came before this packet stays before it */
    echo_release();
    bus_tx_on();
    BUS.write(data, len);
    BUS.flush();   /* returns after the last stop bit */
    bus_tx_off();
    size_t n = len < sizeof echo_buf ? len : sizeof echo_buf;
    memcpy(echo_buf, data, n);
    echo_len = n;
    echo_pos = 0;
    /* the echo is complete in the UART now; give its last bytes two byte-times (plus the
     * margin an RX FIFO timeout needs) to reach the buffer */
    uint32_t byte_us = (10000000u + bus_baud - 1u) / bus_baud;
    echo_until_us = micros() + 2u * byte_us + 100u;
}

size_t hal_bus_read(uint8_t *buf, size_t cap)
{
    bus_pump();
    size_t k = 0;
    while (k < cap && rxq_n > 0) {
        buf[k++] = rxq[rxq_head];
        rxq_head = (rxq_head + 1u) % sizeof rxq;
        rxq_n--;
    }
    return k;
}

size_t hal_link_write(const uint8_t *data, size_t len)
{
    int room = Serial.availableForWrite();
    if (room <= 0) return 0;
    size_t n = len < (size_t)room ? len : (size_t)room;
    return Serial.write(data, n);
}

size_t hal_link_read(uint8_t *buf, size_t cap)
{
    size_t k = 0;
    while (k < cap && Serial.available() > 0) {
        int c = Serial.read();
        if (c < 0) break;
        buf[k++] = (uint8_t)c;
    }
    return k;
}

uint32_t hal_storage_size(void) { return storage_bytes(); }

bool hal_storage_read(uint32_t offset, uint8_t *buf, size_t len)
{
    uint32_t size = storage_bytes();
    if (offset > size || len > size - offset) return false;
    return storage_read(offset, buf, len);
}

bool hal_storage_write(uint32_t offset, const uint8_t *data, size_t len)
{
    uint32_t size = storage_bytes();
    if (offset > size || len > size - offset) return false;
    return storage_write(offset, data, len);
}

void hal_watchdog_start(uint32_t timeout_ms)
{
    hw_watchdog_start(timeout_ms);
    wd_armed = false;
    wd_timeout_us = timeout_ms * 1000u;
    wd_last_kick_us = micros();
    wd_armed = timeout_ms != 0;
#if defined(NV_BOARD_TEENSY41)
    wd_timer.end();
    if (timeout_ms != 0) wd_timer.begin(wd_isr, NV_WATCHDOG_CHECK_MS * 1000u);
#endif
}

void hal_watchdog_kick(void)
{
    hw_watchdog_kick();
    wd_last_kick_us = micros();
}

const char *hal_board_name(void) { return NV_BOARD_NAME; }
