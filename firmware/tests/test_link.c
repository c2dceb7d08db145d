/* test_link.c - host-link frames: COBS vectors, round trips, and a corpus of bad frames
 * (truncated, oversized, bad CRC, wrong version, wrong length, wrong magic, out-of-order
 * sequence, random), each refused with its own error code, with a good frame decoded right
 * after every refusal. */
#include <string.h>

#include "nv_crc.h"
#include "nv_link.h"
#include "nv_test.h"

static uint32_t rng = 12345u;
static uint32_t rnd(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 17;
    rng ^= rng << 5;
    return rng;
}

static nv_link_rx_t rx;

/* Feed bytes; return the last non-MORE result. */
static nv_link_rx_result_t feed(const uint8_t *p, size_t n)
{
    nv_link_rx_result_t last = NV_LINK_RX_MORE;
    for (size_t i = 0; i < n; i++) {
        nv_link_rx_result_t r = nv_link_rx_feed(&rx, p[i]);
        if (r != NV_LINK_RX_MORE) last = r;
    }
    return last;
}

static void test_cobs_vectors(void)
{
    /* the examples of Cheshire & Baker's COBS as commonly tabulated */
    uint8_t out[300], in[300];
    const uint8_t a[] = {0x00}, ea[] = {0x01, 0x01};
    NV_CHECK_EQ_INT(nv_cobs_encode(out, sizeof out, a, 1), 2);
    NV_CHECK(memcmp(out, ea, 2) == 0);
    const uint8_t b[] = {0x11, 0x22, 0x00, 0x33}, eb[] = {0x03, 0x11, 0x22, 0x02, 0x33};
    NV_CHECK_EQ_INT(nv_cobs_encode(out, sizeof out, b, 4), 5);
    NV_CHECK(memcmp(out, eb, 5) == 0);
    const uint8_t c[] = {0x11, 0x00, 0x00, 0x00}, ec[] = {0x02, 0x11, 0x01, 0x01, 0x01};
    NV_CHECK_EQ_INT(nv_cobs_encode(out, sizeof out, c, 4), 5);
    NV_CHECK(memcmp(out, ec, 5) == 0);
    /* 01..FE (254 non-zero bytes): one full block, no trailing code */
    for (int i = 0; i < 254; i++) in[i] = (uint8_t)(i + 1);
    NV_CHECK_EQ_INT(nv_cobs_encode(out, sizeof out, in, 254), 255);
    NV_CHECK_EQ_INT(out[0], 0xFF);
    /* 01..FF (255 bytes): a full block then a block of one */
    for (int i = 0; i < 255; i++) in[i] = (uint8_t)(i + 1);
    NV_CHECK_EQ_INT(nv_cobs_encode(out, sizeof out, in, 255), 257);
    NV_CHECK_EQ_INT(out[255], 0x02);
    NV_CHECK_EQ_INT(out[256], 0xFF);
    NV_CHECK_EQ_INT(nv_cobs_encode(out, 4, in, 255), 0);   /* too small: refused */
}

static void test_round_trip(void)
{
    uint8_t wire[NV_LINK_MAX_WIRE], payload[NV_LINK_MAX_PAYLOAD];
    nv_link_rx_init(&rx);
    int ok = 0, n_cases = NV_TEST_ITERS(2000);
    for (int t = 0; t < n_cases; t++) {
        size_t n = rnd() % (NV_LINK_MAX_PAYLOAD + 1u);
        int kind = t % 3;   /* random bytes, mostly zeros, mostly non-zero (long COBS blocks) */
        for (size_t i = 0; i < n; i++) {
            uint8_t v = (uint8_t)rnd();
            payload[i] = kind == 0 ? v : kind == 1 ? (v < 200 ? 0 : v) : (uint8_t)(v | 1u);
        }
        uint16_t seq = (uint16_t)rnd();
        uint8_t cmd = (uint8_t)rnd();
        size_t m = nv_link_encode(wire, sizeof wire, NV_LINK_VERSION, cmd, seq, payload, n);
        for (size_t i = 0; i + 1 < m; i++)
            if (wire[i] == 0) m = 0;   /* COBS output must hold no zero before the end */
        if (m == 0 || wire[m - 1] != 0) continue;
        if (feed(wire, m) != NV_LINK_RX_FRAME) continue;
        if (rx.frame.seq == seq && rx.frame.cmd == cmd && rx.frame.n == n &&
            memcmp(rx.frame.payload, payload, n) == 0)
            ok++;
    }
    NV_CHECK_EQ_INT(ok, n_cases);
    NV_CHECK_EQ_INT(nv_link_encode(wire, sizeof wire, 1, 1, 1, payload, NV_LINK_MAX_PAYLOAD + 1), 0);
    NV_CHECK_EQ_INT(nv_link_encode(wire, 10, 1, 1, 1, payload, 10), 0);
    /* idle delimiters between frames are ignored */
    const uint8_t zeros[3] = {0};
    NV_CHECK_EQ_INT(feed(zeros, 3), NV_LINK_RX_MORE);
}

