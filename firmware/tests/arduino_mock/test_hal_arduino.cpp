/* test_hal_arduino.cpp - firmware/hal/arduino/hal_arduino.cpp on the mock Arduino world
 * (mock_arduino.cpp), built once for NV_BOARD_TEENSY41 and once for NV_BOARD_ESP32 by
 * `make arduino-check`. What it shows, on the model: the echo filter drops exactly a packet's
 * echo and never a reply, even one that starts like the request; bytes keep their order; the
 * ESP32 direction pin is high for every byte sent and low after; the link never takes more
 * than the USB room; storage reads back across page boundaries and refuses out-of-range
 * requests; the watchdog resets the board only when the loop stops kicking. */
#include <stdio.h>
#include <string.h>

#include "Arduino.h"
#include "hal_arduino.h"
#include "mock_control.h"

extern "C" {
#include "hal.h"
}

static int failures, checks;
#define CHECK(c)                                                                              \
    do {                                                                                      \
        checks++;                                                                             \
        if (!(c)) {                                                                           \
            failures++;                                                                       \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #c);             \
        }                                                                                     \
    } while (0)

static const uint8_t PING[10] = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E};
/* ping reply of ID 1, XL330-M288, firmware 0x26 (docs/field_notes.md "DYNAMIXEL") */
static const uint8_t PONG[14] = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00,
                                 0x55, 0x00, 0xB0, 0x04, 0x26, 0xDE, 0xD4};

static void fresh(bool echo)
{
    mock_reset_world();
    mock_now_us = 1000;
    mock_step_us = 1;
    mock_link_room = 1 << 20;
    CHECK(hal_init());
    mock_bus.echo = echo;
}

static void rx_push(const uint8_t *b, size_t n) { mock_bus.rx.insert(mock_bus.rx.end(), b, b + n); }

static size_t read_all(uint8_t *out, size_t cap)
{
    size_t n = 0, got;
    do {
        got = hal_bus_read(out + n, cap - n);
        n += got;
    } while (got > 0 && n < cap);
    return n;
}

static void test_echo_dropped_reply_kept(void)
{
    fresh(true);
    hal_bus_write(PING, sizeof PING);
    CHECK(mock_bus.wire.size() == sizeof PING);
    CHECK(memcmp(mock_bus.wire.data(), PING, sizeof PING) == 0);
    rx_push(PONG, sizeof PONG);
    uint8_t got[64];
    size_t n = read_all(got, sizeof got);
    CHECK(n == sizeof PONG);
    CHECK(memcmp(got, PONG, sizeof PONG) == 0);
}

static void test_no_echo_reply_with_the_requests_prefix(void)
{
    /* a board that does not hear itself: the reply's first five bytes equal the request's */
    fresh(false);
    hal_bus_write(PING, sizeof PING);
    rx_push(PONG, 5);
    uint8_t got[64];
    CHECK(hal_bus_read(got, sizeof got) == 0);   /* held: could still be the echo */
    rx_push(PONG + 5, sizeof PONG - 5);
    size_t n = read_all(got, sizeof got);
    CHECK(n == sizeof PONG);
    CHECK(memcmp(got, PONG, sizeof PONG) == 0);
}

static void test_held_bytes_released_when_the_window_ends(void)
{
    fresh(false);
    hal_bus_write(PING, sizeof PING);
    rx_push(PONG, 3);   /* FF FF FD, then the line goes quiet */
    uint8_t got[16];
    CHECK(hal_bus_read(got, sizeof got) == 0);
    mock_now_us += 1000;   /* far past two byte-times at 1 Mbps */
    size_t n = read_all(got, sizeof got);
    CHECK(n == 3);
    CHECK(memcmp(got, PONG, 3) == 0);
}

static void test_late_reply_never_held(void)
{
    /* the servo answers after its 500 us return delay: by then the echo window is over */
    fresh(false);
    hal_bus_write(PING, sizeof PING);
    mock_now_us += 500;
    rx_push(PONG, 5);
    uint8_t got[16];
    CHECK(hal_bus_read(got, sizeof got) == 5);
    CHECK(memcmp(got, PONG, 5) == 0);
}

