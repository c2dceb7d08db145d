/* test_main.c - Unity tests of the portable core for `pio test -e native` (PlatformIO's
 * layout: test_dir/test_<suite>/test_main.c). The same file runs here under `make
 * pio-unity-test` with firmware/tests/unity_shim/unity.h, which implements the macros used
 * below. The full C suite is firmware/tests/test_*.c (`make ctest`); these few tests are the
 * ones a board user can run with PlatformIO alone:
 *   - the two CRCs against their catalogue check values;
 *   - Dynamixel 2.0 packets against the e-manual's ping and read vectors;
 *   - a gait image written here field by field, byte-identical to docs/gait_image.md's
 *     example, read back through nv_gait_load;
 *   - the joint map keeping every target inside [lo, hi] (docs/joint_map.md). */
#include <string.h>

#include <unity.h>

#include "nv_crc.h"
#include "nv_ctrl.h"
#include "nv_dxl.h"
#include "nv_gait.h"

void setUp(void) {}
void tearDown(void) {}

static const uint8_t CHECK_INPUT[9] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};

static void test_crc32_check_value(void)
{
    /* CRC-32/ISO-HDLC (zlib) catalogue check value */
    TEST_ASSERT_EQUAL_HEX32(0xCBF43926u, nv_crc32(0, CHECK_INPUT, sizeof CHECK_INPUT));
    /* chaining gives the same result as one call */
    uint32_t c = nv_crc32(0, CHECK_INPUT, 4);
    TEST_ASSERT_EQUAL_HEX32(0xCBF43926u, nv_crc32(c, CHECK_INPUT + 4, 5));
}

static void test_crc16_dxl_check_value(void)
{
    /* CRC-16/BUYPASS, the DYNAMIXEL 2.0 CRC (docs/field_notes.md "DYNAMIXEL") */
    TEST_ASSERT_EQUAL_HEX16(0xFEE8u, nv_crc16_dxl(0, CHECK_INPUT, sizeof CHECK_INPUT));
}

static void test_dxl2_ping_vector(void)
{
    static const uint8_t want[] = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E};
    uint8_t out[32];
    size_t n = nv_dxl2_ping(out, sizeof out, 1);
    TEST_ASSERT_EQUAL_UINT32(sizeof want, n);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(want, out, sizeof want);
    /* a buffer one byte short is refused, not overrun */
    TEST_ASSERT_EQUAL_UINT32(0, nv_dxl2_ping(out, sizeof want - 1, 1));
}

static void test_dxl2_read_vector(void)
{
    static const uint8_t want[] = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x02,
                                   0x84, 0x00, 0x04, 0x00, 0x1D, 0x15};
    uint8_t out[32];
    size_t n = nv_dxl2_read(out, sizeof out, 1, 132, 4);
    TEST_ASSERT_EQUAL_UINT32(sizeof want, n);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(want, out, sizeof want);
}

/* ---- a gait image written field by field (docs/gait_image.md) ---- */

static uint8_t img[512];

static void put16(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}
static void put32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}
static size_t pad4(size_t n) { return (n + 3u) & ~(size_t)3u; }

typedef struct gait_fields {
    const char *name;
    uint8_t n_joints, n_terminals;
    uint32_t step_us;
    const uint8_t *servo_id;
    const q16_t *tau, *T, *w;          /* n, n, n*n */
    q16_t b, u0;
    const nv_joint_map_t *joint;       /* n_joints */
    q16_t consts[4];
    const uint8_t *const *code;        /* n programs (NULL: feed 0) */
    const uint16_t *code_len;
} gait_fields_t;

