/* test_fuzz.c - randomized robustness of the two byte-at-a-time parsers that read untrusted
 * lines: the DYNAMIXEL bus parser (both protocols) and the host-link decoder. Millions of
 * random and mutated bytes (built with ASan + UBSan by `make ctest`, so any out-of-bounds
 * access or overflow aborts), checking after every byte that the parser stays inside its
 * buffer, and that good packets mixed into the noise still come out.
 *
 * Deterministic (fixed seeds) so a failure reproduces, and it runs under QEMU too; the
 * coverage-guided libFuzzer targets of the same parsers are fuzz_link.c and fuzz_dxl.c
 * (docs/fuzzing.md). NV_FUZZ_BYTES scales it (default 5,000,000 bytes per parser natively,
 * a tenth under QEMU). */
#include <string.h>

#include "nv_dxl.h"
#include "nv_link.h"
#include "nv_test.h"

#ifndef NV_FUZZ_BYTES
#define NV_FUZZ_BYTES 5000000L
#endif

static uint32_t rng;
static uint32_t rnd(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 17;
    rng ^= rng << 5;
    return rng;
}

/* Bytes that matter to the parsers come often. */
static uint8_t hot_byte(void)
{
    static const uint8_t hot[] = {0xFF, 0xFD, 0x00, 0xFE, 0x55, 0x01, 0x4E, 0x4C};
    uint32_t r = rnd();
    return (r & 3u) ? (uint8_t)(r >> 8) : hot[(r >> 8) % sizeof hot];
}

static uint8_t seen[1u << 15];   /* bitmap of good-packet serials received */

static bool mark(uint32_t serial)
{
    serial &= (1u << 18) - 1u;
    uint8_t bit = (uint8_t)(1u << (serial & 7u));
    if (seen[serial >> 3] & bit) return false;
    seen[serial >> 3] |= bit;
    return true;
}

static void fuzz_dxl(nv_dxl_proto_t proto, long n_bytes)
{
    static nv_dxl_rx_t rx;
    nv_dxl_rx_init(&rx, proto);
    memset(seen, 0, sizeof seen);
    rng = proto == NV_DXL_PROTO_2 ? 0x9E3779B9u : 0x7F4A7C15u;
    long fed = 0, good_sent = 0, good_got = 0, frames = 0, bounds_bad = 0;
    uint32_t serial = 0;
    uint8_t pkt[NV_DXL_RX_CAP + 16], params[200];
    while (fed < n_bytes) {
        uint32_t mode = rnd() % 8u;
        size_t n = 0;
        if (mode < 2) {
            /* pure noise */
            n = 1 + rnd() % 64u;
            for (size_t i = 0; i < n; i++) pkt[i] = hot_byte();
        } else {
            /* a packet (status, so params start with the error byte), serial in 4 bytes,
             * parameters rich in FF/FD so stuffing happens */
            size_t np = 5 + rnd() % (proto == NV_DXL_PROTO_2 ? 150u : 100u);
            params[0] = 0;
            for (size_t i = 1; i < np; i++) params[i] = hot_byte();
            uint32_t s = serial & ((1u << 18) - 1u);
            params[1] = (uint8_t)s;
            params[2] = (uint8_t)(s >> 8);
            params[3] = (uint8_t)(s >> 16);
            params[4] = mode >= 5 ? 0xA5 : 0x5A;   /* only unmutated packets are counted */
            uint8_t id = (uint8_t)(rnd() % 253u);
            n = proto == NV_DXL_PROTO_2 ? nv_dxl2_status(pkt, sizeof pkt, id, params[0], params + 1, np - 1)
                                        : nv_dxl1_status(pkt, sizeof pkt, id, params[0], params + 1, np - 1);
            if (mode >= 5 && n > 0) {
                /* mutate: flip, truncate, or splice noise into it */
                uint32_t how = rnd() % 3u;
                if (how == 0) {
                    for (int f = 0; f < 1 + (int)(rnd() % 3u); f++) pkt[rnd() % n] ^= (uint8_t)(1u << (rnd() % 8u));
                } else if (how == 1) {
                    n = 1 + rnd() % n;
                } else {
                    size_t at = rnd() % n, k = 1 + rnd() % 8u;
                    if (n + k <= sizeof pkt) {
                        memmove(pkt + at + k, pkt + at, n - at);
                        for (size_t i = 0; i < k; i++) pkt[at + i] = hot_byte();
                        n += k;
                    }
                }
            } else if (n > 0) {
                good_sent++;
                serial++;
            } else {
                continue;
            }
            if (mode >= 5) serial++;   /* serials of mutated packets are never expected */
        }
        for (size_t i = 0; i < n; i++) {
            nv_dxl_rx_result_t r = nv_dxl_rx_feed(&rx, pkt[i]);
            if (rx.n > NV_DXL_RX_CAP) bounds_bad++;
            if (r != NV_DXL_RX_FRAME) continue;
            frames++;
            const nv_dxl_frame_t *f = &rx.frame;
            if (f->params < rx.buf || f->params + f->n_params > rx.buf + NV_DXL_RX_CAP) bounds_bad++;
            nv_dxl_status_t st;
            if (!nv_dxl_status_parse(f, &st)) continue;
            if (st.n_data >= 4 && st.data[3] == 0x5A) {
                uint32_t s = (uint32_t)st.data[0] | ((uint32_t)st.data[1] << 8) |
                             ((uint32_t)st.data[2] << 16);
                if (s < serial && mark(s)) good_got++;
            }
        }
        fed += (long)n;
    }
    NV_CHECK_EQ_INT(bounds_bad, 0);
    /* Good packets are lost only when noise right before them forms a packet whose CRC
     * happens to pass and that overlaps them: 2^-16 per try with 2.0's CRC, 2^-8 with 1.0's
     * checksum. */
    long min_pct = proto == NV_DXL_PROTO_2 ? 99 : 90;
    NV_CHECK(good_got * 100 >= good_sent * min_pct);
    printf("fuzz dxl %d: %ld bytes, %ld frames, %ld of %ld good packets, %lu junk bytes, %lu bad CRC\n",
           (int)proto, fed, frames, good_got, good_sent, (unsigned long)rx.count.junk_bytes,
           (unsigned long)rx.count.bad_crc);
}

