/* test_dxl.c - DYNAMIXEL packets against the e-manual / docs/field_notes.md vectors, stuffing, the
 * byte-at-a-time parser (resynchronisation, limits), status and Fast Sync Read replies,
 * timeouts, and every transaction against a fake bus of fake servos. */
#include <string.h>

#include "nv_crc.h"
#include "nv_dxl.h"
#include "nv_test.h"

static int same(const uint8_t *a, size_t na, const uint8_t *b, size_t nb)
{
    return na == nb && memcmp(a, b, na) == 0;
}

/* Feed bytes; return how many frames came out, keep a copy of the last one's params. */
static int feed_all(nv_dxl_rx_t *rx, const uint8_t *p, size_t n, uint8_t *last_params,
                    uint16_t *last_n)
{
    int frames = 0;
    for (size_t i = 0; i < n; i++) {
        if (nv_dxl_rx_feed(rx, p[i]) == NV_DXL_RX_FRAME) {
            frames++;
            if (last_params) memcpy(last_params, rx->frame.params, rx->frame.n_params);
            if (last_n) *last_n = rx->frame.n_params;
        }
    }
    return frames;
}

static void test_vectors_2(void)
{
    uint8_t out[64];
    static const uint8_t ping[] = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01, 0x19, 0x4E};
    size_t n = nv_dxl2_ping(out, sizeof out, 1);
    NV_CHECK(same(out, n, ping, sizeof ping));

    static const uint8_t rd[] = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x02,
                                 0x84, 0x00, 0x04, 0x00, 0x1D, 0x15};
    n = nv_dxl2_read(out, sizeof out, 1, 132, 4);
    NV_CHECK(same(out, n, rd, sizeof rd));

    static const uint8_t pong[] = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00,
                                   0x55, 0x00, 0xB0, 0x04, 0x26, 0xDE, 0xD4};
    const uint8_t model_fw[] = {0xB0, 0x04, 0x26};
    n = nv_dxl2_status(out, sizeof out, 1, 0, model_fw, 3);
    NV_CHECK(same(out, n, pong, sizeof pong));

    static const uint8_t fsr[] = {0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x0A, 0x00, 0x8A, 0x84,
                                  0x00, 0x04, 0x00, 0x03, 0x07, 0x04, 0x20, 0xF2};
    const uint8_t ids[] = {3, 7, 4};
    n = nv_dxl2_sync_read(out, sizeof out, 132, 4, ids, 3, true);
    NV_CHECK(same(out, n, fsr, sizeof fsr));
    /* plain Sync Read differs only in the instruction (and so the CRC) */
    n = nv_dxl2_sync_read(out, sizeof out, 132, 4, ids, 3, false);
    NV_CHECK_EQ_INT(n, sizeof fsr);
    NV_CHECK_EQ_INT(out[7], 0x82);
    NV_CHECK_EQ_INT(nv_crc16_dxl(0, out, n - 2), out[n - 2] | (out[n - 1] << 8));

    /* the builders refuse what they cannot build, and never write past cap */
    NV_CHECK_EQ_INT(nv_dxl2_ping(out, 9, 1), 0);
    NV_CHECK_EQ_INT(nv_dxl2_ping(out, sizeof out, 0xFD), 0);   /* reserved ID */
    NV_CHECK_EQ_INT(nv_dxl2_ping(out, sizeof out, 0xFF), 0);
    NV_CHECK_EQ_INT(nv_dxl2_ping(out, sizeof out, NV_DXL_BROADCAST_ID), 10);
    uint8_t big[40] = {0};
    memset(out, 0xAA, sizeof out);
    NV_CHECK_EQ_INT(nv_dxl2_write(out, 20, 1, 0, big, sizeof big), 0);
    NV_CHECK_EQ_INT(out[20], 0xAA);
}

/* FF FF FD in the instruction or parameters gets an extra FD; LEN counts it; the CRC covers
 * the stuffed bytes; the parser gives back the unstuffed parameters. */
