/* nv_dxl.c - see nv_dxl.h. Packet formats: ROBOTIS e-manual, Protocol 1.0 and 2.0. */
#include "nv_dxl.h"

#include <string.h>

#include "nv_crc.h"

/* ======================================================================================
 * Builders
 * ====================================================================================== */

static bool id2_ok(uint8_t id) { return id <= NV_DXL2_MAX_ID || id == NV_DXL_BROADCAST_ID; }
static bool id1_ok(uint8_t id) { return id <= NV_DXL1_MAX_ID || id == NV_DXL_BROADCAST_ID; }

/* The body of a 2.0 packet is the instruction followed by two parameter pieces (a fixed
 * prefix and a payload), so builders need no scratch copy. */
static size_t build2(uint8_t *out, size_t cap, uint8_t id, uint8_t inst, const uint8_t *p1,
                     size_t n1, const uint8_t *p2, size_t n2)
{
    if (out == NULL || cap < 10u || !id2_ok(id)) return 0;
    out[0] = 0xFF;
    out[1] = 0xFF;
    out[2] = 0xFD;
    out[3] = 0x00;
    out[4] = id;
    size_t k = 7;
    uint8_t h2 = 0, h1 = 0;  /* the two body bytes before this one, unstuffed */
    size_t n_body = 1u + n1 + n2;
    for (size_t i = 0; i < n_body; i++) {
        uint8_t b = i == 0 ? inst : (i - 1u < n1 ? p1[i - 1u] : p2[i - 1u - n1]);
        if (k + 2u >= cap) return 0;           /* room for b and the CRC */
        out[k++] = b;
        if (h2 == 0xFF && h1 == 0xFF && b == 0xFD) {
            /* e-manual "Byte Stuffing": FF FF FD in the body gets an extra FD, so the
             * header pattern never appears inside a packet. */
            if (k + 2u >= cap) return 0;
            out[k++] = 0xFD;
        }
        h2 = h1;
        h1 = b;
    }
    size_t len = k - 7u + 2u;
    if (len > 0xFFFFu) return 0;
    out[5] = (uint8_t)(len & 0xFFu);
    out[6] = (uint8_t)(len >> 8);
    uint16_t crc = nv_crc16_dxl(0, out, k);
    out[k++] = (uint8_t)(crc & 0xFFu);
    out[k++] = (uint8_t)(crc >> 8);
    return k;
}

size_t nv_dxl2_build(uint8_t *out, size_t cap, uint8_t id, uint8_t inst,
                     const uint8_t *params, size_t n_params)
{
    if (params == NULL && n_params > 0) return 0;
    return build2(out, cap, id, inst, params, n_params, NULL, 0);
}

size_t nv_dxl2_ping(uint8_t *out, size_t cap, uint8_t id)
{
    return build2(out, cap, id, NV_DXL_INST_PING, NULL, 0, NULL, 0);
}

static void put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

size_t nv_dxl2_read(uint8_t *out, size_t cap, uint8_t id, uint16_t addr, uint16_t len)
{
    uint8_t p[4];
    put16(p, addr);
    put16(p + 2, len);
    return build2(out, cap, id, NV_DXL_INST_READ, p, 4, NULL, 0);
}

size_t nv_dxl2_write(uint8_t *out, size_t cap, uint8_t id, uint16_t addr,
                     const uint8_t *data, uint16_t len)
{
    if (data == NULL && len > 0) return 0;
    uint8_t p[2];
    put16(p, addr);
    return build2(out, cap, id, NV_DXL_INST_WRITE, p, 2, data, len);
}

size_t nv_dxl2_reboot(uint8_t *out, size_t cap, uint8_t id)
{
    return build2(out, cap, id, NV_DXL_INST_REBOOT, NULL, 0, NULL, 0);
}

size_t nv_dxl2_sync_read(uint8_t *out, size_t cap, uint16_t addr, uint16_t len,
                         const uint8_t *ids, size_t n_ids, bool fast)
{
    if (ids == NULL || n_ids == 0) return 0;
    for (size_t k = 0; k < n_ids; k++)
        if (ids[k] > NV_DXL2_MAX_ID) return 0;
    uint8_t p[4];
    put16(p, addr);
    put16(p + 2, len);
    return build2(out, cap, NV_DXL_BROADCAST_ID,
                  fast ? NV_DXL_INST_FAST_SYNC_READ : NV_DXL_INST_SYNC_READ, p, 4, ids, n_ids);
}

/* Sync write interleaves IDs and data, so it stuffs through a small per-byte generator:
 * the bytes are produced in order and fed to the same stuffing loop as build2. */
