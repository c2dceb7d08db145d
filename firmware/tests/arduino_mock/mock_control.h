/* mock_control.h - what test_hal_arduino.cpp sets and reads in the mock Arduino world. */
#ifndef NV_MOCK_CONTROL_H
#define NV_MOCK_CONTROL_H

#include <setjmp.h>
#include <stddef.h>
#include <stdint.h>

#include <vector>

struct mock_uart {
    std::vector<uint8_t> rx;       /* bytes the UART has received, oldest first */
    std::vector<uint8_t> wire;     /* every byte sent */
    std::vector<int> dir_at_byte;  /* ESP32: direction pin level while each byte was sent */
    bool echo = false;             /* the UART hears what it sends */
    uint32_t baud = 0;
    uint32_t format = 0;
    int begins = 0;
    int dir_pin = -1;              /* Teensy transmitterEnable */
};

extern mock_uart mock_bus;          /* Serial1 (Teensy) or HardwareSerial(2) (ESP32) */
extern mock_uart mock_link;         /* the USB serial: rx = from the host, wire = to it */
extern int mock_link_room;          /* availableForWrite() of the link */
extern uint32_t mock_now_us;        /* micros(); every call advances it by mock_step_us */
extern uint32_t mock_step_us;
extern int mock_pin_level[64];
extern int mock_nvs_puts;           /* Preferences::putBytes calls */
extern void (*mock_timer_fn)();     /* Teensy IntervalTimer callback */
extern jmp_buf mock_reset_jump;     /* a board reset longjmps here with 1 */
extern bool mock_reset_armed;

/* hardware watchdogs: ESP32 task watchdog (esp_task_wdt_*) */
extern uint32_t mock_twdt_timeout_s;
extern bool mock_twdt_added;
extern int mock_twdt_resets;

void mock_reset_world(void);

#endif