static void test_stuffing(void)
{
    uint8_t out[64], back[64];
    uint16_t nb = 0;
    nv_dxl_rx_t rx;
    nv_dxl_rx_init(&rx, NV_DXL_PROTO_2);

    /* write ID 1, address 0x0100, data FF FF FD 00 */
    const uint8_t data[] = {0xFF, 0xFF, 0xFD, 0x00};
    size_t n = nv_dxl2_write(out, sizeof out, 1, 0x0100, data, 4);
    const uint8_t head[] = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x0A, 0x00,
                            0x03, 0x00, 0x01, 0xFF, 0xFF, 0xFD, 0xFD, 0x00};
    NV_CHECK_EQ_INT(n, sizeof head + 2);
    NV_CHECK(memcmp(out, head, sizeof head) == 0);
    NV_CHECK_EQ_INT(nv_crc16_dxl(0, out, n - 2), out[n - 2] | (out[n - 1] << 8));
    NV_CHECK_EQ_INT(feed_all(&rx, out, n, back, &nb), 1);
    NV_CHECK_EQ_INT(rx.frame.inst, NV_DXL_INST_WRITE);
    const uint8_t want[] = {0x00, 0x01, 0xFF, 0xFF, 0xFD, 0x00};
    NV_CHECK(same(back, nb, want, sizeof want));

    /* a pattern made across the address and data, two patterns back to back, and an FD that
     * follows a stuffed FD (must not be unstuffed) */
    const uint8_t d2[] = {0xFD, 0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD, 0xFD, 0xFD};
    n = nv_dxl2_write(out, sizeof out, 2, 0xFFFF, d2, sizeof d2);
    /* body: 03 FF FF FD(+FD) FF FF FD(+FD) FF FF FD(+FD) FD FD -> 3 stuffed bytes */
    NV_CHECK_EQ_INT(out[5] | (out[6] << 8), 1 + 2 + 9 + 3 + 2);
    NV_CHECK_EQ_INT(feed_all(&rx, out, n, back, &nb), 1);
    NV_CHECK_EQ_INT(nb, 2 + sizeof d2);
    NV_CHECK(memcmp(back + 2, d2, sizeof d2) == 0);

    /* a sync write whose interleaved IDs and data make the pattern */
    const uint8_t ids[] = {0x01, 0x02};
    const uint8_t sw[] = {0xFF, 0xFF, 0xFD, 0x05};   /* 2 bytes each: ID1 FF FF, ID2 FD 05 */
    n = nv_dxl2_sync_write(out, sizeof out, 116, 2, ids, 2, sw);
    NV_CHECK_EQ_INT(out[5] | (out[6] << 8), 1 + 4 + 6 + 2);   /* 01 FF FF 02 FD 05: no FF FF FD */
    const uint8_t sw2[] = {0x00, 0xFF, 0xFF, 0xFD};           /* ID1 00 FF, ID2 FF FD */
    n = nv_dxl2_sync_write(out, sizeof out, 116, 2, ids, 2, sw2);
    /* body 83 74 00 02 00 01 00 FF 02 FF FD: FF 02 FF breaks it; no stuffing */
    NV_CHECK_EQ_INT(out[5] | (out[6] << 8), 1 + 4 + 6 + 2);
    const uint8_t sw3[] = {0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD};  /* 3 bytes each */
    n = nv_dxl2_sync_write(out, sizeof out, 116, 3, ids, 2, sw3);
    NV_CHECK_EQ_INT(out[5] | (out[6] << 8), 1 + 4 + 8 + 2 + 2);
    NV_CHECK_EQ_INT(feed_all(&rx, out, n, back, &nb), 1);
    const uint8_t sw3p[] = {116, 0, 3, 0, 1, 0xFF, 0xFF, 0xFD, 2, 0xFF, 0xFF, 0xFD};
    NV_CHECK(same(back, nb, sw3p, sizeof sw3p));

    /* a status whose data holds the pattern, as a servo sends it */
    const uint8_t pos[] = {0xFF, 0xFF, 0xFD, 0x7F};
    n = nv_dxl2_status(out, sizeof out, 5, 0, pos, 4);
    NV_CHECK_EQ_INT(feed_all(&rx, out, n, NULL, NULL), 1);
    nv_dxl_status_t st;
    NV_CHECK(nv_dxl_status_parse(&rx.frame, &st));
    NV_CHECK_EQ_INT(st.n_data, 4);
    NV_CHECK(memcmp(st.data, pos, 4) == 0);
}

static void test_parser_resync(void)
{
    uint8_t pkt[64], line[256];
    nv_dxl_rx_t rx;
    nv_dxl_rx_init(&rx, NV_DXL_PROTO_2);
    const uint8_t model_fw[] = {0xB0, 0x04, 0x26};
    size_t n = nv_dxl2_status(pkt, sizeof pkt, 1, 0, model_fw, 3);

    /* garbage, including header fragments, before a good packet */
    const uint8_t junk[] = {0x00, 0xFF, 0x13, 0xFF, 0xFF, 0xFF, 0xFD, 0x01, 0xFF, 0xFF, 0xFD};
    size_t k = 0;
    memcpy(line, junk, sizeof junk);
    k += sizeof junk;
    memcpy(line + k, pkt, n);
    k += n;
    NV_CHECK_EQ_INT(feed_all(&rx, line, k, NULL, NULL), 1);
    NV_CHECK_EQ_INT(rx.frame.id, 1);
    NV_CHECK(rx.count.junk_bytes > 0);

    /* a truncated packet swallowing the start of a good one: the good one still comes out */
    nv_dxl_rx_init(&rx, NV_DXL_PROTO_2);
    k = 0;
    memcpy(line, pkt, 9);            /* header, LEN 7, then cut */
    k = 9;
    memcpy(line + k, pkt, n);
    k += n;
    NV_CHECK_EQ_INT(feed_all(&rx, line, k, NULL, NULL), 1);
    NV_CHECK_EQ_INT(rx.count.bad_crc, 1);
    nv_dxl_status_t st;
    NV_CHECK(nv_dxl_status_parse(&rx.frame, &st));
    NV_CHECK_EQ_INT(st.data[0] | (st.data[1] << 8), 1200);

    /* a packet with a flipped bit is refused; the next one is taken */
    nv_dxl_rx_init(&rx, NV_DXL_PROTO_2);
    memcpy(line, pkt, n);
    line[9] ^= 0x10;
    memcpy(line + n, pkt, n);
    NV_CHECK_EQ_INT(feed_all(&rx, line, 2 * n, NULL, NULL), 1);
    NV_CHECK_EQ_INT(rx.count.bad_crc, 1);
    NV_CHECK_EQ_INT(rx.count.frames, 1);

    /* LEN too large for the buffer, LEN too small, reserved ID: counted, then resync */
    nv_dxl_rx_init(&rx, NV_DXL_PROTO_2);
    const uint8_t bad[] = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0xFF, 0x7F,
                           0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x02, 0x00,
                           0xFF, 0xFF, 0xFD, 0x00, 0xFD, 0x03, 0x00};
    memcpy(line, bad, sizeof bad);
    memcpy(line + sizeof bad, pkt, n);
    NV_CHECK_EQ_INT(feed_all(&rx, line, sizeof bad + n, NULL, NULL), 1);
    NV_CHECK_EQ_INT(rx.count.bad_len, 2);
    NV_CHECK_EQ_INT(rx.count.bad_id, 1);
    NV_CHECK(rx.n <= NV_DXL_RX_CAP);

    /* two packets back to back, one byte at a time, both reported */
    nv_dxl_rx_init(&rx, NV_DXL_PROTO_2);
    memcpy(line, pkt, n);
    memcpy(line + n, pkt, n);
    NV_CHECK_EQ_INT(feed_all(&rx, line, 2 * n, NULL, NULL), 2);

    /* a complete packet held after a bad long one is reported at the next byte, not lost */
    nv_dxl_rx_init(&rx, NV_DXL_PROTO_2);
    const uint8_t hdr_long[] = {0xFF, 0xFF, 0xFD, 0x00, 0x02, 0x20, 0x00};  /* LEN 32 */
    memcpy(line, hdr_long, sizeof hdr_long);
    k = sizeof hdr_long;
    memcpy(line + k, pkt, n);
    k += n;
    memset(line + k, 0x00, 32);
    k += 32;
    NV_CHECK_EQ_INT(feed_all(&rx, line, k, NULL, NULL), 1);
    NV_CHECK_EQ_INT(rx.frame.id, 1);
}

