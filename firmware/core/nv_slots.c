/* nv_slots.c - see nv_slots.h and docs/storage.md. */
#include "nv_slots.h"

#include <string.h>

#include "nv_crc.h"

static void le32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static uint32_t rd32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static uint32_t slot_base(const nv_slots_t *s, uint8_t slot) { return (uint32_t)slot * s->slot_bytes; }

uint32_t nv_slots_capacity(const nv_slots_t *s) { return s->slot_bytes - s->data_off; }

/* CRC-32 of len image bytes of a slot, read back in small pieces (no image-sized buffer). */
static bool crc_of(const nv_slots_t *s, uint8_t slot, uint32_t len, uint32_t *crc)
{
    uint8_t tmp[64];
    uint32_t c = 0, off = slot_base(s, slot) + s->data_off;
    while (len > 0) {
        size_t m = len < sizeof tmp ? len : sizeof tmp;
        if (!s->st.read(s->st.ctx, off, tmp, m)) return false;
        c = nv_crc32(c, tmp, m);
        off += (uint32_t)m;
        len -= (uint32_t)m;
    }
    *crc = c;
    return true;
}

static void read_header(nv_slots_t *s, uint8_t slot)
{
    nv_slot_header_t *h = &s->hdr[slot];
    uint8_t b[NV_SLOTS_HEADER_BYTES];
    memset(h, 0, sizeof *h);
    if (!s->st.read(s->st.ctx, slot_base(s, slot), b, sizeof b)) return;
    uint32_t magic = rd32(b);
    if ((magic != NV_SLOTS_MAGIC && magic != NV_SLOTS_MAGIC_STORED) || nv_crc32(0, b, 16) != rd32(b + 16))
        return;
    h->seq = rd32(b + 4);
    h->len = rd32(b + 8);
    h->crc = rd32(b + 12);
    if (h->seq == 0 || h->seq == 0xFFFFFFFFu || h->len > nv_slots_capacity(s)) return;
    uint32_t crc;
    if (!crc_of(s, slot, h->len, &crc) || crc != h->crc) return;
    h->valid = true;
    h->bootable = magic == NV_SLOTS_MAGIC;
}

nv_slots_err_t nv_slots_scan(nv_slots_t *s)
{
    for (uint8_t k = 0; k < NV_SLOTS_N; k++) read_header(s, k);
    return NV_SLOTS_OK;
}

nv_slots_err_t nv_slots_init(nv_slots_t *s, const nv_storage_t *st, uint32_t erase_block)
{
    memset(s, 0, sizeof *s);
    s->st = *st;
    s->writing = NV_SLOTS_NONE;
    if (erase_block == 0) erase_block = 1;
    s->data_off = erase_block > 32u ? erase_block : 32u;
    /* round the data offset and the slot size to whole erase blocks */
    s->data_off = (s->data_off + erase_block - 1u) / erase_block * erase_block;
    s->slot_bytes = st->size / NV_SLOTS_N / erase_block * erase_block;
    if (s->slot_bytes <= s->data_off) {
        s->slot_bytes = 0;
        return NV_SLOTS_ERR_GEOMETRY;
    }
    return nv_slots_scan(s);
}

uint8_t nv_slots_pick(const nv_slots_t *s, uint8_t exclude)
{
    uint8_t best = NV_SLOTS_NONE;
    for (uint8_t k = 0; k < NV_SLOTS_N; k++) {
        if (k == exclude || !s->hdr[k].valid || !s->hdr[k].bootable) continue;
        if (best == NV_SLOTS_NONE || s->hdr[k].seq > s->hdr[best].seq) best = k;
    }
    return best;
}

uint8_t nv_slots_boot(const nv_slots_t *s) { return nv_slots_pick(s, NV_SLOTS_NONE); }

/* The highest sequence number of any valid slot, stored or bootable: every header written
 * gets a higher one, so the numbers stay unique. */
static uint32_t newest_seq(const nv_slots_t *s)
{
    uint32_t m = 0;
    for (uint8_t k = 0; k < NV_SLOTS_N; k++)
        if (s->hdr[k].valid && s->hdr[k].seq > m) m = s->hdr[k].seq;
    return m;
}