size_t nv_dxl2_sync_write(uint8_t *out, size_t cap, uint16_t addr, uint16_t len,
                          const uint8_t *ids, size_t n_ids, const uint8_t *data)
{
    if (ids == NULL || n_ids == 0 || (data == NULL && len > 0)) return 0;
    if (out == NULL || cap < 10u) return 0;
    for (size_t k = 0; k < n_ids; k++)
        if (ids[k] > NV_DXL2_MAX_ID) return 0;
    out[0] = 0xFF;
    out[1] = 0xFF;
    out[2] = 0xFD;
    out[3] = 0x00;
    out[4] = NV_DXL_BROADCAST_ID;
    size_t k = 7;
    uint8_t h2 = 0, h1 = 0;
    size_t per = (size_t)len + 1u;
    size_t n_body = 5u + n_ids * per;
    for (size_t i = 0; i < n_body; i++) {
        uint8_t b;
        if (i == 0) {
            b = NV_DXL_INST_SYNC_WRITE;
        } else if (i < 5u) {
            uint16_t v = i < 3u ? addr : len;
            b = (i & 1u) ? (uint8_t)(v & 0xFFu) : (uint8_t)(v >> 8);
        } else {
            size_t j = i - 5u, s = j / per, o = j % per;
            b = o == 0 ? ids[s] : data[s * len + (o - 1u)];
        }
        if (k + 2u >= cap) return 0;
        out[k++] = b;
        if (h2 == 0xFF && h1 == 0xFF && b == 0xFD) {
            if (k + 2u >= cap) return 0;
            out[k++] = 0xFD;
        }
        h2 = h1;
        h1 = b;
    }
    size_t plen = k - 7u + 2u;
    if (plen > 0xFFFFu) return 0;
    put16(out + 5, (uint16_t)plen);
    uint16_t crc = nv_crc16_dxl(0, out, k);
    put16(out + k, crc);
    return k + 2u;
}

size_t nv_dxl2_status(uint8_t *out, size_t cap, uint8_t id, uint8_t error,
                      const uint8_t *params, size_t n_params)
{
    if (params == NULL && n_params > 0) return 0;
    if (id > NV_DXL2_MAX_ID) return 0;
    return build2(out, cap, id, NV_DXL_INST_STATUS, &error, 1, params, n_params);
}

size_t nv_dxl2_fast_reply(uint8_t *out, size_t cap, const uint8_t *ids, const uint8_t *errors,
                          size_t n_ids, const uint8_t *data, uint16_t len)
{
    if (out == NULL || ids == NULL || errors == NULL || n_ids == 0 || (data == NULL && len > 0))
        return 0;
    size_t total = 8u + n_ids * ((size_t)len + 4u);
    if (total > cap || total - 7u > 0xFFFFu) return 0;
    out[0] = 0xFF;
    out[1] = 0xFF;
    out[2] = 0xFD;
    out[3] = 0x00;
    out[4] = NV_DXL_BROADCAST_ID;
    put16(out + 5, (uint16_t)(total - 7u));
    out[7] = NV_DXL_INST_STATUS;
    size_t k = 8;
    for (size_t s = 0; s < n_ids; s++) {
        out[k++] = errors[s];
        out[k++] = ids[s];
        if (len > 0) memcpy(out + k, data + s * len, len);
        k += len;
        put16(out + k, nv_crc16_dxl(0, out, k));
        k += 2;
    }
    return k;
}

static size_t build1(uint8_t *out, size_t cap, uint8_t id, uint8_t inst, const uint8_t *p1,
                     size_t n1, const uint8_t *p2, size_t n2)
{
    if (out == NULL || !id1_ok(id)) return 0;
    size_t n = n1 + n2;
    if (n + 2u > 0xFFu || n + 6u > cap) return 0;
    out[0] = 0xFF;
    out[1] = 0xFF;
    out[2] = id;
    out[3] = (uint8_t)(n + 2u);
    out[4] = inst;
    if (n1) memcpy(out + 5, p1, n1);
    if (n2) memcpy(out + 5 + n1, p2, n2);
    unsigned sum = 0;
    for (size_t i = 2; i < n + 5u; i++) sum += out[i];
    out[n + 5u] = (uint8_t)(~sum & 0xFFu);
    return n + 6u;
}

size_t nv_dxl1_build(uint8_t *out, size_t cap, uint8_t id, uint8_t inst,
                     const uint8_t *params, size_t n_params)
{
    if (params == NULL && n_params > 0) return 0;
    return build1(out, cap, id, inst, params, n_params, NULL, 0);
}

size_t nv_dxl1_ping(uint8_t *out, size_t cap, uint8_t id)
{
    return build1(out, cap, id, NV_DXL_INST_PING, NULL, 0, NULL, 0);
}

size_t nv_dxl1_read(uint8_t *out, size_t cap, uint8_t id, uint8_t addr, uint8_t len)
{
    uint8_t p[2] = {addr, len};
    return build1(out, cap, id, NV_DXL_INST_READ, p, 2, NULL, 0);
}

size_t nv_dxl1_write(uint8_t *out, size_t cap, uint8_t id, uint8_t addr,
                     const uint8_t *data, uint8_t len)
{
    if (data == NULL && len > 0) return 0;
    return build1(out, cap, id, NV_DXL_INST_WRITE, &addr, 1, data, len);
}

