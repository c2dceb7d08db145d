/* fuzz_dxl.c - libFuzzer target for the DYNAMIXEL status parser, Protocol 1.0 and 2.0
 * (nv_dxl_rx_feed, nv_dxl_status_parse, nv_dxl2_fast_reply_split; docs/fuzzing.md).
 *
 * Input: byte 0 picks the protocol (bit 0 set: 1.0, else 2.0) and, in its upper bits, how many
 * servos a Fast Sync Read reply is split for; the rest are the bus bytes. After every byte the
 * parser stays inside its buffer; every frame's parameters lie inside it; a status it decodes
 * has its data inside the frame; a 2.0 status rebuilt with nv_dxl2_status decodes to the same
 * ID, error and data (the stuffing round trip). */
#include <stdlib.h>
#include <string.h>

#include "nv_dxl.h"

static nv_dxl_rx_t rx, rx2;
static uint8_t pkt[NV_DXL_RX_CAP * 2], data_copy[NV_DXL_RX_CAP];

static void roundtrip(nv_dxl_proto_t proto, const nv_dxl_status_t *st)
{
    memcpy(data_copy, st->data, st->n_data);
    size_t m = proto == NV_DXL_PROTO_2
                   ? nv_dxl2_status(pkt, sizeof pkt, st->id, st->error, data_copy, st->n_data)
                   : nv_dxl1_status(pkt, sizeof pkt, st->id, st->error, data_copy, st->n_data);
    if (m == 0) return;   /* an ID or a length the builder does not make */
    nv_dxl_rx_init(&rx2, proto);
    int got = 0;
    for (size_t i = 0; i < m; i++) {
        if (nv_dxl_rx_feed(&rx2, pkt[i]) != NV_DXL_RX_FRAME) continue;
        nv_dxl_status_t back;
        if (!nv_dxl_status_parse(&rx2.frame, &back)) abort();
        if (back.id != st->id || back.error != st->error || back.n_data != st->n_data ||
            memcmp(back.data, data_copy, st->n_data) != 0)
            abort();
        got++;
    }
    if (m <= NV_DXL_RX_CAP && got != 1) abort();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1) return 0;
    const nv_dxl_proto_t proto = (data[0] & 1u) ? NV_DXL_PROTO_1 : NV_DXL_PROTO_2;
    const size_t n_ids = 1u + ((data[0] >> 1) & 15u);
    nv_dxl_rx_init(&rx, proto);
    for (size_t i = 1; i < size; i++) {
        nv_dxl_rx_result_t r = nv_dxl_rx_feed(&rx, data[i]);
        if (rx.n > NV_DXL_RX_CAP) abort();
        if (r != NV_DXL_RX_FRAME) continue;
        const nv_dxl_frame_t *f = &rx.frame;
        if (f->params < rx.buf || f->params + f->n_params > rx.buf + NV_DXL_RX_CAP) abort();
        nv_dxl_status_t st;
        if (nv_dxl_status_parse(f, &st)) {
            if (st.n_data && (st.data < rx.buf || st.data + st.n_data > rx.buf + NV_DXL_RX_CAP))
                abort();
            roundtrip(proto, &st);
        }
        if (proto == NV_DXL_PROTO_2) {
            uint8_t ids[16];
            nv_dxl_status_t out[16];
            for (size_t k = 0; k < n_ids; k++) ids[k] = (uint8_t)(k + 1u);
            uint16_t len = n_ids ? (uint16_t)(f->n_params / n_ids) : 0;
            len = len > 4u ? (uint16_t)(len - 4u) : 0u;
            if (nv_dxl2_fast_reply_split(f, ids, n_ids, len, out))
                for (size_t k = 0; k < n_ids; k++)
                    if (out[k].id != ids[k] || out[k].n_data != len ||
                        (len && (out[k].data < rx.buf || out[k].data + len > rx.buf + NV_DXL_RX_CAP)))
                        abort();
        }
    }
    return 0;
}