uint8_t nv_slots_upload_target(const nv_slots_t *s, uint8_t running)
{
    uint8_t boot = nv_slots_boot(s), best = NV_SLOTS_NONE;
    for (uint8_t k = 0; k < NV_SLOTS_N; k++) {
        if (k == boot || k == running) continue;
        /* of two candidate slots: an invalid one, else the older */
        if (best == NV_SLOTS_NONE || (s->hdr[best].valid && (!s->hdr[k].valid || s->hdr[k].seq < s->hdr[best].seq)))
            best = k;
    }
    return best;
}

nv_slots_err_t nv_slots_begin(nv_slots_t *s, uint32_t len, uint32_t crc, uint8_t running,
                              uint8_t *slot)
{
    if (s->slot_bytes == 0) return NV_SLOTS_ERR_GEOMETRY;
    if (len > nv_slots_capacity(s)) return NV_SLOTS_ERR_TOO_BIG;
    uint8_t idle = nv_slots_upload_target(s, running);
    if (idle == NV_SLOTS_NONE) return NV_SLOTS_ERR_IN_USE;
    /* step 1: the idle slot is invalid from now on, whatever its old header said */
    uint8_t zero[NV_SLOTS_HEADER_BYTES] = {0};
    s->writing = NV_SLOTS_NONE;
    s->hdr[idle].valid = false;
    if (!s->st.write(s->st.ctx, slot_base(s, idle), zero, sizeof zero)) return NV_SLOTS_ERR_IO;
    s->writing = idle;
    s->w_len = len;
    s->w_crc = crc;
    s->w_done = 0;
    if (slot) *slot = idle;
    return NV_SLOTS_OK;
}

nv_slots_err_t nv_slots_write(nv_slots_t *s, uint32_t offset, const uint8_t *data, size_t n)
{
    if (s->writing == NV_SLOTS_NONE) return NV_SLOTS_ERR_STATE;
    if (offset != s->w_done) return NV_SLOTS_ERR_OFFSET;
    if (n > s->w_len - s->w_done) return NV_SLOTS_ERR_TOO_BIG;
    if (n == 0) return NV_SLOTS_OK;
    if (!s->st.write(s->st.ctx, slot_base(s, s->writing) + s->data_off + offset, data, n))
        return NV_SLOTS_ERR_IO;
    s->w_done += (uint32_t)n;
    return NV_SLOTS_OK;
}

void nv_slots_abort(nv_slots_t *s) { s->writing = NV_SLOTS_NONE; }

static bool write_header(nv_slots_t *s, uint8_t slot, uint32_t magic, uint32_t seq, uint32_t len,
                         uint32_t crc)
{
    uint8_t b[NV_SLOTS_HEADER_BYTES];
    le32(b, magic);
    le32(b + 4, seq);
    le32(b + 8, len);
    le32(b + 12, crc);
    le32(b + 16, nv_crc32(0, b, 16));
    return s->st.write(s->st.ctx, slot_base(s, slot), b, sizeof b);
}

nv_slots_err_t nv_slots_commit(nv_slots_t *s, uint8_t *slot, uint32_t *seq)
{
    if (s->writing == NV_SLOTS_NONE) return NV_SLOTS_ERR_STATE;
    uint8_t k = s->writing;
    if (s->w_done != s->w_len) return NV_SLOTS_ERR_OFFSET;
    /* step 3: verify what the storage holds, not what we meant to write */
    uint32_t crc;
    if (!crc_of(s, k, s->w_len, &crc)) return NV_SLOTS_ERR_IO;
    if (crc != s->w_crc) {
        s->writing = NV_SLOTS_NONE;
        return NV_SLOTS_ERR_VERIFY;
    }
    uint32_t next = newest_seq(s) + 1u;
    if (next == 0xFFFFFFFFu) next = 1u;   /* 4 billion uploads later: start over */
    /* step 4: the header last, as a stored (not bootable) slot: only ACTIVATE makes a slot the
     * boot slot, so the boot gait is the same before, during and after this write */
    s->writing = NV_SLOTS_NONE;
    if (!write_header(s, k, NV_SLOTS_MAGIC_STORED, next, s->w_len, s->w_crc)) return NV_SLOTS_ERR_IO;
    read_header(s, k);
    if (!s->hdr[k].valid) return NV_SLOTS_ERR_VERIFY;
    if (slot) *slot = k;
    if (seq) *seq = next;
    return NV_SLOTS_OK;
}

