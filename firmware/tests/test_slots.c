/* test_slots.c - A/B gait slots, and the power-cut proof: for every byte k of an upload (and
 * of an activation), cut the power at byte k (byte k itself is torn: it holds garbage), boot
 * again, and check that the previous gait boots; that an upload (UPLOAD_COMMIT) never changes
 * the boot gait, even once complete; that an activation does once complete; and that uploads
 * while a gait runs never write the running gait's slot (docs/storage.md). */
#include <string.h>

#include "nv_crc.h"
#include "nv_slots.h"
#include "nv_test.h"

#define MEM_BYTES 2048u

typedef struct fake_storage {
    uint8_t mem[MEM_BYTES];
    long budget;          /* bytes that still land before the cut; < 0 = no cut */
    bool dead;            /* power is off: every access fails */
    uint32_t written;     /* bytes written since the counter was reset */
} fake_storage_t;

static bool fs_read(void *ctx, uint32_t off, uint8_t *buf, size_t len)
{
    fake_storage_t *fs = ctx;
    if (fs->dead || off > MEM_BYTES || len > MEM_BYTES - off) return false;
    memcpy(buf, fs->mem + off, len);
    return true;
}

static bool fs_write(void *ctx, uint32_t off, const uint8_t *data, size_t len)
{
    fake_storage_t *fs = ctx;
    if (fs->dead || off > MEM_BYTES || len > MEM_BYTES - off) return false;
    for (size_t i = 0; i < len; i++) {
        if (fs->budget == 0) {
            fs->mem[off + i] = (uint8_t)~data[i];   /* torn: never the intended value */
            fs->dead = true;
            return false;
        }
        if (fs->budget > 0) fs->budget--;
        fs->mem[off + i] = data[i];
        fs->written++;
    }
    return true;
}

static fake_storage_t fs;
static nv_storage_t storage = {.ctx = &fs, .size = MEM_BYTES, .read = fs_read, .write = fs_write};

static void fill(uint8_t *p, size_t n, uint32_t seed)
{
    for (size_t i = 0; i < n; i++) {
        seed = seed * 1103515245u + 12345u;
        p[i] = (uint8_t)(seed >> 16);
    }
}

/* Upload in 37-byte chunks, as the link would, while the gait of slot `running` runs
 * (NV_SLOTS_NONE: none); stops at the first failure. The slot written goes to *slot. */
static nv_slots_err_t upload_running(nv_slots_t *s, const uint8_t *img, uint32_t len,
                                     uint8_t running, uint8_t *slot)
{
    uint8_t k = NV_SLOTS_NONE;
    nv_slots_err_t e = nv_slots_begin(s, len, nv_crc32(0, img, len), running, &k);
    for (uint32_t off = 0; e == NV_SLOTS_OK && off < len; off += 37u) {
        uint32_t m = len - off < 37u ? len - off : 37u;
        e = nv_slots_write(s, off, img + off, m);
    }
    if (e == NV_SLOTS_OK) e = nv_slots_commit(s, NULL, NULL);
    if (slot) *slot = k;
    return e;
}

static nv_slots_err_t upload(nv_slots_t *s, const uint8_t *img, uint32_t len)
{
    return upload_running(s, img, len, NV_SLOTS_NONE, NULL);
}

/* What `nervo upload` does on an idle robot: upload, then ACTIVATE the slot written. */
static nv_slots_err_t install(nv_slots_t *s, const uint8_t *img, uint32_t len)
{
    uint8_t k;
    nv_slots_err_t e = upload_running(s, img, len, NV_SLOTS_NONE, &k);
    return e == NV_SLOTS_OK ? nv_slots_activate(s, k) : e;
}

/* Boot on the current storage and return the chosen slot's image length (0 if none), its
 * bytes in out. */
static uint32_t boot(uint8_t *out, uint32_t *seq)
{
    nv_slots_t s;
    fs.dead = false;
    fs.budget = -1;
    if (nv_slots_init(&s, &storage, 1) != NV_SLOTS_OK) return 0;
    uint8_t k = nv_slots_pick(&s, NV_SLOTS_NONE);
    if (k == NV_SLOTS_NONE) return 0;
    if (nv_slots_read(&s, k, 0, out, s.hdr[k].len) != NV_SLOTS_OK) return 0;
    if (seq) *seq = s.hdr[k].seq;
    return s.hdr[k].len;
}

static uint8_t img1[300], img2[277], img3[311], got[1024];