static void test_status_bits(void)
{
    uint8_t out[32];
    nv_dxl_rx_t rx;
    nv_dxl_status_t st;
    nv_dxl_rx_init(&rx, NV_DXL_PROTO_2);
    size_t n = nv_dxl2_status(out, sizeof out, 9, NV_DXL2_ERR_ALERT, NULL, 0);
    NV_CHECK_EQ_INT(feed_all(&rx, out, n, NULL, NULL), 1);
    NV_CHECK(nv_dxl_status_parse(&rx.frame, &st));
    NV_CHECK(st.alert);
    NV_CHECK_EQ_INT(st.err_num, 0);
    n = nv_dxl2_status(out, sizeof out, 9, NV_DXL2_ERR_ALERT | NV_DXL2_ERR_DATA_RANGE, NULL, 0);
    NV_CHECK_EQ_INT(feed_all(&rx, out, n, NULL, NULL), 1);
    NV_CHECK(nv_dxl_status_parse(&rx.frame, &st));
    NV_CHECK(st.alert);
    NV_CHECK_EQ_INT(st.err_num, NV_DXL2_ERR_DATA_RANGE);
    /* an instruction packet is not a status */
    n = nv_dxl2_ping(out, sizeof out, 9);
    NV_CHECK_EQ_INT(feed_all(&rx, out, n, NULL, NULL), 1);
    NV_CHECK(!nv_dxl_status_parse(&rx.frame, &st));

    /* Protocol 1.0: overheating is a hardware fault, angle limit refuses the instruction */
    nv_dxl_rx_init(&rx, NV_DXL_PROTO_1);
    n = nv_dxl1_status(out, sizeof out, 3, NV_DXL1_ERR_OVERHEAT | NV_DXL1_ERR_ANGLE, NULL, 0);
    NV_CHECK_EQ_INT(feed_all(&rx, out, n, NULL, NULL), 1);
    NV_CHECK(nv_dxl_status_parse(&rx.frame, &st));
    NV_CHECK(st.alert);
    NV_CHECK_EQ_INT(st.err_num, NV_DXL1_ERR_ANGLE);
}

static void test_fast_reply(void)
{
    uint8_t out[128];
    const uint8_t ids[] = {3, 7, 4};
    const uint8_t errs[] = {0, NV_DXL2_ERR_ALERT, 0};
    /* servo 7's data holds FF FF FD FD: a fast reply is never unstuffed */
    const uint8_t data[] = {1, 2, 3, 4, 0xFF, 0xFF, 0xFD, 0xFD, 9, 10, 11, 12};
    size_t n = nv_dxl2_fast_reply(out, sizeof out, ids, errs, 3, data, 4);
    NV_CHECK_EQ_INT(n, 8 + 3 * 8);
    NV_CHECK_EQ_INT(out[5] | (out[6] << 8), n - 7);
    /* each segment's CRC is the CRC of the packet so far; the last is the packet's */
    NV_CHECK_EQ_INT(nv_crc16_dxl(0, out, 14), out[14] | (out[15] << 8));
    NV_CHECK_EQ_INT(nv_crc16_dxl(0, out, n - 2), out[n - 2] | (out[n - 1] << 8));

    nv_dxl_rx_t rx;
    nv_dxl_rx_init(&rx, NV_DXL_PROTO_2);
    NV_CHECK_EQ_INT(feed_all(&rx, out, n, NULL, NULL), 1);
    nv_dxl_status_t st[3];
    NV_CHECK(nv_dxl2_fast_reply_split(&rx.frame, ids, 3, 4, st));
    NV_CHECK(memcmp(st[1].data, data + 4, 4) == 0);
    NV_CHECK(st[1].alert && !st[0].alert && !st[2].alert);
    NV_CHECK(memcmp(st[2].data, data + 8, 4) == 0);
    /* wrong order, wrong length or wrong count: refused */
    const uint8_t other[] = {3, 4, 7};
    NV_CHECK(!nv_dxl2_fast_reply_split(&rx.frame, other, 3, 4, st));
    NV_CHECK(!nv_dxl2_fast_reply_split(&rx.frame, ids, 3, 2, st));
    NV_CHECK(!nv_dxl2_fast_reply_split(&rx.frame, ids, 2, 4, st));
}