size_t nv_dxl1_sync_write(uint8_t *out, size_t cap, uint8_t addr, uint8_t len,
                          const uint8_t *ids, size_t n_ids, const uint8_t *data)
{
    if (out == NULL || ids == NULL || n_ids == 0 || (data == NULL && len > 0)) return 0;
    size_t n = 2u + n_ids * ((size_t)len + 1u);
    if (n + 2u > 0xFFu || n + 6u > cap) return 0;
    out[0] = 0xFF;
    out[1] = 0xFF;
    out[2] = NV_DXL_BROADCAST_ID;
    out[3] = (uint8_t)(n + 2u);
    out[4] = NV_DXL_INST_SYNC_WRITE;
    out[5] = addr;
    out[6] = len;
    size_t k = 7;
    for (size_t s = 0; s < n_ids; s++) {
        if (ids[s] > NV_DXL1_MAX_ID) return 0;
        out[k++] = ids[s];
        if (len) memcpy(out + k, data + s * len, len);
        k += len;
    }
    unsigned sum = 0;
    for (size_t i = 2; i < k; i++) sum += out[i];
    out[k++] = (uint8_t)(~sum & 0xFFu);
    return k;
}

size_t nv_dxl1_status(uint8_t *out, size_t cap, uint8_t id, uint8_t error,
                      const uint8_t *params, size_t n_params)
{
    if ((params == NULL && n_params > 0) || id > NV_DXL1_MAX_ID) return 0;
    return build1(out, cap, id, error, params, n_params, NULL, 0);
}

/* ======================================================================================
 * Parser
 * ====================================================================================== */

void nv_dxl_rx_init(nv_dxl_rx_t *rx, nv_dxl_proto_t proto)
{
    memset(rx, 0, sizeof *rx);
    rx->proto = (uint8_t)proto;
}

void nv_dxl_rx_clear(nv_dxl_rx_t *rx)
{
    rx->n = 0;
    rx->done = 0;
}

static void rx_drop(nv_dxl_rx_t *rx, size_t k)
{
    if (k >= rx->n) {
        rx->n = 0;
        return;
    }
    memmove(rx->buf, rx->buf + k, rx->n - k);
    rx->n = (uint16_t)(rx->n - k);
}

/* Could p[0..m) be the start of a header? 2.0: FF FF FD 00. 1.0: FF FF and an ID that is
 * not FF (FF FF FF is noise or the tail of a preamble: the header starts one byte later). */
static const uint8_t hdr2[4] = {0xFF, 0xFF, 0xFD, 0x00};

static bool hdr_prefix(uint8_t proto, const uint8_t *p, size_t m)
{
    if (proto == NV_DXL_PROTO_2) {
        for (size_t i = 0; i < m && i < 4u; i++)
            if (p[i] != hdr2[i]) return false;
        return true;
    }
    if (m > 0 && p[0] != 0xFF) return false;
    if (m > 1 && p[1] != 0xFF) return false;
    if (m > 2 && p[2] == 0xFF) return false;
    return true;
}

/* Remove 2.0 stuffing from buf[7, end) in place; returns the new end. The history is kept in
 * locals because the in-place copy overwrites bytes the test still needs. */
static size_t unstuff2(uint8_t *buf, size_t end)
{
    size_t w = 7;
    uint8_t r3 = 0, r2 = 0, r1 = 0;  /* the three raw bytes before this one */
    for (size_t i = 7; i < end; i++) {
        uint8_t b = buf[i];
        bool stuffed = r3 == 0xFF && r2 == 0xFF && r1 == 0xFD && b == 0xFD && i >= 10u;
        r3 = r2;
        r2 = r1;
        r1 = b;
        if (stuffed) {
            /* FF FF FD FD -> FF FF FD; the dropped FD cannot start another FF FF FD, so the
             * history may keep it. */
            continue;
        }
        buf[w++] = b;
    }
    return w;
}

static nv_dxl_rx_result_t rx_scan(nv_dxl_rx_t *rx)
{
    const bool v2 = rx->proto == NV_DXL_PROTO_2;
    const size_t head = v2 ? 7u : 4u;        /* bytes up to and including LEN */
    for (;;) {
        size_t skip = 0;
        while (skip < rx->n && !hdr_prefix(rx->proto, rx->buf + skip, rx->n - skip)) skip++;
        if (skip) {
            rx->count.junk_bytes += (uint32_t)skip;
            rx_drop(rx, skip);
        }
        if (rx->n < head) return NV_DXL_RX_MORE;
        const uint8_t *b = rx->buf;
        size_t len, total;
        if (v2) {
            if (b[4] == 0xFF || b[4] == 0xFD) {
                rx->count.bad_id++;
                rx->count.junk_bytes++;
                rx_drop(rx, 1);
                continue;
            }
            len = (size_t)b[5] | ((size_t)b[6] << 8);
            total = 7u + len;
            if (len < 3u || total > NV_DXL_RX_CAP) {
                rx->count.bad_len++;
                rx->count.junk_bytes++;
                rx_drop(rx, 1);
                continue;
            }
        } else {
            len = b[3];
            total = 4u + len;
            if (len < 2u || total > NV_DXL_RX_CAP) {
                rx->count.bad_len++;
                rx->count.junk_bytes++;
                rx_drop(rx, 1);
                continue;
            }
        }
        if (rx->n < total) return NV_DXL_RX_MORE;
        bool good;
        if (v2) {
            uint16_t crc = nv_crc16_dxl(0, b, total - 2u);
            good = crc == (uint16_t)(b[total - 2u] | (b[total - 1u] << 8));
        } else {
            unsigned sum = 0;
            for (size_t i = 2; i < total - 1u; i++) sum += b[i];
            good = (uint8_t)(~sum & 0xFFu) == b[total - 1u];
        }
        if (!good) {
            /* Resynchronise inside what we hold: a truncated packet may have swallowed the
             * header of a good one. */
            rx->count.bad_crc++;
            rx->count.junk_bytes++;
            rx_drop(rx, 1);
            continue;
        }
        nv_dxl_frame_t *f = &rx->frame;
        f->proto = rx->proto;
        if (v2) {
            f->id = rx->buf[4];
            f->inst = rx->buf[7];
            /* Fast Sync/Bulk Read replies (ID 0xFE, status) are never stuffed (e-manual). */
            size_t end = total - 2u;
            if (!(f->id == NV_DXL_BROADCAST_ID && f->inst == NV_DXL_INST_STATUS))
                end = unstuff2(rx->buf, end);
            f->params = rx->buf + 8;
            f->n_params = (uint16_t)(end - 8u);
        } else {
            f->id = rx->buf[2];
            f->inst = rx->buf[4];
            f->params = rx->buf + 5;
            f->n_params = (uint16_t)(len - 2u);
        }
        rx->done = (uint16_t)total;
        rx->count.frames++;
        return NV_DXL_RX_FRAME;
    }
}