static void fuzz_link(long n_bytes)
{
    static nv_link_rx_t rx;
    nv_link_rx_init(&rx);
    rng = 0x2545F491u;
    long fed = 0, good_sent = 0, good_got = 0, bounds_bad = 0, refused = 0, other = 0;
    static uint8_t wire[NV_LINK_MAX_WIRE + 64], payload[NV_LINK_MAX_PAYLOAD];
    uint32_t serial = 0;
    while (fed < n_bytes) {
        uint32_t mode = rnd() % 8u;
        size_t n;
        bool good = false;
        if (mode < 2) {
            n = 1 + rnd() % 300u;
            for (size_t i = 0; i < n; i++) wire[i] = hot_byte();
        } else {
            size_t np = 4 + rnd() % (NV_LINK_MAX_PAYLOAD - 3u);
            for (size_t i = 0; i < np; i++) payload[i] = hot_byte();
            nv_le32(payload, serial);
            /* a leading delimiter: after it a good frame must always decode */
            wire[0] = 0;
            n = 1 + nv_link_encode(wire + 1, sizeof wire - 1, NV_LINK_VERSION, (uint8_t)rnd(),
                                   (uint16_t)rnd(), payload, np);
            if (mode >= 5) {
                uint32_t how = rnd() % 3u;
                if (how == 0) wire[1 + rnd() % (n - 1)] ^= (uint8_t)(1u << (rnd() % 8u));
                else if (how == 1) n = 1 + rnd() % n;
                else wire[1 + rnd() % (n - 1)] = hot_byte();
            } else {
                good = true;
                good_sent++;
            }
            serial++;
        }
        for (size_t i = 0; i < n; i++) {
            nv_link_rx_result_t r = nv_link_rx_feed(&rx, wire[i]);
            if (rx.n > NV_LINK_MAX_FRAME) bounds_bad++;
            if (r == NV_LINK_RX_REFUSED) refused++;
            if (r != NV_LINK_RX_FRAME) continue;
            if (rx.frame.n > NV_LINK_MAX_PAYLOAD ||
                rx.frame.payload + rx.frame.n > rx.buf + NV_LINK_MAX_FRAME)
                bounds_bad++;
            if (good && i == n - 1 && rx.frame.n >= 4 && nv_rd32(rx.frame.payload) == serial - 1u)
                good_got++;
            else
                other++;
        }
        fed += (long)n;
    }
    NV_CHECK_EQ_INT(bounds_bad, 0);
    NV_CHECK_EQ_INT(good_got, good_sent);
    printf("fuzz link: %ld bytes, %ld of %ld good frames, %ld refused, %ld other frames taken\n",
           fed, good_got, good_sent, refused, other);
}

int main(void)
{
    long n = NV_TEST_ITERS(NV_FUZZ_BYTES);
    fuzz_dxl(NV_DXL_PROTO_2, n);
    fuzz_dxl(NV_DXL_PROTO_1, n);
    fuzz_link(n);
    return nv_test_summary("test_fuzz");
}