static void test_protocol_1(void)
{
    uint8_t out[64];
    /* e-manual Protocol 1.0 examples: ping ID 1; read ID 1 address 0x2B (temperature) 1 byte;
     * sync write of IDs 0..3 at 0x1E, 4 bytes each */
    const uint8_t ping[] = {0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB};
    size_t n = nv_dxl1_ping(out, sizeof out, 1);
    NV_CHECK(same(out, n, ping, sizeof ping));
    const uint8_t rd[] = {0xFF, 0xFF, 0x01, 0x04, 0x02, 0x2B, 0x01, 0xCC};
    n = nv_dxl1_read(out, sizeof out, 1, 0x2B, 1);
    NV_CHECK(same(out, n, rd, sizeof rd));
    const uint8_t sw[] = {0xFF, 0xFF, 0xFE, 0x18, 0x83, 0x1E, 0x04, 0x00, 0x10, 0x00, 0x50,
                          0x01, 0x01, 0x20, 0x02, 0x60, 0x03, 0x02, 0x30, 0x00, 0x70, 0x01,
                          0x03, 0x20, 0x02, 0x80, 0x03, 0x12};
    const uint8_t ids[] = {0, 1, 2, 3};
    const uint8_t d[] = {0x10, 0x00, 0x50, 0x01, 0x20, 0x02, 0x60, 0x03,
                         0x30, 0x00, 0x70, 0x01, 0x20, 0x02, 0x80, 0x03};
    n = nv_dxl1_sync_write(out, sizeof out, 0x1E, 4, ids, 4, d);
    NV_CHECK(same(out, n, sw, sizeof sw));
    const uint8_t wr_data[] = {0x00, 0x02};
    n = nv_dxl1_write(out, sizeof out, 1, 0x1E, wr_data, 2);
    const uint8_t wr[] = {0xFF, 0xFF, 0x01, 0x05, 0x03, 0x1E, 0x00, 0x02, 0xD6};
    NV_CHECK(same(out, n, wr, sizeof wr));

    /* parse a status with data, after noise that looks like a header (FF FF FF) */
    nv_dxl_rx_t rx;
    nv_dxl_rx_init(&rx, NV_DXL_PROTO_1);
    const uint8_t line[] = {0xFF, 0xFF, 0xFF, 0x01, 0x03, 0x00, 0x20, 0xDB};
    NV_CHECK_EQ_INT(feed_all(&rx, line, sizeof line, NULL, NULL), 1);
    nv_dxl_status_t st;
    NV_CHECK(nv_dxl_status_parse(&rx.frame, &st));
    NV_CHECK_EQ_INT(st.id, 1);
    NV_CHECK_EQ_INT(st.n_data, 1);
    NV_CHECK_EQ_INT(st.data[0], 0x20);
    uint8_t bad[sizeof line];
    memcpy(bad, line, sizeof line);
    bad[6] = 0x21;
    NV_CHECK_EQ_INT(feed_all(&rx, bad, sizeof bad, NULL, NULL), 0);
    NV_CHECK_EQ_INT(rx.count.bad_crc, 1);
}

static void test_timing(void)
{
    NV_CHECK_EQ_INT(nv_dxl_bytes_us(1000000, 10), 100);
    NV_CHECK_EQ_INT(nv_dxl_bytes_us(57600, 1), 174);      /* 173.6 us, rounded up */
    NV_CHECK_EQ_INT(nv_dxl_bytes_us(4000000, 104), 260);
    nv_dxl_timing_t t = {.baud = 1000000, .return_delay_us = 500, .margin_us = 300};
    /* 12-servo Sync Read of 4 bytes: 12 x 15 B replies, 12 return delays */
    NV_CHECK_EQ_INT(nv_dxl_timeout_us(&t, 12 * 15, 12), 12 * 500 + 1800 + 300);
    t.baud = 0;
    NV_CHECK_EQ_INT(nv_dxl_timeout_us(&t, 1, 1), 0x7FFFFFFF);
    NV_CHECK_EQ_INT(nv_dxl_txn_timeout_us(&t, 1, 1, 1), 0x7FFFFFFF);
    /* the whole transaction, from the request's first byte: an 8-servo Fast Sync Read of the
     * 10-byte present block at 57600 bit/s, return delay 0, margin 2000 us: 22 B request
     * (3819.4 us) + 120 B reply (20833.3 us), each rounded up, + margin */
    nv_dxl_timing_t low = {.baud = 57600, .return_delay_us = 0, .margin_us = 2000};
    NV_CHECK_EQ_INT(nv_dxl_txn_timeout_us(&low, 22, 120, 8), 3820 + 20834 + 2000);
    low.return_delay_us = 500;
    NV_CHECK_EQ_INT(nv_dxl_txn_timeout_us(&low, 22, 120, 8), 3820 + 8 * 500 + 20834 + 2000);
    /* request time alone is not enough at 57600: the reply is counted too */
    NV_CHECK(nv_dxl_txn_timeout_us(&low, 15, 22, 1) > nv_dxl_bytes_us(57600, 15 + 22));
}

/* ---------------------------------------------------------------------------------------
 * A fake bus: servos with a control table, answering what they are sent, with a clock that
 * moves on every time the master looks at it.
 * --------------------------------------------------------------------------------------- */

typedef struct fake_servo {
    uint8_t id;
    bool fast;             /* answers Fast Sync Read */
    bool silent;
    uint8_t error;         /* error byte of every status */
    uint8_t table[256];
} fake_servo_t;