nv_dxl_rx_result_t nv_dxl_rx_feed(nv_dxl_rx_t *rx, uint8_t byte)
{
    if (rx->done) {
        /* The last packet's bytes go now: its frame was valid until this call. Bytes after it
         * (held during a resynchronisation) stay and are scanned again. */
        rx_drop(rx, rx->done);
        rx->done = 0;
    }
    /* rx_scan leaves n < NV_DXL_RX_CAP unless it reported a packet of at least 6 bytes, which
     * the drop above removed, so there is always room for one byte. */
    if (rx->n >= NV_DXL_RX_CAP) {
        rx->count.junk_bytes++;
        rx_drop(rx, 1);
    }
    rx->buf[rx->n++] = byte;
    return rx_scan(rx);
}

bool nv_dxl_status_parse(const nv_dxl_frame_t *f, nv_dxl_status_t *st)
{
    if (f->proto == NV_DXL_PROTO_2) {
        if (f->inst != NV_DXL_INST_STATUS || f->n_params < 1u) return false;
        st->id = f->id;
        st->error = f->params[0];
        st->alert = (st->error & NV_DXL2_ERR_ALERT) != 0;
        st->err_num = (uint8_t)(st->error & 0x7Fu);
        st->data = f->params + 1;
        st->n_data = (uint16_t)(f->n_params - 1u);
        return true;
    }
    st->id = f->id;
    st->error = f->inst;
    st->alert = (st->error & NV_DXL1_ERR_HARDWARE) != 0;
    st->err_num = (uint8_t)(st->error & 0x7Fu & (uint8_t)~NV_DXL1_ERR_HARDWARE);
    st->data = f->params;
    st->n_data = f->n_params;
    return true;
}

bool nv_dxl2_fast_reply_split(const nv_dxl_frame_t *f, const uint8_t *ids, size_t n_ids,
                              uint16_t len, nv_dxl_status_t *out)
{
    if (f->proto != NV_DXL_PROTO_2 || f->id != NV_DXL_BROADCAST_ID ||
        f->inst != NV_DXL_INST_STATUS || n_ids == 0)
        return false;
    size_t seg = (size_t)len + 4u;
    /* the parser strips the packet CRC, which is the last segment's CRC */
    if ((size_t)f->n_params + 2u != n_ids * seg) return false;
    for (size_t k = 0; k < n_ids; k++) {
        const uint8_t *p = f->params + k * seg;
        if (p[1] != ids[k]) return false;
        out[k].id = p[1];
        out[k].error = p[0];
        out[k].alert = (p[0] & NV_DXL2_ERR_ALERT) != 0;
        out[k].err_num = (uint8_t)(p[0] & 0x7Fu);
        out[k].data = p + 2;
        out[k].n_data = len;
    }
    return true;
}

/* ======================================================================================
 * Timing
 * ====================================================================================== */

uint32_t nv_dxl_bytes_us(uint32_t baud, uint32_t n_bytes)
{
    if (baud == 0) return UINT32_MAX;
    uint64_t bits_us = (uint64_t)n_bytes * 10u * 1000000u;
    uint64_t us = (bits_us + baud - 1u) / baud;
    return us > UINT32_MAX ? UINT32_MAX : (uint32_t)us;
}

uint32_t nv_dxl_timeout_us(const nv_dxl_timing_t *t, uint32_t reply_bytes, uint32_t n_replies)
{
    uint64_t us = (uint64_t)n_replies * t->return_delay_us + nv_dxl_bytes_us(t->baud, reply_bytes) +
                  t->margin_us;
    /* keep it below 2^31 so the wrap-safe signed comparison of the deadline stays right */
    return us > 0x7FFFFFFFu ? 0x7FFFFFFFu : (uint32_t)us;
}

uint32_t nv_dxl_txn_timeout_us(const nv_dxl_timing_t *t, uint32_t request_bytes,
                               uint32_t reply_bytes, uint32_t n_replies)
{
    uint64_t us = (uint64_t)nv_dxl_bytes_us(t->baud, request_bytes) +
                  nv_dxl_timeout_us(t, reply_bytes, n_replies);
    return us > 0x7FFFFFFFu ? 0x7FFFFFFFu : (uint32_t)us;
}