/* COBS-frame raw bytes (header written by hand) and append the delimiter. */
static size_t wire_of(uint8_t *wire, size_t cap, const uint8_t *raw, size_t n)
{
    size_t m = nv_cobs_encode(wire, cap - 1, raw, n);
    wire[m++] = 0;
    return m;
}

static size_t raw_frame(uint8_t *raw, uint8_t version, uint8_t cmd, uint16_t seq, uint16_t len_field,
                        const uint8_t *payload, size_t n)
{
    raw[0] = 'N';
    raw[1] = 'L';
    raw[2] = version;
    raw[3] = cmd;
    nv_le16(raw + 4, seq);
    nv_le16(raw + 6, len_field);
    memcpy(raw + 8, payload, n);
    nv_le32(raw + 8 + n, nv_crc32(0, raw, 8 + n));
    return 12 + n;
}

static int good_after(void)
{
    uint8_t wire[64];
    const uint8_t p[] = {1, 2, 3};
    size_t m = nv_link_encode(wire, sizeof wire, NV_LINK_VERSION, NV_LINK_INFO, 77, p, 3);
    return feed(wire, m) == NV_LINK_RX_FRAME && rx.frame.seq == 77 && rx.frame.n == 3;
}

static void expect_refused(const uint8_t *wire, size_t m, nv_link_err_t want)
{
    nv_link_rx_result_t r = feed(wire, m);
    NV_CHECK_EQ_INT(r, NV_LINK_RX_REFUSED);
    NV_CHECK_EQ_INT(nv_link_rx_last_error(&rx), want);
    NV_CHECK(good_after());
}