typedef struct fake_bus {
    uint8_t proto;
    uint32_t now_us;
    fake_servo_t servo[6];
    int n_servo;
    nv_dxl_rx_t rx;        /* the servos' side of the line */
    uint8_t q[1024];
    size_t qn, qi;
    int corrupt_next;      /* flip a bit in the next reply byte k (1-based); 0 = off */
    int writes;
    uint8_t last_inst;
    /* Wire mode (baud != 0): the line of the posix port in lockstep (sim/bus/dxl_bus.py), whose
     * write returns at once. The master's bytes go out one after another from when the line
     * is free, the servos answer return_delay_us after the request's last byte, and a reply
     * byte can be read only once its stop bit has arrived. An empty read waits one bus poll
     * (NV_APP_BUS_POLL_US, 20 us), as the firmware's port does. */
    uint32_t baud, return_delay_us;
    uint32_t line_end_us;  /* the master's last byte leaves the wire */
    uint32_t reply_us;     /* the first reply byte starts */
    int fast_reads;        /* Fast Sync Read requests seen */
} fake_bus_t;

static fake_servo_t *fake_find(fake_bus_t *fb, uint8_t id)
{
    for (int k = 0; k < fb->n_servo; k++)
        if (fb->servo[k].id == id && !fb->servo[k].silent) return &fb->servo[k];
    return NULL;
}

static void fake_put(fake_bus_t *fb, const uint8_t *p, size_t n)
{
    for (size_t i = 0; i < n && fb->qn < sizeof fb->q; i++) {
        uint8_t b = p[i];
        if (fb->corrupt_next > 0 && --fb->corrupt_next == 0) b ^= 0x04;
        fb->q[fb->qn++] = b;
    }
}

static void fake_status(fake_bus_t *fb, const fake_servo_t *s, const uint8_t *d, size_t n)
{
    uint8_t out[300];
    size_t m = fb->proto == NV_DXL_PROTO_2 ? nv_dxl2_status(out, sizeof out, s->id, s->error, d, n)
                                           : nv_dxl1_status(out, sizeof out, s->id, s->error, d, n);
    fake_put(fb, out, m);
}

static void fake_handle(fake_bus_t *fb, const nv_dxl_frame_t *f)
{
    const uint8_t *p = f->params;
    fb->last_inst = f->inst;
    if (f->inst == NV_DXL_INST_FAST_SYNC_READ) fb->fast_reads++;
    fake_servo_t *s = fake_find(fb, f->id);
    bool v2 = fb->proto == NV_DXL_PROTO_2;
    switch (f->inst) {
    case NV_DXL_INST_PING:
        for (int k = 0; k < fb->n_servo; k++) {
            fake_servo_t *t = &fb->servo[k];
            if (t->silent || (f->id != NV_DXL_BROADCAST_ID && f->id != t->id)) continue;
            if (v2) fake_status(fb, t, t->table, 3); else fake_status(fb, t, NULL, 0);
        }
        break;
    case NV_DXL_INST_READ: {
        if (!s) break;
        unsigned a = v2 ? (unsigned)(p[0] | p[1] << 8) : p[0];
        unsigned n = v2 ? (unsigned)(p[2] | p[3] << 8) : p[1];
        fake_status(fb, s, s->table + a, n);
        break;
    }
    case NV_DXL_INST_WRITE: {
        unsigned a = v2 ? (unsigned)(p[0] | p[1] << 8) : p[0];
        unsigned off = v2 ? 2u : 1u;
        for (int k = 0; k < fb->n_servo; k++) {
            fake_servo_t *t = &fb->servo[k];
            if (t->silent || (f->id != NV_DXL_BROADCAST_ID && f->id != t->id)) continue;
            memcpy(t->table + a, p + off, f->n_params - off);
        }
        if (s) fake_status(fb, s, NULL, 0);
        break;
    }
    case NV_DXL_INST_SYNC_WRITE: {
        unsigned a = v2 ? (unsigned)(p[0] | p[1] << 8) : p[0];
        unsigned n = v2 ? (unsigned)(p[2] | p[3] << 8) : p[1];
        unsigned off = v2 ? 4u : 2u;
        for (unsigned i = off; i + n < f->n_params; i += n + 1u) {
            fake_servo_t *t = fake_find(fb, p[i]);
            if (t) memcpy(t->table + a, p + i + 1, n);
        }
        break;
    }
    case NV_DXL_INST_SYNC_READ: {
        unsigned a = (unsigned)(p[0] | p[1] << 8), n = (unsigned)(p[2] | p[3] << 8);
        for (unsigned i = 4; i < f->n_params; i++) {
            fake_servo_t *t = fake_find(fb, p[i]);
            if (t) fake_status(fb, t, t->table + a, n);
        }
        break;
    }
    case NV_DXL_INST_FAST_SYNC_READ: {
        unsigned a = (unsigned)(p[0] | p[1] << 8), n = (unsigned)(p[2] | p[3] << 8);
        uint8_t ids[8], errs[8], data[8 * 16];
        size_t k = 0;
        for (unsigned i = 4; i < f->n_params && k < 8; i++, k++) {
            fake_servo_t *t = fake_find(fb, p[i]);
            /* a servo that is absent or lacks the instruction breaks the chain: the reply
             * stops where it would have answered */
            if (!t || !t->fast) break;
            ids[k] = t->id;
            errs[k] = t->error;
            memcpy(data + k * n, t->table + a, n);
        }
        uint8_t out[300];
        size_t want = f->n_params - 4u;
        if (k == 0) break;
        size_t m = nv_dxl2_fast_reply(out, sizeof out, ids, errs, k, data, (uint16_t)n);
        if (k < want) {
            /* truncated: LEN announces every servo, the bytes stop after the last answer */
            out[5] = (uint8_t)(1 + want * (n + 4));
            m -= 2;
        }
        fake_put(fb, out, m);
        break;
    }
    case NV_DXL_INST_REBOOT:
        if (s) fake_status(fb, s, NULL, 0);
        break;
    default: break;
    }
}