static void test_bytes_before_a_packet_stay_before_it(void)
{
    fresh(true);
    const uint8_t stale[2] = {0xAA, 0x55};
    rx_push(stale, 2);
    hal_bus_write(PING, sizeof PING);
    rx_push(PONG, sizeof PONG);
    uint8_t got[64];
    size_t n = read_all(got, sizeof got);
    CHECK(n == 2 + sizeof PONG);
    CHECK(got[0] == 0xAA && got[1] == 0x55);
    CHECK(memcmp(got + 2, PONG, sizeof PONG) == 0);
}

static void test_two_packets_in_a_row(void)
{
    /* a broadcast write gets no reply: its echo must not eat the next packet's */
    fresh(true);
    hal_bus_write(PING, sizeof PING);
    hal_bus_write(PING, sizeof PING);
    rx_push(PONG, sizeof PONG);
    uint8_t got[64];
    size_t n = read_all(got, sizeof got);
    CHECK(n == sizeof PONG);
    CHECK(memcmp(got, PONG, sizeof PONG) == 0);
}

static void test_baud(void)
{
    fresh(false);
    CHECK(mock_bus.baud == NV_BUS_BAUD_DEFAULT);
    CHECK(hal_bus_set_baud(57600));
    CHECK(mock_bus.baud == 57600u);
    CHECK(!hal_bus_set_baud(0));
    CHECK(mock_bus.baud == 57600u);
#if defined(NV_BOARD_TEENSY41)
    CHECK(mock_bus.format == (SERIAL_8N1 | SERIAL_HALF_DUPLEX));
#endif
}

static void test_direction_pin(void)
{
#if defined(NV_BOARD_ESP32)
    fresh(false);
    CHECK(mock_pin_level[NV_ESP32_BUS_DIR_PIN] == !NV_ESP32_BUS_DIR_TX_LEVEL);
    hal_bus_write(PING, sizeof PING);
    CHECK(mock_bus.dir_at_byte.size() == sizeof PING);
    for (size_t k = 0; k < mock_bus.dir_at_byte.size(); k++)
        CHECK(mock_bus.dir_at_byte[k] == NV_ESP32_BUS_DIR_TX_LEVEL);
    CHECK(mock_pin_level[NV_ESP32_BUS_DIR_PIN] == !NV_ESP32_BUS_DIR_TX_LEVEL);
#endif
}

static void test_link(void)
{
    fresh(false);
    const uint8_t frame[10] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10};
    mock_link_room = 4;
    CHECK(hal_link_write(frame, sizeof frame) == 4);
    mock_link_room = 0;
    CHECK(hal_link_write(frame, sizeof frame) == 0);
    CHECK(mock_link.wire.size() == 4);
    mock_link.rx.assign(frame, frame + 6);
    uint8_t got[4];
    CHECK(hal_link_read(got, sizeof got) == 4);
    CHECK(got[0] == 1 && got[3] == 4);
    CHECK(hal_link_read(got, sizeof got) == 2);
    CHECK(hal_link_read(got, sizeof got) == 0);
}