/* ======================================================================================
 * Transactions
 * ====================================================================================== */

void nv_dxl_bus_init(nv_dxl_bus_t *bus, nv_dxl_proto_t proto, const nv_dxl_port_t *port,
                     const nv_dxl_timing_t *timing)
{
    memset(bus, 0, sizeof *bus);
    bus->proto = (uint8_t)proto;
    bus->port = *port;
    bus->timing = *timing;
    nv_dxl_rx_init(&bus->rx, proto);
}

nv_dxl_servo_counters_t *nv_dxl_servo(nv_dxl_bus_t *bus, uint8_t id)
{
    for (size_t k = 0; k < bus->n_servos; k++)
        if (bus->servo[k].id == id) return &bus->servo[k];
    if (bus->n_servos >= NV_DXL_MAX_SERVOS) return NULL;
    nv_dxl_servo_counters_t *c = &bus->servo[bus->n_servos++];
    memset(c, 0, sizeof *c);
    c->id = id;
    return c;
}

static void account(nv_dxl_bus_t *bus, uint8_t id, nv_dxl_result_t r, const nv_dxl_status_t *st)
{
    nv_dxl_servo_counters_t *c = nv_dxl_servo(bus, id);
    if (c == NULL) return;
    switch (r) {
    case NV_DXL_TIMEOUT: c->timeouts++; c->consecutive_fail++; break;
    case NV_DXL_CORRUPT: c->corrupt++; c->consecutive_fail++; break;
    default: break;
    }
    if (st != NULL) {
        c->replies++;
        c->consecutive_fail = 0;
        c->last_error = st->error;
        if (st->err_num) c->status_errors++;
        if (st->alert) c->alerts++;
    }
}

/* Put tx[0..len) on the line and return the time its first byte starts on the wire: now, or
 * when the bytes written before it have left if the port has not sent them yet (its write
 * returned early; nv_dxl_bus_t.tx_end_us). A board whose write blocks until the last stop bit
 * (hal.h) finds the line idle at every call, so the start is simply now. */
static uint32_t send(nv_dxl_bus_t *bus, size_t len)
{
    nv_dxl_rx_clear(&bus->rx);  /* whatever came before our request is stale */
    uint32_t now = bus->port.time_us(bus->port.ctx);
    uint32_t start = now;
    if (bus->tx_queued) {
        /* A lead longer than the bytes one call can queue is a stale tx_end_us from a write
         * long ago whose difference has wrapped, not a queue. */
        uint32_t lead = bus->tx_end_us - now;
        if ((int32_t)lead > 0 && lead <= nv_dxl_bytes_us(bus->timing.baud, 4u * NV_DXL_TX_CAP))
            start = bus->tx_end_us;
    }
    bus->port.write(bus->port.ctx, bus->tx, len);
    uint32_t wire_us = nv_dxl_bytes_us(bus->timing.baud, (uint32_t)len);
    bus->tx_end_us = start + (wire_us > 0x7FFFFFFFu ? 0x7FFFFFFFu : wire_us);
    bus->tx_queued = true;
    return start;
}

/* The deadline of a transaction whose request of request_bytes started at start_us. */
static uint32_t deadline(const nv_dxl_bus_t *bus, uint32_t start_us, size_t request_bytes,
                         uint32_t reply_bytes, uint32_t n_replies)
{
    return start_us +
           nv_dxl_txn_timeout_us(&bus->timing, (uint32_t)request_bytes, reply_bytes, n_replies);
}

static uint32_t rx_errors(const nv_dxl_rx_t *rx)
{
    return rx->count.bad_crc + rx->count.bad_len + rx->count.bad_id;
}

/* Wait for the next good frame until deadline_us (wrap-safe: deadlines are less than 2^31 us
 * ahead). One byte per read call: the bytes after a frame belong to the next servo's reply and
 * must stay in the port. */
static nv_dxl_result_t next_frame(nv_dxl_bus_t *bus, uint32_t deadline_us, uint32_t errors_before)
{
    for (;;) {
        uint8_t b;
        if (bus->port.read(bus->port.ctx, &b, 1) == 1) {
            if (nv_dxl_rx_feed(&bus->rx, b) == NV_DXL_RX_FRAME) return NV_DXL_OK;
            continue;
        }
        uint32_t now = bus->port.time_us(bus->port.ctx);
        if ((int32_t)(now - deadline_us) >= 0)
            /* bytes held beyond the last good packet are a reply cut short */
            return (rx_errors(&bus->rx) != errors_before || bus->rx.n > bus->rx.done)
                       ? NV_DXL_CORRUPT
                       : NV_DXL_TIMEOUT;
    }
}

/* Send tx[0..len) to one servo and wait for its status. */
static nv_dxl_result_t txrx_one(nv_dxl_bus_t *bus, size_t len, uint8_t id, uint32_t reply_bytes,
                                nv_dxl_status_t *st)
{
    uint32_t end = deadline(bus, send(bus, len), len, reply_bytes, 1);
    uint32_t e0 = rx_errors(&bus->rx);
    for (;;) {
        nv_dxl_result_t r = next_frame(bus, end, e0);
        if (r != NV_DXL_OK) {
            account(bus, id, r, NULL);
            return r;
        }
        if (bus->rx.frame.id != id || !nv_dxl_status_parse(&bus->rx.frame, st)) continue;
        account(bus, id, NV_DXL_OK, st);
        return st->err_num ? NV_DXL_STATUS_ERROR : NV_DXL_OK;
    }
}

