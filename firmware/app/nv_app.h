/* nv_app.h - the firmware application: the safe control loop and the host-link commands, in
 * portable C11 over firmware/core and hal.h only (no board header, no heap, no floating point).
 * Every port's main() calls hal_init(), nv_app_init() once, then nv_app_poll() forever.
 * docs/firmware.md has the state machine, the stop reasons, the loop and the payloads.
 *
 * One poll: kick the watchdog, move link bytes (nv_link_server: frames, sessions, uploads),
 * run the control tick if it is due, send telemetry if it is due, idle until the next thing.
 * The tick runs every step_us of the loaded gait (its integration step is the control period):
 *   read the servos (Fast Sync Read, Sync Read for those that lack it; Read on Protocol 1.0)
 *   -> the IMU, if the gait reads it (hal_imu_read: pitch, roll and their rates)
 *   -> terminals (present angle, velocity and load, Q16 rad, rad/s and N m; IMU rad, rad/s)
 *   -> soft start (move to the gait's initial pose) or nv_ctrl_tick
 *   -> clamp to the joint limits and to the max joint speed -> ticks, clamped to the tick
 *      limits -> Sync Write of the goal positions.
 */
#ifndef NV_APP_H
#define NV_APP_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "nv_ctrl.h"
#include "nv_dxl.h"
#include "nv_gait.h"
#include "nv_link.h"
#include "nv_link_server.h"
#include "nv_servo_map.h"
#include "nv_slots.h"

#define NV_APP_FW_MAJOR 0u
#define NV_APP_FW_MINOR 1u
#define NV_APP_FW_PATCH 0u

#ifndef NV_APP_MAX_IMAGE
/* Largest gait image the RAM buffers hold (two of them: running + staging). 8 KB holds a
 * 12-joint gait with ~2 KB of programs; a small board (OpenRB-150, 32 KB SRAM) sets less. */
#define NV_APP_MAX_IMAGE 8192u
#endif
#ifndef NV_APP_TXQ_BYTES
#define NV_APP_TXQ_BYTES 2048u
#endif
/* Bytes of storage the servo map takes before the gait slots: two copies of 256 bytes. */
#define NV_APP_MAP_COPY_BYTES 256u
/* An empty bus read idles this long before the next try (and lets lockstep time advance). */
#define NV_APP_BUS_POLL_US 20u

/* Run states, as INFO reports them (nv_link_info_t.run_state). */
enum nv_run_state {
    NV_RUN_IDLE = 0,        /* booted, nothing started */
    NV_RUN_SOFT_START = 1,  /* moving slowly to the gait's initial pose */
    NV_RUN_RUNNING = 2,     /* the oscillators drive the joints */
    NV_RUN_STOPPED = 3,     /* stopped (STOP or a fault): held or limp, see stop_reason */
    NV_RUN_ESTOPPED = 4,    /* ESTOP: torque off */
};

/* Why the loop last stopped (INFO stop_reason, TELEMETRY). Texts: nv_app_stop_text. */
enum nv_stop_reason {
    NV_STOP_NONE = 0,
    NV_STOP_HOST = 1,         /* STOP from the host */
    NV_STOP_ESTOP = 2,        /* ESTOP from the host */
    NV_STOP_SERVO_ALERT = 3,  /* a servo set its hardware-error (alert) bit */
    NV_STOP_BUS_SILENT = 4,   /* a servo failed bus_fail_limit reads in a row */
    NV_STOP_WATCHDOG = 5,     /* a tick came later than watchdog_ms past its deadline */
    NV_STOP_IMU_SILENT = 6,   /* the IMU failed bus_fail_limit reads in a row */
};

/* The IMU's 4 terminals (hal_imu_read), after the loads or the velocities. */
#define NV_APP_IMU_TERMINALS 4u

/* TELEMETRY_DATA record kinds (byte 0 of the payload). */
#define NV_TELEM_SAMPLE 1u
#define NV_TELEM_STOP   2u
#define NV_TELEM_IMU    3u        /* after each sample while the gait reads the IMU */
#define NV_TELEM_IMU_BYTES 22u
#define NV_TELEM_SAMPLE_HEADER 28u
#define NV_TELEM_SAMPLE_JOINT  14u

/* What differs between ports. */
typedef struct nv_app_config {
    uint32_t storage_erase_block;   /* the storage's erase unit (1 for RAM, a file, EEPROM) */
    uint32_t bus_margin_us;         /* slack added to every bus timeout (USB adapters: ~1000) */
    uint32_t idle_us;               /* longest idle of one poll when nothing is due */
    bool upload_while_running;      /* false on flash that stalls the CPU while it writes */
} nv_app_config_t;