static void test_storage(void)
{
    fresh(false);
    uint32_t size = hal_storage_size();
#if defined(NV_BOARD_TEENSY41)
    CHECK(size == NV_TEENSY_STORAGE_BYTES);
#else
    CHECK(size == NV_ESP32_STORAGE_BYTES);
#endif
    uint8_t b[40];
    CHECK(hal_storage_read(0, b, sizeof b));
    for (size_t k = 0; k < sizeof b; k++) CHECK(b[k] == 0xFF);   /* fresh storage is erased */
    uint8_t data[40];
    for (size_t k = 0; k < sizeof data; k++) data[k] = (uint8_t)(7 * k + 1);
    CHECK(hal_storage_write(240, data, sizeof data));   /* across the 256-byte page at 256 */
    memset(b, 0, sizeof b);
    CHECK(hal_storage_read(240, b, sizeof b));
    CHECK(memcmp(b, data, sizeof data) == 0);
    CHECK(hal_storage_read(236, b, 4));   /* the neighbours are untouched */
    CHECK(b[0] == 0xFF && b[3] == 0xFF);
    CHECK(hal_storage_read(280, b, 4));
    CHECK(b[0] == 0xFF && b[3] == 0xFF);
    CHECK(hal_storage_write(size - 2, data, 2));
    CHECK(!hal_storage_write(size - 1, data, 2));
    CHECK(!hal_storage_read(size, b, 1));
    CHECK(!hal_storage_read(UINT32_MAX, b, 2));
#if defined(NV_BOARD_ESP32)
    int puts = mock_nvs_puts;
    CHECK(hal_storage_write(240, data, sizeof data));   /* same bytes: no NVS write */
    CHECK(mock_nvs_puts == puts);
#endif
}

static bool reset_happens(void (*body)(void))
{
    mock_reset_armed = true;
    if (setjmp(mock_reset_jump) != 0) {
        mock_reset_armed = false;
        return true;
    }
    body();
    mock_reset_armed = false;
    return false;
}

static void kicked_loop(void)
{
    hal_watchdog_start(10);
    for (int i = 0; i < 50; i++) {
        mock_now_us += 1000;   /* 1 ms a pass, 50 ms in all */
        hal_watchdog_kick();
        (void)hal_time_us();
#if defined(NV_BOARD_TEENSY41)
        if (mock_timer_fn) mock_timer_fn();
#endif
    }
}

static void stalled_loop(void)
{
    hal_watchdog_start(10);
    mock_now_us += 11000;
#if defined(NV_BOARD_TEENSY41)
    /* the timer interrupt fires on its own; the loop never reads the clock again */
    if (mock_timer_fn) mock_timer_fn();
#else
    (void)hal_time_us();
#endif
}

/* The chip's own watchdog is started at the first step at or above the app's timeout, and
 * every kick services it. */
static void test_hardware_watchdog(void)
{
    fresh(false);
#if defined(NV_BOARD_TEENSY41)
    hal_watchdog_start(1000);
    CHECK((WDOG1_WCR & WDOG_WCR_WDE) != 0);
    CHECK((WDOG1_WCR >> 8) == 1u);   /* (1 + 1) * 0.5 s */
    CHECK((CCM_CCGR3 & CCM_CCGR3_WDOG1(CCM_CCGR_ON)) == CCM_CCGR3_WDOG1(CCM_CCGR_ON));
    int before = WDOG1_WSR.services;
    hal_watchdog_kick();
    hal_watchdog_kick();
    CHECK(WDOG1_WSR.services == before + 2);
    hal_watchdog_start(1200);
    CHECK((WDOG1_WCR >> 8) == 2u);   /* 1.5 s: the step at or above 1.2 s */
#else
    hal_watchdog_start(1500);
    CHECK(mock_twdt_added && mock_twdt_timeout_s == 2u);
    int before = mock_twdt_resets;
    hal_watchdog_kick();
    CHECK(mock_twdt_resets == before + 1);
    hal_watchdog_start(0);
    CHECK(!mock_twdt_added);
#endif
}

static void test_watchdog(void)
{
    fresh(false);
    CHECK(!reset_happens(kicked_loop));
    CHECK(reset_happens(stalled_loop));
    hal_watchdog_start(0);   /* off again for what follows */
}

int main(void)
{
    test_echo_dropped_reply_kept();
    test_no_echo_reply_with_the_requests_prefix();
    test_held_bytes_released_when_the_window_ends();
    test_late_reply_never_held();
    test_bytes_before_a_packet_stay_before_it();
    test_two_packets_in_a_row();
    test_baud();
    test_direction_pin();
    test_link();
    test_storage();
    test_watchdog();
    test_hardware_watchdog();
    printf("test_hal_arduino (%s): %d checks, %d failed\n", hal_board_name(), checks, failures);
    return failures ? 1 : 0;
}