/* Reply size of a 2.0 status with n data bytes, with room for worst-case stuffing. */
static uint32_t reply2_bytes(uint32_t n) { return 11u + n + n / 3u; }

nv_dxl_result_t nv_dxl_ping(nv_dxl_bus_t *bus, uint8_t id, uint16_t *model, uint8_t *fw)
{
    nv_dxl_status_t st;
    size_t n;
    nv_dxl_result_t r;
    if (bus->proto == NV_DXL_PROTO_2) {
        n = nv_dxl2_ping(bus->tx, sizeof bus->tx, id);
        if (n == 0 || id == NV_DXL_BROADCAST_ID) return NV_DXL_BAD_ARG;
        r = txrx_one(bus, n, id, reply2_bytes(3), &st);
        if (r != NV_DXL_OK) return r;
        if (st.n_data < 3u) {
            account(bus, id, NV_DXL_CORRUPT, NULL);
            return NV_DXL_CORRUPT;
        }
        if (model) *model = (uint16_t)(st.data[0] | (st.data[1] << 8));
        if (fw) *fw = st.data[2];
        return NV_DXL_OK;
    }
    n = nv_dxl1_ping(bus->tx, sizeof bus->tx, id);
    if (n == 0 || id == NV_DXL_BROADCAST_ID) return NV_DXL_BAD_ARG;
    r = txrx_one(bus, n, id, 6, &st);
    if (model) *model = 0;
    if (fw) *fw = 0;
    return r;
}

nv_dxl_result_t nv_dxl_read(nv_dxl_bus_t *bus, uint8_t id, uint16_t addr, uint16_t len,
                            uint8_t *out)
{
    nv_dxl_status_t st;
    size_t n;
    uint32_t reply;
    if (id == NV_DXL_BROADCAST_ID) return NV_DXL_BAD_ARG;
    if (bus->proto == NV_DXL_PROTO_2) {
        n = nv_dxl2_read(bus->tx, sizeof bus->tx, id, addr, len);
        reply = reply2_bytes(len);
    } else {
        if (addr > 0xFFu || len > 0xFFu) return NV_DXL_BAD_ARG;
        n = nv_dxl1_read(bus->tx, sizeof bus->tx, id, (uint8_t)addr, (uint8_t)len);
        reply = 6u + len;
    }
    if (n == 0 || (size_t)len + 12u > NV_DXL_RX_CAP) return NV_DXL_BAD_ARG;
    nv_dxl_result_t r = txrx_one(bus, n, id, reply, &st);
    if (r != NV_DXL_OK) return r;
    if (st.n_data != len) {
        account(bus, id, NV_DXL_CORRUPT, NULL);
        return NV_DXL_CORRUPT;
    }
    if (len) memcpy(out, st.data, len);
    return NV_DXL_OK;
}

nv_dxl_result_t nv_dxl_write(nv_dxl_bus_t *bus, uint8_t id, uint16_t addr, const uint8_t *data,
                             uint16_t len)
{
    size_t n;
    if (bus->proto == NV_DXL_PROTO_2) {
        n = nv_dxl2_write(bus->tx, sizeof bus->tx, id, addr, data, len);
    } else {
        if (addr > 0xFFu || len > 0xFFu) return NV_DXL_BAD_ARG;
        n = nv_dxl1_write(bus->tx, sizeof bus->tx, id, (uint8_t)addr, data, (uint8_t)len);
    }
    if (n == 0) return NV_DXL_BAD_ARG;
    if (id == NV_DXL_BROADCAST_ID) {
        send(bus, n);
        return NV_DXL_OK;
    }
    nv_dxl_status_t st;
    return txrx_one(bus, n, id, bus->proto == NV_DXL_PROTO_2 ? reply2_bytes(0) : 6u, &st);
}

nv_dxl_result_t nv_dxl_sync_write(nv_dxl_bus_t *bus, uint16_t addr, uint16_t len,
                                  const uint8_t *ids, size_t n_ids, const uint8_t *data)
{
    size_t n;
    if (bus->proto == NV_DXL_PROTO_2) {
        n = nv_dxl2_sync_write(bus->tx, sizeof bus->tx, addr, len, ids, n_ids, data);
    } else {
        if (addr > 0xFFu || len > 0xFFu) return NV_DXL_BAD_ARG;
        n = nv_dxl1_sync_write(bus->tx, sizeof bus->tx, (uint8_t)addr, (uint8_t)len, ids, n_ids,
                               data);
    }
    if (n == 0) return NV_DXL_BAD_ARG;
    send(bus, n);
    return NV_DXL_OK;
}

/* Sync Read of ids[0..n), servo k's data to out + at[k] * len and result to res[at[k]].
 * Replies are matched by ID, so a silent servo does not shift the others. */
