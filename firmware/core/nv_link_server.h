/* nv_link_server.h - the firmware end of the host link: decodes frames one byte at a time,
 * keeps the sequence numbers, answers every bad frame with an error reply, runs the upload
 * into the A/B slots itself, and hands the robot's commands to the application.
 *
 * It never touches the control loop: a refused frame costs a reply and nothing else, so a
 * running gait keeps running whatever arrives on the line. docs/host_link.md says what it
 * answers to each command.
 *
 * Use: for each byte from hal_link_read, call nv_link_server_feed; when it returns n > 0,
 * write the n bytes at *reply to the host (hal_link_write, queuing what it does not take)
 * before the next call.
 */
#ifndef NV_LINK_SERVER_H
#define NV_LINK_SERVER_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "nv_link.h"
#include "nv_slots.h"

/* What the application (the control loop) decides. Every callback may be NULL. Texts
 * returned through `text` must be static strings. */
typedef struct nv_link_app {
    void *ctx;
    /* START, STOP, ESTOP, TELEMETRY, SERVO_MAP_GET, SERVO_MAP_SET, STATUS: act, write up to cap reply
     * bytes to reply and their count to *reply_n; return NV_LINK_OK or an error code. NULL:
     * those commands are answered with NV_LINK_E_COMMAND. */
    nv_link_err_t (*command)(void *ctx, uint8_t cmd, const uint8_t *payload, uint16_t n,
                             uint8_t *reply, uint16_t cap, uint16_t *reply_n, const char **text);
    /* INFO: fill what the server does not know (firmware version, run state, stop reason,
     * running slot and its gait's CRC, body signature, board name). The slots and the boot
     * slot are filled by the server. */
    void (*info)(void *ctx, nv_link_info_t *info);
    /* True if cmd (NV_LINK_UPLOAD_BEGIN or NV_LINK_ACTIVATE) must be refused now with
     * NV_LINK_E_BUSY, e.g. an upload on a flash that stalls the loop while it writes, or an
     * ACTIVATE while the robot moves. Asked before any storage is touched, so a refused
     * command changes nothing (in particular, a refused ACTIVATE leaves the boot slot). */
    bool (*busy)(void *ctx, uint8_t cmd);
    /* The slot the running (loaded) gait came from, NV_SLOTS_NONE if none: UPLOAD_BEGIN never
     * writes it, nor the boot slot (nv_slots_upload_target). NULL: no gait runs from a slot. */
    uint8_t (*running_slot)(void *ctx);
    /* Check the complete upload before it is sealed (e.g. nv_gait_load on a copy read with
     * nv_slots_read_pending). NV_LINK_OK or NV_LINK_E_IMAGE with a text. */
    nv_link_err_t (*verify)(void *ctx, const nv_slots_t *slots, uint32_t len, const char **text);
    /* ACTIVATE is verify first, then take. activate_check, after busy() said no and before
     * the slot becomes the boot slot: load the slot's gait and verify it (nv_gait_load into a
     * staging controller) without running it. An error refuses the ACTIVATE and storage is
     * left untouched, so the boot slot stays the one that booted (a slot can be valid in
     * storage yet fail nv_gait_load: sealed by another firmware version, or over a bad
     * image). NULL: every valid slot is accepted. */
    nv_link_err_t (*activate_check)(void *ctx, uint8_t slot, const char **text);
    /* ACTIVATE, once activate_check accepted the slot and nv_slots_activate made it the boot
     * slot: run the gait activate_check verified. Not called if nv_slots_activate failed
     * (the running gait then stays, and so does the boot slot). */
    void (*activate_take)(void *ctx, uint8_t slot);
} nv_link_app_t;

typedef struct nv_link_server_counters {
    uint32_t requests;         /* frames acted on */
    uint32_t repeats;          /* retries answered with the last reply */
    uint32_t stops_out_of_order;   /* ESTOP/STOP acted on outside the session's order */
    uint32_t refused;          /* frames refused by the decoder */
    uint32_t errors_sent;      /* error replies of any kind */
} nv_link_server_counters_t;

typedef struct nv_link_server {
    nv_link_rx_t rx;
    nv_link_session_t session;
    nv_slots_t *slots;
    nv_link_app_t app;
    nv_link_server_counters_t count;
    uint16_t telemetry_seq;
    uint16_t last_n;                       /* bytes of the last reply, for repeats */
    uint8_t last[NV_LINK_MAX_WIRE];        /* the last reply to an accepted request */
    uint8_t out[NV_LINK_MAX_WIRE];         /* an error reply or a telemetry frame */
} nv_link_server_t;

void nv_link_server_init(nv_link_server_t *s, nv_slots_t *slots, const nv_link_app_t *app);

/* Feed one byte from the host. Returns the length of a reply to send now (0 if none) and
 * points *reply at it; the bytes stay valid until the next call. */
size_t nv_link_server_feed(nv_link_server_t *s, uint8_t byte, const uint8_t **reply);

/* A TELEMETRY_DATA frame with the next stream sequence number; returns its length (0 if the
 * payload is too long) and points *frame at it. */
size_t nv_link_server_telemetry(nv_link_server_t *s, const uint8_t *payload, size_t n,
                                const uint8_t **frame);

#endif /* NV_LINK_SERVER_H */