static void test_basics(void)
{
    nv_slots_t s;
    memset(fs.mem, 0xFF, sizeof fs.mem);   /* erased flash */
    fs.budget = -1;
    fs.dead = false;
    NV_CHECK_EQ_INT(nv_slots_init(&s, &storage, 1), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(nv_slots_pick(&s, NV_SLOTS_NONE), NV_SLOTS_NONE);
    NV_CHECK_EQ_INT(nv_slots_capacity(&s), MEM_BYTES / 2 - 32);
    NV_CHECK_EQ_INT(boot(got, NULL), 0);

    /* out-of-order use is refused, not obeyed */
    NV_CHECK_EQ_INT(nv_slots_write(&s, 0, img1, 10), NV_SLOTS_ERR_STATE);
    NV_CHECK_EQ_INT(nv_slots_commit(&s, NULL, NULL), NV_SLOTS_ERR_STATE);
    NV_CHECK_EQ_INT(nv_slots_begin(&s, MEM_BYTES, 0, NV_SLOTS_NONE, NULL), NV_SLOTS_ERR_TOO_BIG);
    uint8_t slot = 9;
    NV_CHECK_EQ_INT(nv_slots_begin(&s, sizeof img1, nv_crc32(0, img1, sizeof img1), NV_SLOTS_NONE, &slot),
                    NV_SLOTS_OK);
    NV_CHECK_EQ_INT(slot, 0);
    NV_CHECK_EQ_INT(nv_slots_write(&s, 5, img1, 10), NV_SLOTS_ERR_OFFSET);
    NV_CHECK_EQ_INT(nv_slots_write(&s, 0, img1, 100), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(nv_slots_commit(&s, NULL, NULL), NV_SLOTS_ERR_OFFSET);   /* incomplete */
    NV_CHECK_EQ_INT(nv_slots_write(&s, 100, img1 + 100, 300), NV_SLOTS_ERR_TOO_BIG);
    NV_CHECK_EQ_INT(nv_slots_write(&s, 100, img1 + 100, 200), NV_SLOTS_OK);
    uint32_t seq = 0;
    NV_CHECK_EQ_INT(nv_slots_commit(&s, &slot, &seq), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(slot, 0);
    NV_CHECK_EQ_INT(seq, 1);
    /* committed is stored, not bootable: only ACTIVATE makes a boot gait */
    NV_CHECK(s.hdr[0].valid && !s.hdr[0].bootable);
    NV_CHECK_EQ_INT(boot(got, NULL), 0);
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 0), NV_SLOTS_OK);
    NV_CHECK(s.hdr[0].valid && s.hdr[0].bootable);
    NV_CHECK_EQ_INT(boot(got, &seq), sizeof img1);
    NV_CHECK_EQ_INT(seq, 2);
    NV_CHECK(memcmp(got, img1, sizeof img1) == 0);

    /* a second upload goes to slot 1; once activated it is the boot gait */
    NV_CHECK_EQ_INT(nv_slots_init(&s, &storage, 1), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(upload(&s, img2, sizeof img2), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(nv_slots_pick(&s, NV_SLOTS_NONE), 0);
    NV_CHECK_EQ_INT(boot(got, NULL), sizeof img1);
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 1), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(nv_slots_pick(&s, NV_SLOTS_NONE), 1);
    NV_CHECK_EQ_INT(boot(got, &seq), sizeof img2);
    NV_CHECK_EQ_INT(seq, 4);
    /* the verifier refused slot 1's gait? the other one (bootable once) is still there */
    NV_CHECK_EQ_INT(nv_slots_pick(&s, 1), 0);

    /* an announced CRC that the data does not match is refused at commit */
    uint8_t k;
    NV_CHECK_EQ_INT(nv_slots_begin(&s, sizeof img3, 0x12345678u, NV_SLOTS_NONE, &k), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(k, 0);
    NV_CHECK_EQ_INT(nv_slots_write(&s, 0, img3, sizeof img3), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(nv_slots_commit(&s, NULL, NULL), NV_SLOTS_ERR_VERIFY);
    NV_CHECK_EQ_INT(boot(got, NULL), sizeof img2);

    /* a stored slot is never a fallback: boot falls back only to a slot once activated */
    NV_CHECK_EQ_INT(nv_slots_init(&s, &storage, 1), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(upload(&s, img3, sizeof img3), NV_SLOTS_OK);   /* slot 0, stored */
    NV_CHECK_EQ_INT(nv_slots_pick(&s, 1), NV_SLOTS_NONE);

    /* a bit flipped in storage invalidates the slot; boot falls back */
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 0), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(boot(got, NULL), sizeof img3);
    fs.mem[32 + 100] ^= 0x01;   /* slot 0, image byte 100 */
    NV_CHECK_EQ_INT(boot(got, NULL), sizeof img2);
    NV_CHECK(memcmp(got, img2, sizeof img2) == 0);

    /* geometry: a larger erase block moves the image to its own block */
    NV_CHECK_EQ_INT(nv_slots_init(&s, &storage, 256), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(s.data_off, 256);
    NV_CHECK_EQ_INT(s.slot_bytes, 1024);
    nv_storage_t tiny = storage;
    tiny.size = 60;
    NV_CHECK_EQ_INT(nv_slots_init(&s, &tiny, 1), NV_SLOTS_ERR_GEOMETRY);
    NV_CHECK_EQ_INT(nv_slots_begin(&s, 1, 0, NV_SLOTS_NONE, NULL), NV_SLOTS_ERR_GEOMETRY);
}

/* ACTIVATE of the slot that is already the boot slot. Bug: an upload begun and never
 * committed (the host gave up mid-upload, the cable was pulled) left `writing` set, and
 * nv_slots_activate refused any slot while it was, so re-activating the gait that was running
 * and booting failed with NV_SLOTS_ERR_STATE ("no upload in progress, or no such valid slot",
 * a bare STATE error on the link) until the next UPLOAD_BEGIN or reset. */
static void test_activate_the_boot_slot_again(void)
{
    nv_slots_t s;
    memset(fs.mem, 0xFF, sizeof fs.mem);
    fs.budget = -1;
    fs.dead = false;
    NV_CHECK_EQ_INT(nv_slots_init(&s, &storage, 1), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(install(&s, img1, sizeof img1), NV_SLOTS_OK);     /* slot 0, seq 2 */
    /* activating the boot slot again and again: success, and nothing is written */
    fs.written = 0;
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 0), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 0), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(fs.written, 0);
    NV_CHECK_EQ_INT(s.hdr[0].seq, 2);

    /* an upload to slot 1 stops after one chunk and is never committed */
    uint8_t k = 9;
    NV_CHECK_EQ_INT(nv_slots_begin(&s, sizeof img2, nv_crc32(0, img2, sizeof img2), 0, &k), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(k, 1);
    NV_CHECK_EQ_INT(nv_slots_write(&s, 0, img2, 37), NV_SLOTS_OK);
    fs.written = 0;
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 0), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(fs.written, 0);
    NV_CHECK_EQ_INT(nv_slots_pick(&s, NV_SLOTS_NONE), 0);
    /* the slot being written is not a gait to activate */
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 1), NV_SLOTS_ERR_STATE);
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 2), NV_SLOTS_ERR_STATE);
    /* the upload can still be finished: stored, and the boot gait once activated */
    NV_CHECK_EQ_INT(nv_slots_write(&s, 37, img2 + 37, sizeof img2 - 37), NV_SLOTS_OK);
    uint32_t seq = 0;
    NV_CHECK_EQ_INT(nv_slots_commit(&s, &k, &seq), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(k, 1);
    NV_CHECK_EQ_INT(seq, 3);
    NV_CHECK_EQ_INT(boot(got, NULL), sizeof img1);
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 1), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(boot(got, NULL), sizeof img2);

    /* activate back (a rollback), then the same slot again */
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 0), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(s.hdr[0].seq, 5);
    fs.written = 0;
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 0), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(fs.written, 0);
    NV_CHECK_EQ_INT(boot(got, &seq), sizeof img1);
    NV_CHECK_EQ_INT(seq, 5);
    /* and after a reboot on that storage, too */
    NV_CHECK_EQ_INT(nv_slots_init(&s, &storage, 1), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 0), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(nv_slots_pick(&s, NV_SLOTS_NONE), 0);
}

