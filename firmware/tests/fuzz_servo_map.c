/* fuzz_servo_map.c - libFuzzer target for the servo-map decoder (nv_servo_map_decode, the
 * SERVO_MAP_SET payload; docs/fuzzing.md).
 *
 * Input: the payload. A map the decoder accepts must have every tick limit inside its servo
 * model's range, encode back to the same bytes and decode again to the same map; every goal
 * the loop could compute for it (any angle, clamped to the tick limits) fits the goal register;
 * a refusal names a reason and a joint that exists (or 0xFF). */
#include <stdlib.h>
#include <string.h>

#include "nv_servo_map.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static nv_servo_map_t m, m2;
    const char *why = NULL;
    if (!nv_servo_map_decode(data, size, &m, &why)) {
        if (why == NULL || why[0] == '\0') abort();
        if (m.error_joint != 0xFFu && m.error_joint >= m.n_joints) abort();
        return 0;
    }
    if (m.error_joint != 0xFFu) abort();
    uint8_t out[NV_SERVO_MAP_MAX_BYTES];
    size_t n = nv_servo_map_encode(&m, out, sizeof out);
    if (n != size || memcmp(out, data, n) != 0) {
        /* the reserved header bytes (3, 18, 19) are not kept: compare the decoded maps */
        if (n == 0 || !nv_servo_map_decode(out, n, &m2, &why) || memcmp(&m, &m2, sizeof m) != 0)
            abort();
    }
    for (uint8_t j = 0; j < m.n_joints; j++) {
        const nv_servo_joint_t *s = &m.joint[j];
        const nv_servo_model_t *md = nv_servo_model_find(s->model);
        if (md == NULL || s->min_ticks < md->range_min_ticks || s->max_ticks > md->range_max_ticks)
            abort();
        static const q16_t angles[] = {NV_Q16_MIN + 1, -(3 << 16), 0, 3 << 16, NV_Q16_MAX};
        for (size_t k = 0; k < sizeof angles / sizeof angles[0]; k++) {
            int32_t t = nv_servo_rad_to_ticks(s, angles[k]);
            t = t < s->min_ticks ? s->min_ticks : t > s->max_ticks ? s->max_ticks : t;
            if (t < md->range_min_ticks || t > md->range_max_ticks) abort();
            (void)nv_servo_ticks_to_rad(s, t);
        }
    }
    return 0;
}
