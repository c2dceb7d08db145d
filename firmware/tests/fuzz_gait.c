/* fuzz_gait.c - libFuzzer target for the gait image loader (docs/fuzzing.md: `make fuzz-ci`, `make fuzz`).
 *
 * Input: byte 0 = flags, the rest = an image. With flag bit 0 set the image's total length and
 * CRC are fixed up first, so the fuzzer reaches the checks after the CRC. Whatever loads is
 * ticked, and its joint targets must stay inside the joint limits. Build and run:
 *   clang -std=c11 -O1 -g -fsanitize=fuzzer,address,undefined -Ifirmware/core -Ifirmware/hal \
 *       -o build/fuzz_gait firmware/tests/fuzz_gait.c firmware/core/nv_gait.c \
 *       firmware/core/nv_ctrl.c firmware/core/nv_cpg.c firmware/core/nv_vm.c firmware/core/nv_crc.c
 *   build/fuzz_gait -max_total_time=60 -max_len=2048 <corpus dir with a few .gait files>
 */
#include <stdlib.h>
#include <string.h>

#include "nv_crc.h"
#include "nv_ctrl.h"
#include "nv_gait.h"

static void put_u32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1) return 0;
    const size_t len = size - 1;
    uint8_t *img = malloc(len ? len : 1); /* exactly len bytes: ASan sees any overread */
    memcpy(img, data + 1, len);
    if ((data[0] & 1) && len >= NV_GAIT_MIN_BYTES) {
        put_u32(img + 8, (uint32_t)len);
        put_u32(img + len - 4, nv_crc32(0, img, len - 4));
    }
    static nv_ctrl_t ctrl;
    nv_gait_detail_t detail;
    nv_gait_err_t err = nv_gait_load_ex(img, len, NULL, &ctrl, &detail, NULL);
    char text[256];
    nv_gait_describe(err, &detail, text, sizeof text);
    if (strlen(text) == 0) abort();
    if (err == NV_GAIT_OK) {
        q16_t terms[NV_MAX_TERMINALS], targets[NV_MAX_JOINTS];
        for (unsigned k = 0; k < NV_MAX_TERMINALS; k++) terms[k] = (q16_t)(k * 40503u) - 65536 * 2;
        for (int t = 0; t < 4; t++) {
            nv_ctrl_tick(&ctrl, terms, targets);
            for (uint8_t j = 0; j < ctrl.n_joints; j++)
                if (targets[j] < ctrl.joint[j].lo_rad || targets[j] > ctrl.joint[j].hi_rad) abort();
        }
    }
    free(img);
    return 0;
}