/* Returns the image length. */
static size_t write_gait(uint8_t *out, size_t cap, const gait_fields_t *g)
{
    size_t nl = strlen(g->name), J = g->n_joints, n = 2u * J, code_total = 0;
    for (size_t i = 0; i < n; i++) code_total += g->code_len[i];
    size_t name_off = 64, servo_off = name_off + pad4(nl), cpg_off = servo_off + pad4(J);
    size_t joints_off = cpg_off + 4u * (2u * n + n * n + 2u), consts_off = joints_off + 12u * J;
    size_t prog_off = consts_off + 16u, total = pad4(prog_off + 2u * n + code_total) + 4u;
    TEST_ASSERT_TRUE(total <= cap);
    memset(out, 0, total);
    put32(out, NV_GAIT_MAGIC);
    put16(out + 4, NV_GAIT_VERSION);
    put16(out + 6, NV_GAIT_HEADER_BYTES);
    put32(out + 8, (uint32_t)total);
    put32(out + 12, nv_gait_body_hash((const uint8_t *)g->name, nl));
    out[16] = g->n_joints;
    out[17] = g->n_terminals;
    out[18] = (uint8_t)nl;
    put32(out + 20, g->step_us);
    const size_t offs[6] = {name_off, servo_off, cpg_off, joints_off, consts_off, prog_off};
    for (int i = 0; i < 6; i++) put32(out + 24 + 4 * i, (uint32_t)offs[i]);
    memcpy(out + name_off, g->name, nl);
    memcpy(out + servo_off, g->servo_id, J);
    uint8_t *p = out + cpg_off;
    for (size_t i = 0; i < n; i++, p += 4) put32(p, (uint32_t)g->tau[i]);
    for (size_t i = 0; i < n; i++, p += 4) put32(p, (uint32_t)g->T[i]);
    for (size_t i = 0; i < n * n; i++, p += 4) put32(p, (uint32_t)g->w[i]);
    put32(p, (uint32_t)g->b);
    put32(p + 4, (uint32_t)g->u0);
    p = out + joints_off;
    for (size_t j = 0; j < J; j++, p += 12) {
        put32(p, (uint32_t)g->joint[j].lo_rad);
        put32(p + 4, (uint32_t)g->joint[j].hi_rad);
        put32(p + 8, (uint32_t)g->joint[j].gain);
    }
    for (int i = 0; i < 4; i++) put32(out + consts_off + 4 * i, (uint32_t)g->consts[i]);
    p = out + prog_off;
    for (size_t i = 0; i < n; i++) put16(p + 2 * i, g->code_len[i]);
    p += 2 * n;
    for (size_t i = 0; i < n; i++) {
        if (g->code_len[i]) memcpy(p, g->code[i], g->code_len[i]);
        p += g->code_len[i];
    }
    put32(out + total - 4, nv_crc32(0, out, total - 4));
    return total;
}

/* docs/gait_image.md "Example": body "pendulum", one joint on servo 1, 2 terminals. */
static const uint8_t EXAMPLE_HEAD[16] = {0x4E, 0x56, 0x47, 0x49, 0x01, 0x00, 0x40, 0x00,
                                         0xA0, 0x00, 0x00, 0x00, 0xA0, 0x60, 0xD7, 0x32};
static const uint8_t EXAMPLE_CRC[4] = {0x5E, 0x11, 0x0A, 0x13};

static void test_gait_image_round_trip(void)
{
    static const uint8_t ids[1] = {1};
    static const q16_t tau[2] = {NV_Q16_ONE / 4, NV_Q16_ONE / 4};
    static const q16_t T[2] = {3 * NV_Q16_ONE, 3 * NV_Q16_ONE};
    static const q16_t w[4] = {0, 5 * NV_Q16_HALF, 5 * NV_Q16_HALF, 0};
    static const nv_joint_map_t joint[1] = {{-NV_Q16_HALF, NV_Q16_HALF, NV_Q16_ONE}};
    static const uint8_t prog0[5] = {0x01, 0x00, 0x02, 0x00, 0x12};   /* t0 * c0 */
    static const uint8_t *const code[2] = {prog0, NULL};
    static const uint16_t code_len[2] = {5, 0};
    gait_fields_t g = {"pendulum", 1, 2, 10000, ids, tau, T, w, 5 * NV_Q16_HALF, NV_Q16_ONE,
                       joint, {NV_Q16_HALF, -NV_Q16_ONE, 2 * NV_Q16_ONE, NV_Q16_ONE / 8},
                       code, code_len};
    size_t len = write_gait(img, sizeof img, &g);

    /* the writer here and the documented bytes agree */
    TEST_ASSERT_EQUAL_UINT32(160, len);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(EXAMPLE_HEAD, img, sizeof EXAMPLE_HEAD);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(EXAMPLE_CRC, img + len - 4, sizeof EXAMPLE_CRC);

    /* and the loader gives back every field */
    static nv_ctrl_t ctrl;
    TEST_ASSERT_EQUAL_INT(NV_GAIT_OK, nv_gait_load(img, len, NULL, &ctrl));
    TEST_ASSERT_EQUAL_INT(1, ctrl.n_joints);
    TEST_ASSERT_EQUAL_INT(2, ctrl.n_terminals);
    TEST_ASSERT_EQUAL_INT32(-NV_Q16_HALF, ctrl.joint[0].lo_rad);
    TEST_ASSERT_EQUAL_INT32(NV_Q16_HALF, ctrl.joint[0].hi_rad);
    TEST_ASSERT_EQUAL_INT32(NV_Q16_ONE, ctrl.joint[0].gain);
    TEST_ASSERT_EQUAL_INT32(NV_Q16_ONE / 8, ctrl.consts[3]);
    TEST_ASSERT_EQUAL_INT32(5 * NV_Q16_HALF, ctrl.cpg.w[0][1]);
    TEST_ASSERT_TRUE(ctrl.program[0].code == img + 0x94);   /* referenced, not copied */
    TEST_ASSERT_EQUAL_INT(5, ctrl.program[0].len);
    TEST_ASSERT_TRUE(ctrl.program[1].code == NULL);
    static nv_gait_decoded_t d;
    TEST_ASSERT_EQUAL_INT(NV_GAIT_OK, nv_gait_decode(img, len, &d, NULL));
    TEST_ASSERT_EQUAL_UINT32(10000, d.params.step_us);
    TEST_ASSERT_EQUAL_INT32(NV_Q16_ONE / 4, d.params.tau_s[1]);
    TEST_ASSERT_EQUAL_INT32(3 * NV_Q16_ONE, d.params.T_s[0]);
    TEST_ASSERT_EQUAL_INT32(NV_Q16_ONE, d.params.u0);
    TEST_ASSERT_EQUAL_INT(1, d.body.servo_id[0]);

    /* one flipped bit after the header fields is a CRC error, and nothing is built */
    img[0x50] ^= 0x01;
    TEST_ASSERT_EQUAL_INT(NV_GAIT_ERR_CRC, nv_gait_load(img, len, NULL, &ctrl));
    img[0x50] ^= 0x01;
    /* a body that differs is refused */
    nv_body_sig_t other;
    TEST_ASSERT_EQUAL_INT(NV_GAIT_OK, nv_gait_body_sig(img, len, &other, NULL));
    other.servo_id[0] = 2;
    TEST_ASSERT_EQUAL_INT(NV_GAIT_ERR_BODY, nv_gait_load(img, len, &other, &ctrl));
}