/* ns of one byte at the fake's baud, exact, so the wire arithmetic does not drift */
static uint64_t fake_byte_ns(const fake_bus_t *fb) { return 10u * 1000000000ull / fb->baud; }

static void fake_write(void *ctx, const uint8_t *d, size_t n)
{
    fake_bus_t *fb = ctx;
    fb->writes++;
    fb->qn = fb->qi = 0;
    if (fb->baud) {
        uint32_t start = (int32_t)(fb->line_end_us - fb->now_us) > 0 ? fb->line_end_us : fb->now_us;
        fb->line_end_us = start + (uint32_t)((n * fake_byte_ns(fb) + 999u) / 1000u);
        fb->reply_us = fb->line_end_us + fb->return_delay_us;
    }
    for (size_t i = 0; i < n; i++)
        if (nv_dxl_rx_feed(&fb->rx, d[i]) == NV_DXL_RX_FRAME) fake_handle(fb, &fb->rx.frame);
}

static size_t fake_read(void *ctx, uint8_t *buf, size_t cap)
{
    fake_bus_t *fb = ctx;
    size_t k = 0;
    if (fb->baud) {
        while (k < cap && fb->qi < fb->qn) {
            uint32_t arrived = fb->reply_us + (uint32_t)(((fb->qi + 1u) * fake_byte_ns(fb) + 999u) / 1000u);
            if ((int32_t)(fb->now_us - arrived) < 0) break;
            buf[k++] = fb->q[fb->qi++];
        }
        if (k == 0) fb->now_us += 20u;
        return k;
    }
    while (k < cap && fb->qi < fb->qn) {
        buf[k++] = fb->q[fb->qi++];
        fb->now_us += 10;   /* one byte at 1 Mbps */
    }
    return k;
}

static uint32_t fake_time(void *ctx)
{
    fake_bus_t *fb = ctx;
    fb->now_us += fb->baud ? 1u : 7u;
    return fb->now_us;
}

static void fake_init(fake_bus_t *fb, nv_dxl_proto_t proto, nv_dxl_bus_t *bus, int n, bool fast)
{
    memset(fb, 0, sizeof *fb);
    fb->proto = (uint8_t)proto;
    fb->now_us = 0xFFFFF000u;   /* the clock wraps during the test */
    nv_dxl_rx_init(&fb->rx, proto);
    fb->n_servo = n;
    for (int k = 0; k < n; k++) {
        fake_servo_t *s = &fb->servo[k];
        s->id = (uint8_t)(k + 1);
        s->fast = fast;
        s->table[0] = 0xB0;      /* model 1200 */
        s->table[1] = 0x04;
        s->table[2] = 0x26;
        for (int a = 132; a < 136; a++) s->table[a] = (uint8_t)(16 * k + a);
    }
    nv_dxl_port_t port = {.ctx = fb, .write = fake_write, .read = fake_read, .time_us = fake_time};
    nv_dxl_timing_t t = {.baud = 1000000, .return_delay_us = 0, .margin_us = 200};
    nv_dxl_bus_init(bus, proto, &port, &t);
}

static nv_dxl_bus_t bus;   /* 1.7 KB: not on the test's stack */
static fake_bus_t fb;