nv_slots_err_t nv_slots_read(const nv_slots_t *s, uint8_t slot, uint32_t offset, uint8_t *buf,
                             size_t n)
{
    if (slot >= NV_SLOTS_N || !s->hdr[slot].valid) return NV_SLOTS_ERR_STATE;
    if (offset > s->hdr[slot].len || n > s->hdr[slot].len - offset) return NV_SLOTS_ERR_TOO_BIG;
    if (!s->st.read(s->st.ctx, slot_base(s, slot) + s->data_off + offset, buf, n))
        return NV_SLOTS_ERR_IO;
    return NV_SLOTS_OK;
}

nv_slots_err_t nv_slots_read_pending(const nv_slots_t *s, uint32_t offset, uint8_t *buf, size_t n)
{
    if (s->writing == NV_SLOTS_NONE) return NV_SLOTS_ERR_STATE;
    if (offset > s->w_done || n > s->w_done - offset) return NV_SLOTS_ERR_TOO_BIG;
    if (!s->st.read(s->st.ctx, slot_base(s, s->writing) + s->data_off + offset, buf, n))
        return NV_SLOTS_ERR_IO;
    return NV_SLOTS_OK;
}

nv_slots_err_t nv_slots_activate(nv_slots_t *s, uint8_t slot)
{
    if (slot >= NV_SLOTS_N || !s->hdr[slot].valid) return NV_SLOTS_ERR_STATE;
    uint8_t newest = nv_slots_boot(s);
    /* Already the boot slot: nothing to write. This comes before the upload check: an upload
     * begun and never committed (the host gave up, the cable was pulled) used to leave
     * `writing` set, and ACTIVATE of the very gait that was running and booting was then
     * refused with a bare STATE error until the next UPLOAD_BEGIN or reset. */
    if (newest == slot) return NV_SLOTS_OK;
    /* With two slots the upload goes to the idle one, which begin made invalid, so this
     * refuses nothing the check above lets through; it keeps a rollback from racing a commit
     * if the store ever holds more slots. */
    if (s->writing != NV_SLOTS_NONE) return NV_SLOTS_ERR_STATE;
    uint32_t next = newest_seq(s) + 1u;
    if (next == 0xFFFFFFFFu) next = 1u;
    const nv_slot_header_t h = s->hdr[slot];
    if (!write_header(s, slot, NV_SLOTS_MAGIC, next, h.len, h.crc)) {
        read_header(s, slot);
        return NV_SLOTS_ERR_IO;
    }
    read_header(s, slot);
    if (!s->hdr[slot].valid) return NV_SLOTS_ERR_VERIFY;
    return NV_SLOTS_OK;
}

const char *nv_slots_strerror(nv_slots_err_t err)
{
    switch (err) {
    case NV_SLOTS_OK: return "ok";
    case NV_SLOTS_ERR_NO_SLOT: return "no valid gait in storage: upload one with `nervo upload`";
    case NV_SLOTS_ERR_TOO_BIG: return "image larger than a storage slot";
    case NV_SLOTS_ERR_STATE: return "not now: no upload in progress (send UPLOAD_BEGIN), no valid gait in that slot, or an upload in progress (finish it before ACTIVATE of another slot)";
    case NV_SLOTS_ERR_OFFSET: return "upload bytes out of order or incomplete";
    case NV_SLOTS_ERR_IO: return "storage read or write failed";
    case NV_SLOTS_ERR_VERIFY: return "read-back of the written image does not match its CRC";
    case NV_SLOTS_ERR_GEOMETRY: return "storage too small for two gait slots";
    case NV_SLOTS_ERR_IN_USE: return "both slots are in use: one holds the running gait, the other the boot gait; ACTIVATE the running gait's slot (it becomes the boot gait) or reset, then upload";
    }
    return "unknown storage error";
}
