/* fuzz_seeds.c - writes the seed corpus of the libFuzzer targets (docs/fuzzing.md) from the
 * test vectors: `fuzz_seeds OUTDIR GAIT...` creates OUTDIR/{link,dxl,gait,vm,servo_map}/ with
 * frames built by the project's own encoders (every host-link command, the e-manual's DYNAMIXEL
 * status packets of both protocols, a quadruped's and an AX-12A servo map) and the shipped gait
 * images (each also with the CRC fix-up flag of fuzz_gait.c) and their feed programs (for
 * fuzz_vm.c). Built and run by `make fuzz-ci` under build/fuzz/, never committed. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "nv_dxl.h"
#include "nv_gait.h"
#include "nv_link.h"
#include "nv_servo_map.h"

static const char *out_dir;
static int written;

static void put(const char *target, const char *name, const uint8_t *a, size_t na,
                const uint8_t *b, size_t nb)
{
    char path[1024];
    snprintf(path, sizeof path, "%s/%s/%s", out_dir, target, name);
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(a, 1, na, f) != na || (nb && fwrite(b, 1, nb, f) != nb) || fclose(f) != 0) {
        fprintf(stderr, "fuzz_seeds: cannot write %s\n", path);
        exit(1);
    }
    written++;
}

static void link_seeds(void)
{
    static const struct { uint8_t cmd; uint8_t n; } reqs[] = {
        {NV_LINK_INFO, 0}, {NV_LINK_UPLOAD_BEGIN, 8}, {NV_LINK_UPLOAD_CHUNK, 40},
        {NV_LINK_UPLOAD_COMMIT, 0}, {NV_LINK_ACTIVATE, 1}, {NV_LINK_START, 0},
        {NV_LINK_STOP, 0}, {NV_LINK_ESTOP, 0}, {NV_LINK_TELEMETRY, 2},
        {NV_LINK_SERVO_MAP_GET, 0}, {NV_LINK_SERVO_MAP_SET, 116}, {NV_LINK_STATUS, 0},
        {NV_LINK_TELEMETRY_DATA, 140}, {NV_LINK_ERROR, 30},
    };
    uint8_t wire[NV_LINK_MAX_WIRE * 3], payload[NV_LINK_MAX_PAYLOAD];
    for (size_t k = 0; k < sizeof reqs / sizeof reqs[0]; k++) {
        for (size_t i = 0; i < reqs[k].n; i++) payload[i] = (uint8_t)(i * 37u + k);
        wire[0] = 0;
        size_t n = 1 + nv_link_encode(wire + 1, sizeof wire - 1, NV_LINK_VERSION, reqs[k].cmd,
                                      (uint16_t)k, payload, reqs[k].n);
        /* and its reply, right after it */
        n += nv_link_encode(wire + n, sizeof wire - n, NV_LINK_VERSION,
                            (uint8_t)(reqs[k].cmd | NV_LINK_REPLY), (uint16_t)k, payload, reqs[k].n / 2u);
        char name[32];
        snprintf(name, sizeof name, "cmd_%02x", reqs[k].cmd);
        put("link", name, wire, n, NULL, 0);
    }
    nv_link_info_t info;
    memset(&info, 0, sizeof info);
    info.fw_minor = 1;
    info.active_slot = 1;
    info.n_joints = 8;
    info.slot[1].valid = true;
    info.slot[1].seq = 3;
    info.slot[1].len = 900;
    strcpy(info.board, "posix");
    size_t np = nv_link_info_pack(payload, sizeof payload, &info);
    size_t n = nv_link_encode(wire, sizeof wire, NV_LINK_VERSION, NV_LINK_INFO | NV_LINK_REPLY, 0,
                              payload, np);
    put("link", "info_reply", wire, n, NULL, 0);
    n = nv_link_encode(wire, sizeof wire, 2, NV_LINK_INFO, 0, NULL, 0);
    put("link", "version_2", wire, n, NULL, 0);
    n = nv_link_encode_error(wire, sizeof wire, 5, NV_LINK_START, NV_LINK_E_BUSY, "robot is running");
    put("link", "error_reply", wire, n, NULL, 0);
}