static void test_transactions_2(void)
{
    fake_init(&fb, NV_DXL_PROTO_2, &bus, 4, true);
    uint16_t model = 0;
    uint8_t fw = 0;
    NV_CHECK_EQ_INT(nv_dxl_ping(&bus, 2, &model, &fw), NV_DXL_OK);
    NV_CHECK_EQ_INT(model, 1200);
    NV_CHECK_EQ_INT(fw, 0x26);
    NV_CHECK_EQ_INT(nv_dxl_ping(&bus, 9, &model, &fw), NV_DXL_TIMEOUT);
    NV_CHECK_EQ_INT(nv_dxl_servo(&bus, 9)->timeouts, 1);

    /* write then read back, with data that needs stuffing both ways */
    const uint8_t v[] = {0xFF, 0xFF, 0xFD, 0x01};
    NV_CHECK_EQ_INT(nv_dxl_write(&bus, 3, 116, v, 4), NV_DXL_OK);
    uint8_t got[8] = {0};
    NV_CHECK_EQ_INT(nv_dxl_read(&bus, 3, 116, 4, got), NV_DXL_OK);
    NV_CHECK(memcmp(got, v, 4) == 0);

    /* sync write goal positions, then fast sync read them back */
    const uint8_t ids[] = {1, 2, 3, 4};
    uint8_t goal[16], back[16];
    for (int i = 0; i < 16; i++) goal[i] = (uint8_t)(0xF0 + i);
    NV_CHECK_EQ_INT(nv_dxl_sync_write(&bus, 132, 4, ids, 4, goal), NV_DXL_OK);
    nv_dxl_result_t res[4];
    NV_CHECK_EQ_INT(nv_dxl_fast_sync_read(&bus, 132, 4, ids, 4, back, res), NV_DXL_OK);
    NV_CHECK_EQ_INT(fb.last_inst, NV_DXL_INST_FAST_SYNC_READ);
    NV_CHECK(memcmp(back, goal, 16) == 0);
    memset(back, 0, sizeof back);
    NV_CHECK_EQ_INT(nv_dxl_sync_read(&bus, 132, 4, ids, 4, back, res), NV_DXL_OK);
    NV_CHECK(memcmp(back, goal, 16) == 0);

    /* servo 3 lacks Fast Sync Read: the fast read fails, falls back to Sync Read in the same
     * call, and the probe marks it so later reads go the right way at once */
    fb.servo[2].fast = false;
    memset(back, 0, sizeof back);
    NV_CHECK_EQ_INT(nv_dxl_fast_sync_read(&bus, 132, 4, ids, 4, back, res), NV_DXL_OK);
    NV_CHECK(memcmp(back, goal, 16) == 0);
    NV_CHECK_EQ_INT(fb.last_inst, NV_DXL_INST_SYNC_READ);
    NV_CHECK(!nv_dxl_probe_fast(&bus, 3, 132, 4));
    NV_CHECK(nv_dxl_probe_fast(&bus, 1, 132, 4));
    int w0 = fb.writes;
    memset(back, 0, sizeof back);
    NV_CHECK_EQ_INT(nv_dxl_fast_sync_read(&bus, 132, 4, ids, 4, back, res), NV_DXL_OK);
    NV_CHECK(memcmp(back, goal, 16) == 0);
    NV_CHECK_EQ_INT(fb.writes - w0, 2);   /* one fast read of 1,2,4 and one sync read of 3 */

    /* a silent servo: the others are read, it times out and is counted */
    fb.servo[1].silent = true;
    uint32_t to0 = nv_dxl_servo(&bus, 2)->timeouts;
    memset(back, 0, sizeof back);
    NV_CHECK_EQ_INT(nv_dxl_fast_sync_read(&bus, 132, 4, ids, 4, back, res), NV_DXL_TIMEOUT);
    NV_CHECK_EQ_INT(res[0], NV_DXL_OK);
    NV_CHECK_EQ_INT(res[1], NV_DXL_TIMEOUT);
    NV_CHECK_EQ_INT(res[2], NV_DXL_OK);
    NV_CHECK_EQ_INT(res[3], NV_DXL_OK);
    NV_CHECK(memcmp(back + 12, goal + 12, 4) == 0);
    NV_CHECK(nv_dxl_servo(&bus, 2)->timeouts > to0);
    NV_CHECK(nv_dxl_servo(&bus, 2)->consecutive_fail >= 1);
    fb.servo[1].silent = false;

    /* a corrupted reply is counted as corrupt, and the next read works */
    fb.corrupt_next = 10;
    NV_CHECK_EQ_INT(nv_dxl_read(&bus, 1, 132, 4, got), NV_DXL_CORRUPT);
    NV_CHECK_EQ_INT(nv_dxl_servo(&bus, 1)->corrupt, 1);
    NV_CHECK_EQ_INT(nv_dxl_read(&bus, 1, 132, 4, got), NV_DXL_OK);
    NV_CHECK_EQ_INT(nv_dxl_servo(&bus, 1)->consecutive_fail, 0);

    /* a hardware error (Alert bit) is reported with the data, and counted */
    fb.servo[3].error = NV_DXL2_ERR_ALERT;
    NV_CHECK_EQ_INT(nv_dxl_read(&bus, 4, 132, 4, got), NV_DXL_OK);
    NV_CHECK_EQ_INT(nv_dxl_servo(&bus, 4)->alerts, 1);
    NV_CHECK_EQ_INT(nv_dxl_servo(&bus, 4)->last_error, NV_DXL2_ERR_ALERT);
    fb.servo[3].error = NV_DXL2_ERR_ACCESS;
    NV_CHECK_EQ_INT(nv_dxl_read(&bus, 4, 132, 4, got), NV_DXL_STATUS_ERROR);
    NV_CHECK_EQ_INT(nv_dxl_servo(&bus, 4)->status_errors, 1);
    fb.servo[3].error = 0;

    NV_CHECK_EQ_INT(nv_dxl_reboot(&bus, 2), NV_DXL_OK);
    NV_CHECK_EQ_INT(fb.last_inst, NV_DXL_INST_REBOOT);

    uint8_t found[8];
    fb.servo[2].silent = true;
    NV_CHECK_EQ_INT(nv_dxl_scan(&bus, found, sizeof found), 3);
    NV_CHECK(found[0] == 1 && found[1] == 2 && found[2] == 4);
    NV_CHECK_EQ_INT(nv_dxl_ping(&bus, NV_DXL_BROADCAST_ID, &model, &fw), NV_DXL_BAD_ARG);
}

/* The wire at 57600 bit/s with the virtual robot's settings (return delay 0, margin 2000 us,
 * main_posix.c): each transaction must wait for its request's own bytes, queued packets
 * ahead of it, and the reply, at the baud. Before the timeout counted the request, the Fast
 * Sync Read probe of one servo (15 B request, 2.6 ms, + 22 B reply, 3.8 ms) gave up after
 * 5.8 ms, so START marked every servo no_fast; and a read after the Sync Writes of arming
 * (goals, Torque Enable, goals: 24 ms at this baud) timed out while they were still going out. */
