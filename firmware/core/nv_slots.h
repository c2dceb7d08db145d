/* nv_slots.h - two gait slots (A/B) in the board's persistent storage, so that a power cut
 * at any byte of an upload leaves the previous gait bootable. docs/storage.md has the layout.
 *
 * Storage is split in two halves; slot k starts at k * slot_bytes. Each slot is a header block
 * followed by the image:
 *   off size field
 *   0   4    magic "NVSL" (bootable: activated) or "NVSP" (stored: committed, not activated)
 *   4   4    sequence number (1 .. 0xFFFFFFFE; higher is newer; 0 and 0xFFFFFFFF, what erased
 *            EEPROM/flash reads, are never valid)
 *   8   4    image length in bytes
 *   12  4    CRC-32 (nv_crc32) of the image
 *   16  4    CRC-32 of bytes 0..15 of this header
 *   ...      up to data_off: unused
 *   data_off len  the image
 * A slot is valid when the magic, both CRCs, the sequence number and the length check out.
 * Boot takes the bootable valid slot with the highest sequence number (docs/storage.md):
 *   - an upload writes the slot that is neither the running gait's nor the boot slot;
 *   - only ACTIVATE (nv_slots_activate) changes the boot slot; UPLOAD_COMMIT does not;
 *   - so the running gait's slot is never written while it runs.
 * An upload:
 *   1. the target's header is overwritten with zeros (the slot is invalid from here on);
 *   2. the image is written;
 *   3. the image is read back and its CRC compared with the one the host announced;
 *   4. the header is written last, "NVSP", with sequence = newest + 1.
 * A cut anywhere leaves the boot slot as it was: the upload never writes it. ACTIVATE rewrites
 * the chosen slot's header as "NVSL" with sequence = newest + 1; a cut there leaves a header
 * whose CRC fails, and the previous boot slot boots. The header sits in its own erase block
 * (data_off = max(32, erase block)), so writing it never erases image bytes.
 *
 * Storage goes through nv_storage_t, not hal.h directly, so tests can cut the power at any
 * byte. A board fills it with hal_storage_size(), hal_storage_read and hal_storage_write.
 */
#ifndef NV_SLOTS_H
#define NV_SLOTS_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define NV_SLOTS_MAGIC        0x4C53564Eu  /* "NVSL" as a little-endian u32: a bootable slot */
#define NV_SLOTS_MAGIC_STORED 0x5053564Eu  /* "NVSP": stored by UPLOAD_COMMIT, not activated */
#define NV_SLOTS_HEADER_BYTES 20u
#define NV_SLOTS_N            2u
#define NV_SLOTS_NONE         0xFFu

typedef struct nv_storage {
    void *ctx;
    uint32_t size;                       /* bytes (hal_storage_size) */
    /* false on an out-of-range request or a device error */
    bool (*read)(void *ctx, uint32_t offset, uint8_t *buf, size_t len);
    /* durable when it returns true; a power cut may stop it at any byte */
    bool (*write)(void *ctx, uint32_t offset, const uint8_t *data, size_t len);
} nv_storage_t;

typedef enum nv_slots_err {
    NV_SLOTS_OK = 0,
    NV_SLOTS_ERR_NO_SLOT,     /* no valid slot (nothing uploaded yet, or both damaged) */
    NV_SLOTS_ERR_TOO_BIG,     /* image larger than a slot */
    NV_SLOTS_ERR_STATE,       /* write/commit without begin, a slot that is not a valid one,
                                 or activating another slot while an upload is in progress */
    NV_SLOTS_ERR_OFFSET,      /* chunk not at the next byte expected */
    NV_SLOTS_ERR_IO,          /* the storage refused a read or write */
    NV_SLOTS_ERR_VERIFY,      /* read-back CRC differs from the one announced */
    NV_SLOTS_ERR_GEOMETRY,    /* storage too small for two slots of one header block each */
    NV_SLOTS_ERR_IN_USE,      /* no slot to upload into: one holds the running gait, the other
                                 the boot gait */
} nv_slots_err_t;