static void test_corpus(void)
{
    static uint8_t raw[600], wire[700], payload[400];
    nv_link_rx_init(&rx);
    for (size_t i = 0; i < sizeof payload; i++) payload[i] = (uint8_t)(i * 7 + 1);

    /* truncated: every cut of a good frame's wire bytes, then the delimiter */
    size_t full = nv_link_encode(wire, sizeof wire, NV_LINK_VERSION, NV_LINK_UPLOAD_CHUNK, 5,
                                 payload, 40);
    int trunc_ok = 0;
    for (size_t cut = 1; cut + 1 < full; cut++) {
        uint8_t w[128];
        memcpy(w, wire, cut);
        w[cut] = 0;
        if (feed(w, cut + 1) == NV_LINK_RX_REFUSED &&
            nv_link_rx_last_error(&rx) == NV_LINK_E_TRUNCATED && good_after())
            trunc_ok++;
    }
    NV_CHECK_EQ_INT(trunc_ok, full - 2);

    /* oversized: more bytes than any frame, and a length field above the maximum */
    size_t n = raw_frame(raw, NV_LINK_VERSION, NV_LINK_UPLOAD_CHUNK, 6, 300, payload, 300);
    expect_refused(wire, wire_of(wire, sizeof wire, raw, n), NV_LINK_E_OVERSIZE);
    n = raw_frame(raw, NV_LINK_VERSION, NV_LINK_UPLOAD_CHUNK, 6, 257, payload, 20);
    expect_refused(wire, wire_of(wire, sizeof wire, raw, n), NV_LINK_E_OVERSIZE);

    /* bad CRC: each single-bit flip of a good frame's body or CRC */
    n = raw_frame(raw, NV_LINK_VERSION, NV_LINK_START, 7, 8, payload, 8);
    int crc_ok = 0;
    for (size_t bit = 8 * 8; bit < n * 8; bit++) {
        raw[bit / 8] ^= (uint8_t)(1u << (bit % 8));
        size_t m = wire_of(wire, sizeof wire, raw, n);
        if (feed(wire, m) == NV_LINK_RX_REFUSED && nv_link_rx_last_error(&rx) == NV_LINK_E_CRC)
            crc_ok++;
        raw[bit / 8] ^= (uint8_t)(1u << (bit % 8));
    }
    NV_CHECK_EQ_INT(crc_ok, (int)((n - 8) * 8));
    NV_CHECK(good_after());

    /* wrong version: refused before anything else is trusted, with seq and version readable */
    n = raw_frame(raw, 3, NV_LINK_INFO, 0, 0, payload, 0);
    NV_CHECK_EQ_INT(feed(wire, wire_of(wire, sizeof wire, raw, n)), NV_LINK_RX_REFUSED);
    NV_CHECK_EQ_INT(nv_link_rx_last_error(&rx), NV_LINK_E_VERSION);
    NV_CHECK(nv_link_rx_header_known(&rx));
    NV_CHECK_EQ_INT(rx.frame.version, 3);
    NV_CHECK_EQ_INT(rx.frame.seq, 0);
    /* even a future version's longer frame layout is refused as a version, not as a CRC */
    raw[n - 1] ^= 0xFF;
    expect_refused(wire, wire_of(wire, sizeof wire, raw, n), NV_LINK_E_VERSION);

    /* the error reply a firmware sends for it names both versions */
    char text[96];
    nv_link_version_text(text, sizeof text, 3);
    NV_CHECK(strstr(text, "host speaks link protocol 3") != NULL);
    NV_CHECK(strstr(text, "this firmware speaks 2") != NULL);
    /* protocol 1 (before the retry rule with a request CRC): refused too */
    n = raw_frame(raw, 1, NV_LINK_INFO, 0, 0, payload, 0);
    NV_CHECK_EQ_INT(feed(wire, wire_of(wire, sizeof wire, raw, n)), NV_LINK_RX_REFUSED);
    NV_CHECK_EQ_INT(nv_link_rx_last_error(&rx), NV_LINK_E_VERSION);
    nv_link_version_text(text, sizeof text, 1);
    NV_CHECK(strstr(text, "host speaks link protocol 1, this firmware speaks 2") != NULL);
    n = raw_frame(raw, 3, NV_LINK_INFO, 0, 0, payload, 0);
    size_t m = nv_link_encode_error(wire, sizeof wire, 0, NV_LINK_INFO, NV_LINK_E_VERSION, text);
    NV_CHECK_EQ_INT(feed(wire, m), NV_LINK_RX_FRAME);
    NV_CHECK_EQ_INT(rx.frame.cmd, NV_LINK_ERROR);
    NV_CHECK_EQ_INT(rx.frame.payload[0], NV_LINK_E_VERSION);
    NV_CHECK_EQ_INT(rx.frame.payload[1], NV_LINK_INFO);
    NV_CHECK_EQ_INT(rx.frame.n, 2 + strlen(text));
    NV_CHECK(memcmp(rx.frame.payload + 2, text, strlen(text)) == 0);

    /* a length field that says fewer bytes than the frame has */
    n = raw_frame(raw, NV_LINK_VERSION, NV_LINK_STOP, 8, 3, payload, 5);
    expect_refused(wire, wire_of(wire, sizeof wire, raw, n), NV_LINK_E_LENGTH);
    /* one that says more (the bytes are missing): truncated */
    n = raw_frame(raw, NV_LINK_VERSION, NV_LINK_STOP, 8, 9, payload, 5);
    expect_refused(wire, wire_of(wire, sizeof wire, raw, n), NV_LINK_E_TRUNCATED);
    /* not our magic */
    n = raw_frame(raw, NV_LINK_VERSION, NV_LINK_STOP, 8, 5, payload, 5);
    raw[1] = 'X';
    expect_refused(wire, wire_of(wire, sizeof wire, raw, n), NV_LINK_E_MAGIC);
    NV_CHECK(!nv_link_rx_header_known(&rx));

    /* random frames: random bytes between delimiters are refused, never taken */
    int taken = 0, refused = 0, n_frames = NV_TEST_ITERS(5000);
    for (int t = 0; t < n_frames; t++) {
        size_t len = 1 + rnd() % 320;
        for (size_t i = 0; i < len; i++) {
            wire[i] = (uint8_t)(rnd() | 1u);
            if (t % 2 && i < 2) wire[i] = i == 0 ? 0x03 : 'N';   /* half start like a frame */
        }
        wire[len] = 0;
        nv_link_rx_result_t r = feed(wire, len + 1);
        if (r == NV_LINK_RX_FRAME) taken++;
        if (r == NV_LINK_RX_REFUSED) refused++;
    }
    NV_CHECK_EQ_INT(taken, 0);
    NV_CHECK_EQ_INT(refused, n_frames);
    NV_CHECK(good_after());
}

