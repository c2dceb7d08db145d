/* nervo_main.cpp - the Nervo firmware as an Arduino sketch (PlatformIO envs teensy41, esp32dev,
 * openrb150): setup() brings up the HAL and the application, loop() runs one poll of it.
 * Every port does the same three calls (nv_app.h): hal_init(), nv_app_init() once,
 * nv_app_poll() forever. docs/boards/<board>.md. */
#include <Arduino.h>

#include "hal_arduino.h"

extern "C" {
#include "hal.h"
#include "nv_app.h"
}

#if defined(NV_BOARD_TEENSY41)
/* two slots, each a header block and the largest image the app accepts, after the two servo-map
 * copies (nv_app.c, nv_slots.h) */
static_assert(NV_TEENSY_STORAGE_BYTES >= 2u * NV_APP_MAP_COPY_BYTES +
                                         2u * (NV_SLOTS_HEADER_BYTES + NV_APP_MAX_IMAGE),
              "NV_TEENSY_STORAGE_BYTES cannot hold two slots of NV_APP_MAX_IMAGE");
#endif

/* 21 KB on the OpenRB-150 (12 joints, 3 KB images), about 38 KB with the defaults: static,
 * never on the stack. */
static nv_app_t app;
static bool app_ok;

void setup()
{
    app_ok = hal_init();
    if (!app_ok) return;   /* storage did not start: loop() blinks, nothing drives the bus */
    nv_app_config_t cfg;
    cfg.storage_erase_block = NV_STORAGE_ERASE_BLOCK;
    cfg.bus_margin_us = NV_BUS_MARGIN_US;
    cfg.idle_us = NV_IDLE_US;
    cfg.upload_while_running = NV_UPLOAD_WHILE_RUNNING;
    nv_app_init(&app, &cfg);
}

void loop()
{
    if (app_ok) {
        nv_app_poll(&app);
        return;
    }
#ifdef LED_BUILTIN
    /* hal_init failed: blink fast so the board says so without a host */
    pinMode(LED_BUILTIN, OUTPUT);
    digitalWrite(LED_BUILTIN, (millis() / 100u) % 2u ? HIGH : LOW);
#endif
}