static void test_joint_map_stays_inside_limits(void)
{
    static const nv_joint_map_t maps[] = {
        {-NV_Q16_HALF, NV_Q16_HALF, NV_Q16_ONE},
        {-NV_Q16_ONE / 2, 3 * NV_Q16_HALF, 4 * NV_Q16_ONE},          /* hip_fl: [-0.5, 1.5], steep */
        {NV_Q16_ONE, NV_Q16_ONE + 1, NV_Q16_ONE / 16},               /* one-LSB range */
        {-3 * NV_Q16_ONE, 3 * NV_Q16_ONE, -2 * NV_Q16_ONE},          /* negative gain */
        {INT32_MIN + 1, INT32_MAX, INT32_MAX},                       /* the whole Q16 range */
    };
    static const q16_t signals[] = {INT32_MIN + 1, -1000 * NV_Q16_ONE, -NV_Q16_ONE, -1, 0, 1,
                                    NV_Q16_HALF, NV_Q16_ONE, 1000 * NV_Q16_ONE, INT32_MAX};
    for (size_t m = 0; m < sizeof maps / sizeof maps[0]; m++) {
        q16_t prev = 0;
        for (size_t s = 0; s < sizeof signals / sizeof signals[0]; s++) {
            q16_t t = nv_joint_target_rad(&maps[m], signals[s]);
            TEST_ASSERT_TRUE(t >= maps[m].lo_rad && t <= maps[m].hi_rad);
            /* monotonic in the signal, rising for a positive gain, falling for a negative */
            if (s > 0) TEST_ASSERT_TRUE(maps[m].gain >= 0 ? t >= prev : t <= prev);
            prev = t;
        }
    }
    /* saturation reaches the limits exactly, and signal 0 gives the middle */
    TEST_ASSERT_EQUAL_INT32(NV_Q16_HALF, nv_joint_target_rad(&maps[0], 10 * NV_Q16_ONE));
    TEST_ASSERT_EQUAL_INT32(-NV_Q16_HALF, nv_joint_target_rad(&maps[0], -10 * NV_Q16_ONE));
    TEST_ASSERT_EQUAL_INT32(0, nv_joint_target_rad(&maps[0], 0));
}

int main(void)
{
    UNITY_BEGIN();
    RUN_TEST(test_crc32_check_value);
    RUN_TEST(test_crc16_dxl_check_value);
    RUN_TEST(test_dxl2_ping_vector);
    RUN_TEST(test_dxl2_read_vector);
    RUN_TEST(test_gait_image_round_trip);
    RUN_TEST(test_joint_map_stays_inside_limits);
    return UNITY_END();
}
