/* fuzz_link.c - libFuzzer target for the host-link frame parser (nv_link_rx_feed), the
 * sequence-number session and the INFO payload decoder (docs/fuzzing.md).
 *
 * Input: the bytes as they come down the line. Every byte goes through the decoder; after every
 * byte it must stay inside its buffer. A frame it reports must re-encode (nv_link_encode) to
 * bytes that decode to the same frame, and its payload is also read as an INFO reply
 * (nv_link_info_unpack), which must pack back to the same fields.
 * `make fuzz-ci` runs it briefly from the seeds of fuzz_seeds.c, `make fuzz` for long. */
#include <stdlib.h>
#include <string.h>

#include "nv_link.h"

static nv_link_rx_t rx, rx2;
static nv_link_session_t session;
static uint8_t wire[NV_LINK_MAX_WIRE + 1], payload_copy[NV_LINK_MAX_PAYLOAD];

static void check_frame(const nv_link_frame_t *f)
{
    if (f->n > NV_LINK_MAX_PAYLOAD || f->payload < rx.buf ||
        f->payload + f->n > rx.buf + NV_LINK_MAX_FRAME)
        abort();
    memcpy(payload_copy, f->payload, f->n);
    size_t m = nv_link_encode(wire, sizeof wire, f->version, f->cmd, f->seq, payload_copy, f->n);
    if (m == 0) abort();
    nv_link_rx_init(&rx2);
    int frames = 0;
    for (size_t i = 0; i < m; i++) {
        nv_link_rx_result_t r = nv_link_rx_feed(&rx2, wire[i]);
        if (r == NV_LINK_RX_REFUSED) abort();
        if (r == NV_LINK_RX_FRAME) {
            frames++;
            if (i != m - 1 || rx2.frame.cmd != f->cmd || rx2.frame.seq != f->seq ||
                rx2.frame.n != f->n || memcmp(rx2.frame.payload, payload_copy, f->n) != 0)
                abort();
        }
    }
    if (frames != 1) abort();
    (void)nv_link_session_check(&session, f->seq, nv_link_request_crc(f->cmd, payload_copy, f->n));
    nv_link_info_t info, back;
    if (nv_link_info_unpack(payload_copy, f->n, &info)) {
        uint8_t p[NV_LINK_MAX_PAYLOAD];
        size_t k = nv_link_info_pack(p, sizeof p, &info);
        if (k == 0 || !nv_link_info_unpack(p, k, &back)) abort();
        if (memcmp(back.board, info.board, sizeof info.board) != 0 || back.n_joints != info.n_joints ||
            back.slot[1].crc != info.slot[1].crc || back.active_slot != info.active_slot)
            abort();
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    nv_link_rx_init(&rx);
    nv_link_session_init(&session);
    for (size_t i = 0; i < size; i++) {
        nv_link_rx_result_t r = nv_link_rx_feed(&rx, data[i]);
        if (rx.n > NV_LINK_MAX_FRAME) abort();
        if (r == NV_LINK_RX_REFUSED) {
            nv_link_err_t e = nv_link_rx_last_error(&rx);
            if (e == NV_LINK_OK || strlen(nv_link_strerror(e)) == 0) abort();
            if (e == NV_LINK_E_VERSION) {
                char t[96];
                if (nv_link_version_text(t, sizeof t, rx.frame.version) == 0) abort();
            }
        } else if (r == NV_LINK_RX_FRAME) {
            check_frame(&rx.frame);
        }
    }
    return 0;
}