typedef struct nv_app {
    nv_app_config_t cfg;
    /* storage: servo map copies at 0, then the slots */
    uint32_t slots_offset;
    nv_slots_t slots;
    nv_link_server_t link;
    nv_dxl_bus_t bus;
    nv_servo_map_t map;
    bool map_valid;

    /* the gait: running controller, and the staging one an upload or ACTIVATE is checked in */
    bool gait_loaded;
    uint8_t active_slot;
    uint32_t period_us;              /* the gait's step_us */
    uint32_t image_len;              /* bytes of the running gait's image */
    uint32_t staging_len;            /* bytes of the staged one */
    nv_body_sig_t body;
    nv_ctrl_t ctrl;
    nv_ctrl_t staging_ctrl;
    uint32_t staging_period_us;
    nv_gait_decoded_t decoded;       /* nv_gait_load_ex scratch (kept off the stack) */
    uint8_t *image;                  /* bytes ctrl's programs point into */
    uint8_t *staging;                /* the other buffer */
    uint8_t image_buf[2][NV_APP_MAX_IMAGE];
    nv_gait_err_t load_err;          /* why the last image (boot, commit, ACTIVATE) was refused */

    /* the loop */
    uint8_t state;                   /* enum nv_run_state */
    uint8_t stop_reason;             /* enum nv_stop_reason */
    uint8_t stop_servo_id;           /* the servo behind SERVO_ALERT / BUS_SILENT, else 0xFF */
    uint8_t stop_error_byte;         /* its last status error byte */
    bool armed;                      /* goals set to the present pose and torque on */
    uint32_t next_tick_us;
    uint32_t ticks;
    uint32_t overruns;
    uint32_t tick_start_us;
    uint32_t tick_us;                /* duration of the last tick: read + compute + write */
    q16_t max_step_rad;              /* max joint speed * period */
    q16_t soft_step_rad;             /* soft-start speed * period */
    q16_t lo_rad[NV_MAX_JOINTS], hi_rad[NV_MAX_JOINTS];   /* gait limits within tick limits */
    q16_t init_rad[NV_MAX_JOINTS];   /* the gait's initial pose */
    q16_t present_rad[NV_MAX_JOINTS];
    q16_t present_rad_s[NV_MAX_JOINTS];
    int32_t present_ticks[NV_MAX_JOINTS];
    int16_t load_raw[NV_MAX_JOINTS];
    q16_t goal_rad[NV_MAX_JOINTS];
    int32_t goal_ticks[NV_MAX_JOINTS];
    q16_t osc[NV_MAX_JOINTS];        /* oscillator output y_ext - y_flex per joint */
    q16_t terminals[NV_MAX_TERMINALS];
    uint32_t alerts_seen[NV_MAX_JOINTS];   /* the bus counters' alerts at START */
    uint16_t fail_run[NV_MAX_JOINTS];      /* failed reads in a row, per joint */
    bool imu_used;                   /* the gait reads the IMU: terminals imu_base..+3 */
    uint8_t imu_base;                /* 2J (no loads) or 3J (after the loads) */
    int16_t imu_deg16[NV_APP_IMU_TERMINALS];   /* last good reading (held over a failure) */
    uint16_t imu_fail_run;           /* failed IMU reads in a row */
    uint32_t imu_fails;              /* failed IMU reads since START */

    /* telemetry */
    uint16_t telemetry_period_ms;
    uint32_t next_telemetry_us;
    bool stop_event_pending;
    uint32_t telemetry_dropped;

    /* link output queue: whole frames, written as fast as hal_link_write takes them */
    uint16_t txq_head, txq_len;
    uint8_t rx_pos, rx_n;            /* link bytes read but not yet fed (queue was full) */
    uint8_t rx_buf[64];
    uint8_t txq[NV_APP_TXQ_BYTES];
    char text[200];                  /* texts handed to the link server (live until the reply) */
    char stop_text[160];             /* reason text + servo, for the TELEMETRY stop record */
} nv_app_t;

/* Set up storage, the link and the bus, read the servo map, load the boot gait (falling back
 * to the other slot if the newest one does not verify), arm the watchdog. Call after
 * hal_init(). The app starts IDLE: nothing moves until START. */
void nv_app_init(nv_app_t *app, const nv_app_config_t *cfg);

/* One pass of the main loop (never blocks longer than cfg.idle_us past a due tick). */
void nv_app_poll(nv_app_t *app);

/* The text of a stop reason, e.g. for a host without the table. Never NULL. */
const char *nv_app_stop_text(uint8_t reason);

#endif /* NV_APP_H */