static void test_sequence(void)
{
    nv_link_session_t s;
    const uint8_t off0[4] = {0, 0, 0, 0}, off1[4] = {252, 0, 0, 0};
    const uint32_t info = nv_link_request_crc(NV_LINK_INFO, NULL, 0),
                   status = nv_link_request_crc(NV_LINK_STATUS, NULL, 0),
                   estop = nv_link_request_crc(NV_LINK_ESTOP, NULL, 0),
                   chunk0 = nv_link_request_crc(NV_LINK_UPLOAD_CHUNK, off0, 4),
                   chunk1 = nv_link_request_crc(NV_LINK_UPLOAD_CHUNK, off1, 4);
    NV_CHECK(status != estop && chunk0 != chunk1);
    nv_link_session_init(&s);
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 5, info), NV_LINK_SEQ_BAD);   /* not opened with 0 */
    NV_CHECK_EQ_INT(nv_link_session_expected(&s), 0);
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 0, info), NV_LINK_SEQ_NEW);
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 1, status), NV_LINK_SEQ_NEW);
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 1, status), NV_LINK_SEQ_REPEAT);  /* lost reply: retry */
    /* the same number with another request is not a retry (the ESTOP that was answered with
     * the STATUS reply and dropped) */
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 1, estop), NV_LINK_SEQ_REUSED);
    NV_CHECK_EQ_INT(nv_link_session_classify(&s, 1, estop), NV_LINK_SEQ_REUSED);
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 3, status), NV_LINK_SEQ_BAD);     /* skipped one */
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 0xFFFF, status), NV_LINK_SEQ_BAD);
    NV_CHECK_EQ_INT(nv_link_session_expected(&s), 2);
    /* classify never changes the session */
    NV_CHECK_EQ_INT(nv_link_session_classify(&s, 2, chunk0), NV_LINK_SEQ_NEW);
    NV_CHECK_EQ_INT(nv_link_session_expected(&s), 2);
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 2, chunk0), NV_LINK_SEQ_NEW);
    /* same command, other payload: reused too */
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 2, chunk1), NV_LINK_SEQ_REUSED);
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 2, chunk0), NV_LINK_SEQ_REPEAT);
    s.last_seq = 0xFFFF;
    NV_CHECK_EQ_INT(nv_link_session_expected(&s), 1);                    /* 0 is skipped */
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 1, info), NV_LINK_SEQ_NEW);
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 0, info), NV_LINK_SEQ_NEW);      /* reopen */
    NV_CHECK_EQ_INT(nv_link_session_check(&s, 0, info), NV_LINK_SEQ_NEW);      /* 0 always does */
    NV_CHECK_EQ_INT(nv_link_session_expected(&s), 1);
}

static void test_info(void)
{
    nv_link_info_t a, b;
    memset(&a, 0, sizeof a);
    a.fw_major = 0;
    a.fw_minor = 3;
    a.fw_patch = 1;
    a.run_state = 2;
    a.active_slot = 1;
    a.body_name_hash = 0xDEADBEEFu;
    a.n_joints = 8;
    a.n_terminals = 12;
    a.slot[1].valid = true;
    a.slot[1].state = NV_LINK_SLOT_STORED;
    a.boot_slot = 0;
    a.active_crc = 0x12345678u;
    a.slot[0].valid = false;
    a.slot[1].seq = 7;
    a.slot[1].len = 1234;
    a.slot[1].crc = 0xCAFEF00Du;
    strcpy(a.board, "mps2-an386");
    uint8_t p[NV_LINK_MAX_PAYLOAD];
    size_t n = nv_link_info_pack(p, sizeof p, &a);
    NV_CHECK_EQ_INT(n, 49 + 10);
    NV_CHECK_EQ_INT(p[0], 2);                                /* protocol 2 */
    NV_CHECK(nv_link_info_unpack(p, n, &b));
    NV_CHECK_EQ_INT(b.body_name_hash, 0xDEADBEEFu);
    NV_CHECK(b.slot[1].valid && !b.slot[0].valid);
    NV_CHECK_EQ_INT(b.slot[1].state, NV_LINK_SLOT_STORED);
    NV_CHECK_EQ_INT(b.slot[0].state, NV_LINK_SLOT_EMPTY);
    NV_CHECK_EQ_INT(b.boot_slot, 0);
    NV_CHECK_EQ_INT(b.active_crc, 0x12345678u);
    NV_CHECK_EQ_INT(p[43], 0);
    NV_CHECK_EQ_INT(nv_rd32(p + 44), 0x12345678u);
    p[26] = 3;                                               /* no such slot state */
    NV_CHECK(!nv_link_info_unpack(p, n, &b));
    p[26] = NV_LINK_SLOT_STORED;
    NV_CHECK_EQ_INT(b.slot[1].len, 1234);
    NV_CHECK(strcmp(b.board, "mps2-an386") == 0);
    NV_CHECK_EQ_INT(nv_rd16(p + 39), NV_LINK_MAX_CHUNK);
    NV_CHECK(!nv_link_info_unpack(p, n - 1, &b));
    NV_CHECK_EQ_INT(nv_link_info_pack(p, 20, &a), 0);
}

int main(void)
{
    test_cobs_vectors();
    test_round_trip();
    test_corpus();
    test_sequence();
    test_info();
    return nv_test_summary("test_link");
}
