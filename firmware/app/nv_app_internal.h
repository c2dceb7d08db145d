/* nv_app_internal.h - what nv_app.c, nv_app_loop.c and nv_app_cmd.c share; not an API. */
#ifndef NV_APP_INTERNAL_H
#define NV_APP_INTERNAL_H

#include "nv_app.h"

static inline bool nv_app_moving(const nv_app_t *a)
{
    return a->state == NV_RUN_SOFT_START || a->state == NV_RUN_RUNNING;
}

/* nv_app.c */
void nv_app_text_clear(char *buf);
void nv_app_text_add(char *buf, size_t cap, const char *s);
void nv_app_text_uint(char *buf, size_t cap, uint32_t v);
void nv_app_text_hex8(char *buf, size_t cap, uint8_t v);
void nv_app_text_int(char *buf, size_t cap, int32_t v);
bool nv_app_gait_fits_map(nv_app_t *a, const nv_servo_map_t *map, const nv_ctrl_t *c,
                          const nv_body_sig_t *body);
bool nv_app_map_store(nv_app_t *a, const nv_servo_map_t *m);
nv_link_err_t nv_app_stage_image(nv_app_t *a, uint32_t len, const char **text);
void nv_app_take_staged(nv_app_t *a, uint8_t slot);
bool nv_app_txq_put(nv_app_t *a, const uint8_t *d, size_t n);

/* nv_app_loop.c */
void nv_app_bus_setup(nv_app_t *a);
nv_link_err_t nv_app_start(nv_app_t *a, const char **text);
void nv_app_stop(nv_app_t *a, uint8_t reason, uint8_t servo_id, uint8_t error_byte);
void nv_app_tick_due(nv_app_t *a, uint32_t now_us);
void nv_app_telemetry(nv_app_t *a, uint32_t now_us);

/* nv_app_cmd.c */
nv_link_err_t nv_app_command(void *ctx, uint8_t cmd, const uint8_t *payload, uint16_t n,
                             uint8_t *reply, uint16_t cap, uint16_t *reply_n, const char **text);

#endif /* NV_APP_INTERNAL_H */