static void dxl_seeds(void)
{
    /* e-manual examples (docs/dynamixel.md): a PING reply (model 1200, firmware 0x26), a
     * Present Position of 4 bytes, and an error status */
    static const uint8_t model_fw[] = {0xB0, 0x04, 0x26}, pos[] = {0xA6, 0x00, 0x00, 0x00},
                         stuff[] = {0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0xFF, 0xFD};
    uint8_t pkt[512], sel;
    size_t n = 0;
    n += nv_dxl2_status(pkt + n, sizeof pkt - n, 1, 0, model_fw, sizeof model_fw);
    n += nv_dxl2_status(pkt + n, sizeof pkt - n, 2, 0, pos, sizeof pos);
    n += nv_dxl2_status(pkt + n, sizeof pkt - n, 3, 0x80 | NV_DXL2_ERR_DATA_RANGE, NULL, 0);
    n += nv_dxl2_status(pkt + n, sizeof pkt - n, 4, 0, stuff, sizeof stuff);
    sel = 0;
    put("dxl", "proto2_status", &sel, 1, pkt, n);
    /* a Fast Sync Read reply of 3 servos x 4 bytes: ID 0xFE, 0x55, then per servo error, ID,
     * data, CRC of the segment (only the last CRC is the packet's) */
    uint8_t fsr[64];
    size_t k = 0;
    for (uint8_t id = 1; id <= 3; id++) {
        fsr[k++] = 0;
        fsr[k++] = id;
        for (int b = 0; b < 4; b++) fsr[k++] = (uint8_t)(id * 16 + b);
        fsr[k++] = 0;
        fsr[k++] = 0;
    }
    n = nv_dxl2_status(pkt, sizeof pkt, NV_DXL_BROADCAST_ID, fsr[0], fsr + 1, k - 3);
    sel = 2 << 1;   /* split for 3 servos */
    put("dxl", "proto2_fast_reply", &sel, 1, pkt, n);
    n = 0;
    n += nv_dxl1_status(pkt + n, sizeof pkt - n, 1, 0, pos, 2);
    n += nv_dxl1_status(pkt + n, sizeof pkt - n, 7, 0x24, NULL, 0);
    n += nv_dxl1_status(pkt + n, sizeof pkt - n, 2, 0, stuff, sizeof stuff);
    sel = 1;
    put("dxl", "proto1_status", &sel, 1, pkt, n);
}

static void map_seed(const char *name, uint8_t n_joints, uint16_t model, int16_t lo, int16_t hi)
{
    nv_servo_map_t m;
    memset(&m, 0, sizeof m);
    m.n_joints = n_joints;
    m.max_speed_rad_s = 4 << 16;
    m.soft_start_speed_rad_s = 1 << 15;
    m.bus_fail_limit = 5;
    m.watchdog_ms = 100;
    m.return_delay_us = 500;
    const nv_servo_model_t *md = nv_servo_model_find(model);
    for (uint8_t j = 0; j < n_joints; j++) {
        nv_servo_joint_t *s = &m.joint[j];
        s->servo_id = (uint8_t)(j + 1);
        s->direction = (j & 1) ? -1 : 1;
        s->proto = md->proto;
        s->baud_code = 3;
        s->model = model;
        s->zero_ticks = (int16_t)((lo + hi) / 2);
        s->min_ticks = lo;
        s->max_ticks = hi;
    }
    uint8_t p[NV_SERVO_MAP_MAX_BYTES];
    size_t n = nv_servo_map_encode(&m, p, sizeof p);
    put("servo_map", name, p, n, NULL, 0);
}

static void gait_seeds(int argc, char **argv)
{
    static uint8_t img[1 << 16];
    static nv_gait_decoded_t d;
    for (int a = 0; a < argc; a++) {
        FILE *f = fopen(argv[a], "rb");
        if (!f) {
            fprintf(stderr, "fuzz_seeds: cannot read %s\n", argv[a]);
            exit(1);
        }
        size_t n = fread(img, 1, sizeof img, f);
        fclose(f);
        char name[32];
        uint8_t flag = 0;
        snprintf(name, sizeof name, "gait_%d", a);
        put("gait", name, &flag, 1, img, n);
        flag = 1;
        snprintf(name, sizeof name, "gait_%d_fixup", a);
        put("gait", name, &flag, 1, img, n);
        if (nv_gait_decode(img, n, &d, NULL) != NV_GAIT_OK) continue;
        for (size_t p = 0; p < NV_MAX_NEURONS; p++) {
            if (d.program[p].code == NULL || d.program[p].len == 0) continue;
            uint8_t nt = (uint8_t)(d.body.n_terminals);
            snprintf(name, sizeof name, "gait_%d_prog_%zu", a, p);
            put("vm", name, &nt, 1, d.program[p].code, d.program[p].len);
        }
    }
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: fuzz_seeds OUTDIR [GAIT...]\n");
        return 2;
    }
    out_dir = argv[1];
    link_seeds();
    dxl_seeds();
    map_seed("quadruped_xl330", 8, 1200, 1070, 3026);
    map_seed("ax12a", 4, 12, 0, 1023);
    map_seed("sixteen_xl430", 16, 1060, 0, 4095);
    gait_seeds(argc - 2, argv + 2);
    printf("fuzz_seeds: %d seeds in %s\n", written, out_dir);
    return 0;
}
