/* nv_app_cmd.c - the robot commands the link server hands to the application: START, STOP,
 * ESTOP, TELEMETRY, SERVO_MAP_GET, SERVO_MAP_SET, STATUS (docs/firmware.md "Commands"). Uploads,
 * ACTIVATE, INFO, sessions and bad frames are nv_link_server's. */
#include "hal.h"
#include "nv_app_internal.h"

nv_link_err_t nv_app_command(void *ctx, uint8_t cmd, const uint8_t *payload, uint16_t n,
                             uint8_t *reply, uint16_t cap, uint16_t *reply_n, const char **text)
{
    nv_app_t *a = ctx;
    *reply_n = 0;
    switch (cmd) {
    case NV_LINK_START:
        if (n != 0) return NV_LINK_E_PAYLOAD;
        return nv_app_start(a, text);
    case NV_LINK_STOP:
        if (n != 0) return NV_LINK_E_PAYLOAD;
        if (nv_app_moving(a)) nv_app_stop(a, NV_STOP_HOST, 0xFFu, 0);
        return NV_LINK_OK;
    case NV_LINK_ESTOP:
        if (n != 0) return NV_LINK_E_PAYLOAD;
        /* whatever the state: torque off now */
        nv_app_stop(a, NV_STOP_ESTOP, 0xFFu, 0);
        return NV_LINK_OK;
    case NV_LINK_TELEMETRY:
        if (n != 2) {
            *text = "TELEMETRY takes a u16 period in ms (0 stops the stream)";
            return NV_LINK_E_PAYLOAD;
        }
        a->telemetry_period_ms = nv_rd16(payload);
        a->next_telemetry_us = hal_time_us();
        /* a host that tunes in after a stop still learns why */
        a->stop_event_pending = a->telemetry_period_ms != 0 && a->stop_reason != NV_STOP_NONE;
        return NV_LINK_OK;
    case NV_LINK_SERVO_MAP_GET: {
        if (n != 0) return NV_LINK_E_PAYLOAD;
        if (!a->map_valid) {
            *text = "no servo map stored: send SERVO_MAP_SET first";
            return NV_LINK_E_STATE;
        }
        size_t m = nv_servo_map_encode(&a->map, reply, cap);
        if (m == 0) return NV_LINK_E_PAYLOAD;
        *reply_n = (uint16_t)m;
        return NV_LINK_OK;
    }
    case NV_LINK_SERVO_MAP_SET: {
        if (nv_app_moving(a)) return NV_LINK_E_BUSY;
        nv_servo_map_t m;
        const char *why;
        if (!nv_servo_map_decode(payload, n, &m, &why)) {
            nv_app_text_clear(a->text);
            nv_app_text_add(a->text, sizeof a->text, why);
            if (m.error_joint != 0xFFu) {
                nv_app_text_add(a->text, sizeof a->text, " (joint ");
                nv_app_text_uint(a->text, sizeof a->text, m.error_joint);
                nv_app_text_add(a->text, sizeof a->text, ", servo ID ");
                nv_app_text_uint(a->text, sizeof a->text, m.joint[m.error_joint].servo_id);
                nv_app_text_add(a->text, sizeof a->text, ")");
            }
            *text = a->text;
            return NV_LINK_E_PAYLOAD;
        }
        /* a map for the loaded gait's body must keep its ticks inside the gait's limits (a map
         * for another body is taken: that gait then cannot START, nor be activated again) */
        if (a->gait_loaded && m.n_joints == a->ctrl.n_joints) {
            bool same_body = true;
            for (uint8_t j = 0; j < m.n_joints; j++)
                same_body = same_body && m.joint[j].servo_id == a->body.servo_id[j];
            if (same_body && !nv_app_gait_fits_map(a, &m, &a->ctrl, &a->body)) {
                *text = a->text;
                return NV_LINK_E_PAYLOAD;
            }
        }
        if (!nv_app_map_store(a, &m)) {
            *text = "could not write the servo map to storage";
            return NV_LINK_E_STORAGE;
        }
        a->map = m;
        a->map_valid = true;
        nv_app_bus_setup(a);
        return NV_LINK_OK;
    }
    case NV_LINK_STATUS: {
        /* state u8, reason u8, servo ID u8 (0xFF none), its error byte u8, ticks u32, then the
         * stop text (docs/host_link.md "STATUS reply"): INFO has the code only */
        if (n != 0) return NV_LINK_E_PAYLOAD;
        if (cap < 8u) return NV_LINK_E_PAYLOAD;
        reply[0] = a->state;
        reply[1] = a->stop_reason;
        reply[2] = a->stop_servo_id;
        reply[3] = a->stop_error_byte;
        nv_le32(reply + 4, a->ticks);
        const char *t = a->stop_text[0] ? a->stop_text : nv_app_stop_text(a->stop_reason);
        uint16_t k = 8;
        while (*t && k < cap) reply[k++] = (uint8_t)*t++;
        *reply_n = k;
        return NV_LINK_OK;
    }
    default:
        return NV_LINK_E_COMMAND;
    }
}