static nv_dxl_result_t sync_read_at(nv_dxl_bus_t *bus, uint16_t addr, uint16_t len,
                                    const uint8_t *ids, const uint8_t *at, size_t n, uint8_t *out,
                                    nv_dxl_result_t *res)
{
    size_t m = nv_dxl2_sync_read(bus->tx, sizeof bus->tx, addr, len, ids, n, false);
    if (m == 0) return NV_DXL_BAD_ARG;
    bool answered[NV_DXL_MAX_SERVOS] = {false};
    uint32_t end = deadline(bus, send(bus, m), m, (uint32_t)n * reply2_bytes(len), (uint32_t)n);
    uint32_t e0 = rx_errors(&bus->rx);
    size_t left = n;
    nv_dxl_result_t first_bad = NV_DXL_OK, miss = NV_DXL_TIMEOUT;
    while (left > 0) {
        nv_dxl_result_t r = next_frame(bus, end, e0);
        if (r != NV_DXL_OK) {
            miss = r;
            break;
        }
        nv_dxl_status_t st;
        if (!nv_dxl_status_parse(&bus->rx.frame, &st)) continue;
        for (size_t k = 0; k < n; k++) {
            if (ids[k] != st.id || answered[k]) continue;
            answered[k] = true;
            left--;
            nv_dxl_result_t rk = NV_DXL_OK;
            if (st.err_num) {
                rk = NV_DXL_STATUS_ERROR;
            } else if (st.n_data != len) {
                rk = NV_DXL_CORRUPT;
            } else if (len) {
                memcpy(out + (size_t)at[k] * len, st.data, len);
            }
            account(bus, ids[k], rk == NV_DXL_CORRUPT ? NV_DXL_CORRUPT : NV_DXL_OK,
                    rk == NV_DXL_CORRUPT ? NULL : &st);
            res[at[k]] = rk;
            if (rk != NV_DXL_OK && first_bad == NV_DXL_OK) first_bad = rk;
            break;
        }
    }
    for (size_t k = 0; k < n; k++) {
        if (answered[k]) continue;
        res[at[k]] = miss;
        account(bus, ids[k], miss, NULL);
        if (first_bad == NV_DXL_OK) first_bad = miss;
    }
    return first_bad;
}

nv_dxl_result_t nv_dxl_sync_read(nv_dxl_bus_t *bus, uint16_t addr, uint16_t len,
                                 const uint8_t *ids, size_t n_ids, uint8_t *out,
                                 nv_dxl_result_t *res)
{
    if (bus->proto != NV_DXL_PROTO_2 || n_ids == 0 || n_ids > NV_DXL_MAX_SERVOS ||
        (size_t)len + 12u > NV_DXL_RX_CAP)
        return NV_DXL_BAD_ARG;
    uint8_t at[NV_DXL_MAX_SERVOS];
    for (size_t k = 0; k < n_ids; k++) at[k] = (uint8_t)k;
    return sync_read_at(bus, addr, len, ids, at, n_ids, out, res);
}

nv_dxl_result_t nv_dxl_fast_sync_read(nv_dxl_bus_t *bus, uint16_t addr, uint16_t len,
                                      const uint8_t *ids, size_t n_ids, uint8_t *out,
                                      nv_dxl_result_t *res)
{
    if (bus->proto != NV_DXL_PROTO_2 || n_ids == 0 || n_ids > NV_DXL_MAX_SERVOS ||
        (size_t)len + 12u > NV_DXL_RX_CAP)
        return NV_DXL_BAD_ARG;
    uint8_t fast_ids[NV_DXL_MAX_SERVOS], fast_at[NV_DXL_MAX_SERVOS];
    uint8_t slow_ids[NV_DXL_MAX_SERVOS], slow_at[NV_DXL_MAX_SERVOS];
    size_t n_fast = 0, n_slow = 0;
    for (size_t k = 0; k < n_ids; k++) {
        const nv_dxl_servo_counters_t *c = nv_dxl_servo(bus, ids[k]);
        if (c != NULL && c->no_fast) {
            slow_ids[n_slow] = ids[k];
            slow_at[n_slow++] = (uint8_t)k;
        } else {
            fast_ids[n_fast] = ids[k];
            fast_at[n_fast++] = (uint8_t)k;
        }
    }
    /* the whole fast reply must fit the parser, or it is read by Sync Read */
    if (8u + n_fast * ((size_t)len + 4u) > NV_DXL_RX_CAP) {
        for (size_t k = 0; k < n_fast; k++) {
            slow_ids[n_slow] = fast_ids[k];
            slow_at[n_slow++] = fast_at[k];
        }
        n_fast = 0;
    }
    nv_dxl_result_t first_bad = NV_DXL_OK;
    if (n_fast > 0) {
        size_t m = nv_dxl2_sync_read(bus->tx, sizeof bus->tx, addr, len, fast_ids, n_fast, true);
        if (m == 0) return NV_DXL_BAD_ARG;
        uint32_t t0 = send(bus, m);
        uint32_t reply = 8u + (uint32_t)n_fast * (len + 4u);
        /* the chained servos answer one after the other: one return delay each, as Sync Read */
        uint32_t end = deadline(bus, t0, m, reply, (uint32_t)n_fast);
        uint32_t e0 = rx_errors(&bus->rx);
        bool ok = false;
        nv_dxl_status_t st[NV_DXL_MAX_SERVOS];
        for (;;) {
            if (next_frame(bus, end, e0) != NV_DXL_OK) break;
            const nv_dxl_frame_t *f = &bus->rx.frame;
            if (f->id != NV_DXL_BROADCAST_ID || f->inst != NV_DXL_INST_STATUS) continue;
            ok = nv_dxl2_fast_reply_split(f, fast_ids, n_fast, len, st);
            break;
        }
        if (ok) {
            for (size_t k = 0; k < n_fast; k++) {
                nv_dxl_result_t rk = st[k].err_num ? NV_DXL_STATUS_ERROR : NV_DXL_OK;
                if (rk == NV_DXL_OK && len) memcpy(out + (size_t)fast_at[k] * len, st[k].data, len);
                account(bus, fast_ids[k], NV_DXL_OK, &st[k]);
                res[fast_at[k]] = rk;
                if (rk != NV_DXL_OK && first_bad == NV_DXL_OK) first_bad = rk;
            }
        } else {
            /* Fall back for this call: Sync Read finds out which servo is silent or lacks
             * Fast Sync Read, and the counters say so. */
            nv_dxl_result_t r = sync_read_at(bus, addr, len, fast_ids, fast_at, n_fast, out, res);
            if (r != NV_DXL_OK && first_bad == NV_DXL_OK) first_bad = r;
        }
    }
    if (n_slow > 0) {
        nv_dxl_result_t r = sync_read_at(bus, addr, len, slow_ids, slow_at, n_slow, out, res);
        if (r != NV_DXL_OK && first_bad == NV_DXL_OK) first_bad = r;
    }
    return first_bad;
}