typedef struct nv_slot_header {
    bool valid;
    bool bootable;            /* "NVSL": activated; "NVSP" (stored) slots are never booted */
    uint32_t seq;
    uint32_t len;
    uint32_t crc;
} nv_slot_header_t;

typedef struct nv_slots {
    nv_storage_t st;
    uint32_t slot_bytes;      /* size of one slot region */
    uint32_t data_off;        /* image offset inside a slot */
    nv_slot_header_t hdr[NV_SLOTS_N];   /* from the last scan */
    /* upload in progress */
    uint8_t writing;          /* slot being written, NV_SLOTS_NONE if none */
    uint32_t w_len, w_crc, w_done;
} nv_slots_t;

/* erase_block: the storage's erase unit in bytes (1 for EEPROM or a file). Scans both slots. */
nv_slots_err_t nv_slots_init(nv_slots_t *s, const nv_storage_t *st, uint32_t erase_block);
/* Read both headers again and check each image's CRC. */
nv_slots_err_t nv_slots_scan(nv_slots_t *s);
/* The slot to boot: the newest valid bootable (activated) slot, skipping `exclude`
 * (NV_SLOTS_NONE to skip none; give the slot whose image the gait verifier refused to fall
 * back to the other). NV_SLOTS_NONE if none. A stored slot (committed, never activated) is
 * never picked. */
uint8_t nv_slots_pick(const nv_slots_t *s, uint8_t exclude);
/* The boot slot: nv_slots_pick(s, NV_SLOTS_NONE). */
uint8_t nv_slots_boot(const nv_slots_t *s);
/* The slot an upload writes: neither the boot slot nor `running` (the slot the running gait
 * was loaded from, NV_SLOTS_NONE if none); of two such slots an invalid one, else the older.
 * NV_SLOTS_NONE if both are taken. */
uint8_t nv_slots_upload_target(const nv_slots_t *s, uint8_t running);
/* Largest image a slot holds. */
uint32_t nv_slots_capacity(const nv_slots_t *s);

/* Upload: begin (invalidates the target slot, nv_slots_upload_target(s, running);
 * NV_SLOTS_ERR_IN_USE if there is none), write chunks in order, commit (verify, seal as a
 * stored slot: the boot slot does not change; nv_slots_activate makes it bootable). */
nv_slots_err_t nv_slots_begin(nv_slots_t *s, uint32_t len, uint32_t crc, uint8_t running,
                              uint8_t *slot);
nv_slots_err_t nv_slots_write(nv_slots_t *s, uint32_t offset, const uint8_t *data, size_t n);
nv_slots_err_t nv_slots_commit(nv_slots_t *s, uint8_t *slot, uint32_t *seq);
void nv_slots_abort(nv_slots_t *s);

/* Read image bytes of a valid slot. */
nv_slots_err_t nv_slots_read(const nv_slots_t *s, uint8_t slot, uint32_t offset, uint8_t *buf,
                             size_t n);
/* Read bytes of the upload in progress (the slot being written, up to the bytes written so
 * far), so the gait verifier can check an image before nv_slots_commit seals it. */
nv_slots_err_t nv_slots_read_pending(const nv_slots_t *s, uint32_t offset, uint8_t *buf, size_t n);
/* Make a valid slot the boot slot: if it is not the boot slot, rewrite its header as bootable
 * with sequence = newest + 1 (a cut during that write leaves the boot slot as it was). The boot
 * slot is already the boot slot: activating it again writes nothing and succeeds, even with
 * an upload begun and never committed (a cable pulled mid-upload). Activating the other slot
 * is refused (NV_SLOTS_ERR_STATE) only while an upload is in progress. Nothing here can tell
 * a slot that is valid in storage from a gait that nv_gait_load accepts, so a caller that must
 * check the gait (the link server, with the app's activate_check) verifies the slot first and
 * calls this only once the gait passed: verify, then take. */
nv_slots_err_t nv_slots_activate(nv_slots_t *s, uint8_t slot);

const char *nv_slots_strerror(nv_slots_err_t err);

#endif /* NV_SLOTS_H */