/* Where uploads go: never the boot slot, never the running gait's slot. The bug: COMMIT made
 * the new image the boot slot although ACTIVATE was refused (robot running), and a second
 * upload during the same run went to "the slot that is not the newest", the very slot the
 * running gait came from; a reset then booted a gait nobody activated. */
static void test_upload_target(void)
{
    nv_slots_t s;
    memset(fs.mem, 0xFF, sizeof fs.mem);
    fs.budget = -1;
    fs.dead = false;
    NV_CHECK_EQ_INT(nv_slots_init(&s, &storage, 1), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(nv_slots_upload_target(&s, NV_SLOTS_NONE), 0);
    NV_CHECK_EQ_INT(install(&s, img1, sizeof img1), NV_SLOTS_OK);   /* slot 0 boots and runs */
    uint8_t k;
    NV_CHECK_EQ_INT(upload_running(&s, img2, sizeof img2, 0, &k), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(k, 1);
    NV_CHECK_EQ_INT(nv_slots_boot(&s), 0);                         /* COMMIT changed nothing */
    NV_CHECK_EQ_INT(upload_running(&s, img3, sizeof img3, 0, &k), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(k, 1);                                         /* slot 1 again, not 0 */
    NV_CHECK_EQ_INT(boot(got, NULL), sizeof img1);
    NV_CHECK(memcmp(got, img1, sizeof img1) == 0);
    /* running gait in one slot, boot gait in the other (the boot slot's gait failed to load
     * and boot fell back): there is no slot to write, and nothing is written */
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 1), NV_SLOTS_OK);        /* boot: 1 */
    fs.written = 0;
    NV_CHECK_EQ_INT(nv_slots_upload_target(&s, 0), NV_SLOTS_NONE);
    NV_CHECK_EQ_INT(nv_slots_begin(&s, sizeof img2, nv_crc32(0, img2, sizeof img2), 0, &k),
                    NV_SLOTS_ERR_IN_USE);
    NV_CHECK_EQ_INT(fs.written, 0);
    NV_CHECK(s.hdr[0].valid && s.hdr[1].valid);
    NV_CHECK(strstr(nv_slots_strerror(NV_SLOTS_ERR_IN_USE), "ACTIVATE") != NULL);
    /* with nothing running, the slot that is not the boot slot */
    NV_CHECK_EQ_INT(nv_slots_upload_target(&s, NV_SLOTS_NONE), 0);
    NV_CHECK_EQ_INT(nv_slots_upload_target(&s, 1), 0);
}

static uint8_t snapshot[MEM_BYTES];

enum { OP_UPLOAD = 0, OP_ACTIVATE = 1 };

static nv_slots_err_t run_op(nv_slots_t *s, int op, uint8_t slot, uint8_t running,
                             const uint8_t *img, uint32_t len)
{
    return op == OP_UPLOAD ? upload_running(s, img, len, running, NULL) : nv_slots_activate(s, slot);
}

/* From the storage in `snapshot`, run op with the power cut at every byte k. After each cut
 * the boot gait must be old_img, and the running gait's slot (running, unless NV_SLOTS_NONE)
 * must hold the bytes it held; once op has written all its bytes, an upload leaves old_img
 * the boot gait (only ACTIVATE changes it) and an activation makes new_img the boot gait. */
static void power_cut_proof(int op, uint8_t act_slot, uint8_t running, const uint8_t *new_img,
                            uint32_t new_len, const uint8_t *old_img, uint32_t old_len)
{
    nv_slots_t s;
    /* how many bytes does the operation write? */
    memcpy(fs.mem, snapshot, MEM_BYTES);
    fs.budget = -1;
    fs.dead = false;
    nv_slots_init(&s, &storage, 1);
    const uint32_t run_lo = running == NV_SLOTS_NONE ? 0 : running * s.slot_bytes;
    const uint32_t run_n = running == NV_SLOTS_NONE ? 0 : s.slot_bytes;
    fs.written = 0;
    NV_CHECK_EQ_INT(run_op(&s, op, act_slot, running, new_img, new_len), NV_SLOTS_OK);
    long total = (long)fs.written;
    NV_CHECK(total > (long)(op == OP_UPLOAD ? new_len : 0));
    int old_boots = 0, end_ok = 0, bad = 0, running_touched = 0;
    for (long k = 0; k <= total; k++) {
        memcpy(fs.mem, snapshot, MEM_BYTES);
        fs.budget = -1;
        fs.dead = false;
        nv_slots_init(&s, &storage, 1);
        fs.budget = k;
        nv_slots_err_t e = run_op(&s, op, act_slot, running, new_img, new_len);
        if (run_n && memcmp(fs.mem + run_lo, snapshot + run_lo, run_n) != 0) running_touched++;
        uint32_t len = boot(got, NULL);
        bool old = len == old_len && memcmp(got, old_img, old_len) == 0;
        if (k < total) {
            if (e == NV_SLOTS_OK) bad++;
            if (old) old_boots++;
            else bad++;
        } else if (op == OP_UPLOAD) {
            /* complete: the boot gait is still the old one, the new image is stored */
            nv_slots_init(&s, &storage, 1);
            uint8_t t = NV_SLOTS_NONE;
            for (uint8_t j = 0; j < NV_SLOTS_N; j++)
                if (s.hdr[j].valid && !s.hdr[j].bootable && s.hdr[j].len == new_len) t = j;
            if (e == NV_SLOTS_OK && old && t != NV_SLOTS_NONE &&
                nv_slots_read(&s, t, 0, got, new_len) == NV_SLOTS_OK && memcmp(got, new_img, new_len) == 0)
                end_ok++;
            else
                bad++;
        } else {
            if (e == NV_SLOTS_OK && len == new_len && memcmp(got, new_img, new_len) == 0) end_ok++;
            else bad++;
        }
    }
    NV_CHECK_EQ_INT(bad, 0);
    NV_CHECK_EQ_INT(running_touched, 0);
    NV_CHECK_EQ_INT(old_boots, total);
    NV_CHECK_EQ_INT(end_ok, 1);
    /* after the last cut the storage still takes a full upload and activation */
    memcpy(fs.mem, snapshot, MEM_BYTES);
    fs.budget = 5;
    nv_slots_init(&s, &storage, 1);
    if (op == OP_UPLOAD) upload_running(&s, new_img, new_len, running, NULL);
    fs.dead = false;
    fs.budget = -1;
    nv_slots_init(&s, &storage, 1);
    uint8_t t;
    NV_CHECK_EQ_INT(upload_running(&s, img3, sizeof img3, running, &t), NV_SLOTS_OK);
    NV_CHECK(t != running);
    NV_CHECK_EQ_INT(nv_slots_activate(&s, t), NV_SLOTS_OK);
    NV_CHECK_EQ_INT(boot(got, NULL), sizeof img3);
}

static void test_power_cut(void)
{
    nv_slots_t s;
    /* one gait stored and activated (slot 0); upload a second (slot 1): the first boots after
     * every cut and after the complete upload (COMMIT does not change the boot slot) */
    memset(fs.mem, 0xFF, sizeof fs.mem);
    fs.budget = -1;
    fs.dead = false;
    nv_slots_init(&s, &storage, 1);
    NV_CHECK_EQ_INT(install(&s, img1, sizeof img1), NV_SLOTS_OK);
    memcpy(snapshot, fs.mem, MEM_BYTES);
    power_cut_proof(OP_UPLOAD, 0, NV_SLOTS_NONE, img2, sizeof img2, img1, sizeof img1);

    /* uploads during a run: slot 0 boots and its gait runs; a first upload (slot 1) is
     * committed but cannot be activated (the robot moves); a second upload during the same
     * run must go to slot 1 again. At every cut of it the running gait's slot is unchanged
     * byte for byte and img1 boots. */
    memcpy(fs.mem, snapshot, MEM_BYTES);
    fs.budget = -1;
    fs.dead = false;
    nv_slots_init(&s, &storage, 1);
    NV_CHECK_EQ_INT(upload_running(&s, img2, sizeof img2, 0, NULL), NV_SLOTS_OK);
    memcpy(snapshot, fs.mem, MEM_BYTES);
    power_cut_proof(OP_UPLOAD, 0, 0, img3, sizeof img3, img1, sizeof img1);

    /* activating the stored slot 1 (img2): img1 boots until its header is complete */
    power_cut_proof(OP_ACTIVATE, 1, NV_SLOTS_NONE, img2, sizeof img2, img1, sizeof img1);

    /* both slots bootable (img1 older in slot 0, img2 newest in slot 1, running): an upload
     * overwrites slot 0, and img2 must survive every cut */
    memcpy(fs.mem, snapshot, MEM_BYTES);
    fs.budget = -1;
    fs.dead = false;
    nv_slots_init(&s, &storage, 1);
    NV_CHECK_EQ_INT(nv_slots_activate(&s, 1), NV_SLOTS_OK);
    memcpy(snapshot, fs.mem, MEM_BYTES);
    power_cut_proof(OP_UPLOAD, 0, 1, img3, sizeof img3, img2, sizeof img2);

    /* rolling back to slot 0 (img1) rewrites its header: img2 boots until that is complete */
    power_cut_proof(OP_ACTIVATE, 0, NV_SLOTS_NONE, img1, sizeof img1, img2, sizeof img2);
}

int main(void)
{
    fill(img1, sizeof img1, 1);
    fill(img2, sizeof img2, 2);
    fill(img3, sizeof img3, 3);
    test_basics();
    test_activate_the_boot_slot_again();
    test_upload_target();
    test_power_cut();
    return nv_test_summary("test_slots");
}