static void test_low_baud(void)
{
    const uint32_t bauds[] = {57600, 115200, 1000000};
    for (size_t b = 0; b < sizeof bauds / sizeof bauds[0]; b++) {
        fake_init(&fb, NV_DXL_PROTO_2, &bus, 6, true);
        fb.baud = bauds[b];
        fb.line_end_us = fb.now_us;   /* the line is idle at the start */
        bus.timing.baud = bauds[b];
        bus.timing.margin_us = 2000;
        const uint8_t ids[] = {1, 2, 3, 4, 5, 6};
        uint8_t got[6 * 10];
        nv_dxl_result_t res[6];
        /* the 10-byte present block at 126 (load, velocity, position) the loop reads */
        for (int k = 0; k < 6; k++)
            for (int a = 126; a < 136; a++) fb.servo[k].table[a] = (uint8_t)(16 * k + a);

        for (uint8_t id = 1; id <= 6; id++) NV_CHECK(nv_dxl_probe_fast(&bus, id, 126, 10));
        for (int k = 0; k < 6; k++) NV_CHECK(!nv_dxl_servo(&bus, ids[k])->no_fast);

        uint16_t model = 0;
        NV_CHECK_EQ_INT(nv_dxl_ping(&bus, 4, &model, NULL), NV_DXL_OK);
        NV_CHECK_EQ_INT(model, 1200);
        NV_CHECK_EQ_INT(nv_dxl_read(&bus, 5, 126, 10, got), NV_DXL_OK);
        NV_CHECK_EQ_INT(got[0], 16 * 4 + 126);
        const uint8_t one = 1;
        NV_CHECK_EQ_INT(nv_dxl_write(&bus, 2, 64, &one, 1), NV_DXL_OK);
        NV_CHECK_EQ_INT(nv_dxl_sync_read(&bus, 126, 10, ids, 6, got, res), NV_DXL_OK);
        NV_CHECK_EQ_INT(got[5 * 10 + 9], 16 * 5 + 135);

        /* arming: three Sync Writes whose bytes are still queued when the read is sent; the
         * Fast Sync Read must succeed as such (no fallback: one request, no Sync Read) */
        uint8_t goal[6 * 4], torque[6] = {1, 1, 1, 1, 1, 1};
        for (int i = 0; i < 24; i++) goal[i] = (uint8_t)(0x40 + i);
        NV_CHECK_EQ_INT(nv_dxl_sync_write(&bus, 116, 4, ids, 6, goal), NV_DXL_OK);
        NV_CHECK_EQ_INT(nv_dxl_sync_write(&bus, 64, 1, ids, 6, torque), NV_DXL_OK);
        NV_CHECK_EQ_INT(nv_dxl_sync_write(&bus, 116, 4, ids, 6, goal), NV_DXL_OK);
        int f0 = fb.fast_reads, w0 = fb.writes;
        memset(got, 0, sizeof got);
        NV_CHECK_EQ_INT(nv_dxl_fast_sync_read(&bus, 126, 10, ids, 6, got, res), NV_DXL_OK);
        NV_CHECK_EQ_INT(fb.fast_reads - f0, 1);
        NV_CHECK_EQ_INT(fb.writes - w0, 1);
        NV_CHECK_EQ_INT(fb.last_inst, NV_DXL_INST_FAST_SYNC_READ);
        NV_CHECK_EQ_INT(got[3 * 10 + 4], 16 * 3 + 130);
        for (int k = 0; k < 6; k++) NV_CHECK_EQ_INT(nv_dxl_servo(&bus, ids[k])->timeouts, 0);

        /* a silent servo still times out, and no later than the transaction's whole budget
         * (request + reply + margin) after the line was free, plus one poll */
        fb.servo[2].silent = true;
        uint32_t t0 = fb.now_us;
        NV_CHECK_EQ_INT(nv_dxl_read(&bus, 3, 126, 10, got), NV_DXL_TIMEOUT);
        uint32_t waited = fb.now_us - t0;
        uint32_t budget = nv_dxl_txn_timeout_us(&bus.timing, 14, 11 + 10 + 3, 1);
        NV_CHECK(waited >= budget);
        NV_CHECK(waited <= budget + 40u);
        fb.servo[2].silent = false;
    }
}

static void test_transactions_1(void)
{
    fake_init(&fb, NV_DXL_PROTO_1, &bus, 3, false);
    uint16_t model = 7;
    NV_CHECK_EQ_INT(nv_dxl_ping(&bus, 2, &model, NULL), NV_DXL_OK);
    NV_CHECK_EQ_INT(model, 0);
    const uint8_t g[] = {0x00, 0x02};
    NV_CHECK_EQ_INT(nv_dxl_write(&bus, 1, 30, g, 2), NV_DXL_OK);
    uint8_t got[2];
    NV_CHECK_EQ_INT(nv_dxl_read(&bus, 1, 30, 2, got), NV_DXL_OK);
    NV_CHECK(memcmp(got, g, 2) == 0);
    const uint8_t ids[] = {1, 2, 3};
    const uint8_t d[] = {1, 2, 3, 4, 5, 6};
    NV_CHECK_EQ_INT(nv_dxl_sync_write(&bus, 30, 2, ids, 3, d), NV_DXL_OK);
    NV_CHECK_EQ_INT(nv_dxl_read(&bus, 3, 30, 2, got), NV_DXL_OK);
    NV_CHECK(got[0] == 5 && got[1] == 6);
    nv_dxl_result_t res[3];
    uint8_t out[6];
    NV_CHECK_EQ_INT(nv_dxl_sync_read(&bus, 30, 2, ids, 3, out, res), NV_DXL_BAD_ARG);
    NV_CHECK_EQ_INT(nv_dxl_read(&bus, 1, 300, 2, got), NV_DXL_BAD_ARG);
}

int main(void)
{
    test_vectors_2();
    test_stuffing();
    test_parser_resync();
    test_status_bits();
    test_fast_reply();
    test_protocol_1();
    test_timing();
    test_transactions_2();
    test_low_baud();
    test_transactions_1();
    return nv_test_summary("test_dxl");
}