bool nv_dxl_probe_fast(nv_dxl_bus_t *bus, uint8_t id, uint16_t addr, uint16_t len)
{
    nv_dxl_servo_counters_t *c = nv_dxl_servo(bus, id);
    if (bus->proto != NV_DXL_PROTO_2 || c == NULL || (size_t)len + 12u > NV_DXL_RX_CAP)
        return false;
    size_t m = nv_dxl2_sync_read(bus->tx, sizeof bus->tx, addr, len, &id, 1, true);
    if (m == 0) return false;
    /* the reply of one servo: header 8 + error, ID, data, CRC */
    uint32_t end = deadline(bus, send(bus, m), m, 12u + len, 1);
    uint32_t e0 = rx_errors(&bus->rx);
    bool ok = false;
    for (;;) {
        if (next_frame(bus, end, e0) != NV_DXL_OK) break;
        nv_dxl_status_t st;
        const nv_dxl_frame_t *f = &bus->rx.frame;
        if (f->id != NV_DXL_BROADCAST_ID || f->inst != NV_DXL_INST_STATUS) continue;
        ok = nv_dxl2_fast_reply_split(f, &id, 1, len, &st) && st.err_num == 0;
        break;
    }
    c->no_fast = !ok;
    return ok;
}

nv_dxl_result_t nv_dxl_reboot(nv_dxl_bus_t *bus, uint8_t id)
{
    if (bus->proto != NV_DXL_PROTO_2 || id == NV_DXL_BROADCAST_ID) return NV_DXL_BAD_ARG;
    size_t n = nv_dxl2_reboot(bus->tx, sizeof bus->tx, id);
    if (n == 0) return NV_DXL_BAD_ARG;
    nv_dxl_status_t st;
    return txrx_one(bus, n, id, reply2_bytes(0), &st);
}

size_t nv_dxl_scan(nv_dxl_bus_t *bus, uint8_t *ids, size_t cap)
{
    if (bus->proto != NV_DXL_PROTO_2) return 0;
    size_t n = nv_dxl2_ping(bus->tx, sizeof bus->tx, NV_DXL_BROADCAST_ID);
    uint32_t all = NV_DXL2_MAX_ID + 1u;
    uint32_t end = deadline(bus, send(bus, n), n, all * reply2_bytes(3), all);
    uint32_t e0 = rx_errors(&bus->rx);
    size_t found = 0;
    while (next_frame(bus, end, e0) == NV_DXL_OK) {
        nv_dxl_status_t st;
        if (!nv_dxl_status_parse(&bus->rx.frame, &st) || st.id > NV_DXL2_MAX_ID) continue;
        bool seen = false;
        for (size_t k = 0; k < found && !seen; k++) seen = ids[k] == st.id;
        if (seen || found >= cap) continue;
        ids[found++] = st.id;
        account(bus, st.id, NV_DXL_OK, &st);
    }
    return found;
}

const char *nv_dxl_strresult(nv_dxl_result_t r)
{
    switch (r) {
    case NV_DXL_OK: return "ok";
    case NV_DXL_TIMEOUT: return "no reply before the timeout: check the servo's power, ID, baud rate and wiring";
    case NV_DXL_CORRUPT: return "a reply failed its CRC or had the wrong shape: check the bus wiring, termination and baud rate";
    case NV_DXL_STATUS_ERROR: return "the servo refused the instruction (see its error byte)";
    case NV_DXL_BAD_ARG: return "bad argument: packet too large, reserved ID, too many servos, or not in this protocol";
    }
    return "unknown result";
}
