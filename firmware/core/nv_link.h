/* nv_link.h - the host link: framed, CRC'd, versioned messages over the board's USB serial.
 * docs/host_link.md has every byte; nervo.host.robot.link (host/robot/link.py) is the same codec in Python.
 *
 * A frame, before framing (all integers little-endian):
 *   off size field
 *   0   2    magic 'N' 'L' (0x4E 0x4C)
 *   2   1    protocol version (NV_LINK_VERSION)
 *   3   1    command: a request code, request | 0x80 for its reply, NV_LINK_ERROR for an
 *            error reply, NV_LINK_TELEMETRY_DATA for a streamed record
 *   4   2    sequence number (replies carry the request's)
 *   6   2    payload length n (<= NV_LINK_MAX_PAYLOAD)
 *   8   n    payload
 *   8+n 4    CRC-32 (nv_crc32, zlib.crc32) of bytes 0 .. 8+n-1
 * On the wire the frame is COBS-encoded (no 0x00 inside) and followed by one 0x00.
 * Bytes 0..5 (magic, version, command, sequence) keep their meaning in every protocol version,
 * so each end can always tell the other which version it speaks, in a reply it can match.
 *
 * The decoder takes one byte at a time into a caller-owned nv_link_rx_t and reports a frame or
 * the reason a frame was refused; it never reads or writes outside its buffer.
 */
#ifndef NV_LINK_H
#define NV_LINK_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define NV_LINK_MAGIC0        0x4Eu   /* 'N' */
#define NV_LINK_MAGIC1        0x4Cu   /* 'L' */
#define NV_LINK_VERSION       2u   /* 2: the retry rule with a request CRC, INFO with
                                        the boot slot and each slot's state */
#define NV_LINK_HEADER_BYTES  8u
#define NV_LINK_CRC_BYTES     4u
#define NV_LINK_MAX_PAYLOAD   256u
#define NV_LINK_MAX_FRAME     (NV_LINK_HEADER_BYTES + NV_LINK_MAX_PAYLOAD + NV_LINK_CRC_BYTES)
/* COBS adds one byte per 254 and the delimiter: the most bytes one frame takes on the wire */
#define NV_LINK_MAX_WIRE      (NV_LINK_MAX_FRAME + NV_LINK_MAX_FRAME / 254u + 2u)
/* Image bytes per UPLOAD_CHUNK: the payload minus the 4-byte offset */
#define NV_LINK_MAX_CHUNK     (NV_LINK_MAX_PAYLOAD - 4u)
#define NV_LINK_REPLY         0x80u

enum nv_link_cmd {
    NV_LINK_INFO           = 0x01,  /* -> firmware, board, body signature, slots, state */
    NV_LINK_UPLOAD_BEGIN   = 0x02,  /* u32 size, u32 crc32 of the image -> u16 max chunk, u8 slot */
    NV_LINK_UPLOAD_CHUNK   = 0x03,  /* u32 offset, data -> ack: u32 next offset */
    NV_LINK_UPLOAD_COMMIT  = 0x04,  /* -> u8 slot, u32 slot sequence (verified, stored; the boot
                                       slot does not change) */
    NV_LINK_ACTIVATE       = 0x05,  /* u8 slot -> u8 slot: make it the boot gait and load it */
    NV_LINK_START          = 0x06,  /* soft start, then run the gait */
    NV_LINK_STOP           = 0x07,  /* stop as the manifest says (hold or torque off) */
    NV_LINK_ESTOP          = 0x08,  /* stop now, torque off */
    NV_LINK_TELEMETRY      = 0x09,  /* u16 period_ms (0 stops) -> the stream starts */
    NV_LINK_SERVO_MAP_GET  = 0x0A,  /* -> servo map */
    NV_LINK_SERVO_MAP_SET  = 0x0B,  /* servo map -> (empty) */
    NV_LINK_STATUS         = 0x0C,  /* -> run state, stop reason, its servo, ticks, stop text */
    NV_LINK_TELEMETRY_DATA = 0x40,  /* firmware -> host, unasked; its own sequence counter */
    NV_LINK_ERROR          = 0xFF,  /* error reply: u8 code, u8 request command, text */
};

/* Error codes, in an error reply and from the decoder. Texts: nv_link_strerror. */
typedef enum nv_link_err {
    NV_LINK_OK = 0,
    NV_LINK_E_TRUNCATED = 1,   /* frame shorter than its header + CRC or than its length says,
                                  or cut inside a COBS block */
    NV_LINK_E_OVERSIZE = 2,    /* more than NV_LINK_MAX_FRAME bytes, or length above the max */
    NV_LINK_E_CRC = 3,         /* CRC-32 mismatch */
    NV_LINK_E_MAGIC = 4,       /* does not start with 'N' 'L' */
    NV_LINK_E_VERSION = 5,     /* another protocol version */
    NV_LINK_E_LENGTH = 6,      /* more bytes than the length field says */
    NV_LINK_E_SEQUENCE = 7,    /* sequence number neither the next one nor a repeat */
    NV_LINK_E_COMMAND = 8,     /* unknown command */
    NV_LINK_E_PAYLOAD = 9,     /* payload of the wrong size or with a bad value */
    NV_LINK_E_STATE = 10,      /* not now: e.g. a chunk without UPLOAD_BEGIN, ACTIVATE while running */
    NV_LINK_E_OFFSET = 11,     /* chunk offset is not the next byte expected */
    NV_LINK_E_IMAGE = 12,      /* the uploaded image failed its CRC or the gait verifier */
    NV_LINK_E_STORAGE = 13,    /* storage write or read failed */
    NV_LINK_E_BUSY = 14,       /* the robot is running: stop it first */
} nv_link_err_t;

const char *nv_link_strerror(nv_link_err_t err);

/* --- encoder --- */

/* Build one frame (header, payload, CRC), COBS-encode it and append the 0x00 delimiter.
 * Returns the bytes written to out, or 0 if n > NV_LINK_MAX_PAYLOAD or cap is too small
 * (NV_LINK_MAX_WIRE is always enough). version is NV_LINK_VERSION except in tests. */
size_t nv_link_encode(uint8_t *out, size_t cap, uint8_t version, uint8_t cmd, uint16_t seq,
                      const uint8_t *payload, size_t n);

/* An error reply: payload = code, the request's command, then text (cut to fit). */
size_t nv_link_encode_error(uint8_t *out, size_t cap, uint16_t seq, uint8_t req_cmd,
                            nv_link_err_t code, const char *text);

/* COBS alone (exposed for tests and the Python binding): encode n bytes into out without
 * the delimiter; returns the length or 0 if cap is too small. */
size_t nv_cobs_encode(uint8_t *out, size_t cap, const uint8_t *in, size_t n);

/* --- decoder --- */

typedef struct nv_link_frame {
    uint8_t version;
    uint8_t cmd;
    uint16_t seq;
    uint16_t n;                /* payload length */
    const uint8_t *payload;    /* points into the decoder; valid until the next feed */
} nv_link_frame_t;

typedef struct nv_link_rx_counters {
    uint32_t frames;           /* good frames */
    uint32_t refused;          /* frames refused, any reason */
} nv_link_rx_counters_t;

typedef struct nv_link_rx {
    uint16_t n;                /* decoded bytes of the current frame */
    uint8_t code;              /* current COBS block code */
    uint8_t left;              /* bytes left in the current COBS block */
    bool overflow;             /* the current frame is too large: discard until 0x00 */
    uint8_t err;               /* nv_link_err_t of the last refusal */
    bool header_known;         /* the last refused frame's version, cmd and seq are readable */
    nv_link_rx_counters_t count;
    nv_link_frame_t frame;     /* the last frame reported, or what was readable of a
                                  refused one (version and seq, for the error reply) */
    uint8_t buf[NV_LINK_MAX_FRAME];
} nv_link_rx_t;

void nv_link_rx_init(nv_link_rx_t *rx);

typedef enum nv_link_rx_result {
    NV_LINK_RX_MORE = 0,       /* nothing yet */
    NV_LINK_RX_FRAME = 1,      /* rx->frame is a good frame */
    NV_LINK_RX_REFUSED = 2,    /* a frame was refused: rx->err says why; if header_known,
                                  rx->frame.version/cmd/seq are the sender's, for the reply */
} nv_link_rx_result_t;

/* Feed one byte. On NV_LINK_RX_REFUSED, nv_link_rx_last_error gives the code. */
nv_link_rx_result_t nv_link_rx_feed(nv_link_rx_t *rx, uint8_t byte);
nv_link_err_t nv_link_rx_last_error(const nv_link_rx_t *rx);
/* After a refusal: true if the header was readable (so an error reply can carry the seq). */
bool nv_link_rx_header_known(const nv_link_rx_t *rx);

/* --- sequence numbers (docs/host_link.md "Sequence numbers") ---
 * A host opens a session with seq 0 (any command). After that each request carries the next
 * number (65535 is followed by 1; 0 always reopens). A retry after a lost reply is the same
 * number with the same request: the same command and payload, compared by the CRC-32 of the
 * command byte and the payload (nv_link_request_crc). The firmware sends its last reply again
 * without acting twice. The same number with another request is refused as reused (an error
 * that says so), never answered with the other request's reply. ESTOP and STOP are acted on
 * and answered whatever their number (nv_link_server.c). */

typedef struct nv_link_session {
    bool open;
    uint16_t last_seq;
    uint32_t last_crc;         /* nv_link_request_crc of the last accepted request */
} nv_link_session_t;

typedef enum nv_link_seq {
    NV_LINK_SEQ_NEW = 0,       /* act on it */
    NV_LINK_SEQ_REPEAT = 1,    /* the same request again: resend the last reply, do not act */
    NV_LINK_SEQ_BAD = 2,       /* refuse with NV_LINK_E_SEQUENCE: out of order, or no session */
    NV_LINK_SEQ_REUSED = 3,    /* the last number with another request: refuse with
                                  NV_LINK_E_SEQUENCE ("reused"), act on nothing */
} nv_link_seq_t;

/* CRC-32 of the command byte followed by the payload: what tells a retry from a new request. */
uint32_t nv_link_request_crc(uint8_t cmd, const uint8_t *payload, size_t n);

void nv_link_session_init(nv_link_session_t *s);
/* What a request with this seq and request CRC is, without changing the session. */
nv_link_seq_t nv_link_session_classify(const nv_link_session_t *s, uint16_t seq, uint32_t crc);
/* Classify, and take the request into the session if it is NEW. */
nv_link_seq_t nv_link_session_check(nv_link_session_t *s, uint16_t seq, uint32_t crc);
/* The sequence number the firmware expects next (for the E_SEQUENCE text). */
uint16_t nv_link_session_expected(const nv_link_session_t *s);

/* Text of an error reply for a frame of another version: names both versions, e.g.
 * "host speaks link protocol 2, this firmware speaks 1: update nervo or the firmware". */
size_t nv_link_version_text(char *out, size_t cap, uint8_t host_version);

/* --- payloads (docs/host_link.md "Commands") --- */

/* A slot's state in INFO (docs/storage.md): empty or invalid; stored (a committed upload no
 * ACTIVATE has made bootable yet: boot never takes it); bootable (activated at some time). */
enum nv_link_slot_state {
    NV_LINK_SLOT_EMPTY = 0,
    NV_LINK_SLOT_STORED = 1,
    NV_LINK_SLOT_BOOTABLE = 2,
};

typedef struct nv_link_slot_info {
    bool valid;
    uint8_t state;             /* enum nv_link_slot_state (valid == state != EMPTY) */
    uint32_t seq;              /* slot sequence number (higher = newer) */
    uint32_t len;              /* image bytes */
    uint32_t crc;              /* the image's own CRC-32 (its last 4 bytes), which names the
                                  gait; not the CRC over the whole image (always 0x2144DF1C) */
} nv_link_slot_info_t;

typedef struct nv_link_info {
    uint8_t fw_major, fw_minor, fw_patch;
    uint8_t run_state;         /* 0 idle, 1 soft start, 2 running, 3 stopped, 4 e-stopped */
    uint8_t stop_reason;       /* why it last stopped (control loop's code), 0 = none */
    uint8_t active_slot;       /* slot the running (loaded) gait came from, 0xFF = none */
    uint8_t boot_slot;         /* slot a reset boots (the newest bootable one), 0xFF = none */
    uint32_t active_crc;       /* the running gait's own CRC-32 (its last 4 bytes), 0 none */
    uint32_t body_name_hash;   /* body signature of the loaded gait (0 if none) */
    uint8_t n_joints, n_terminals;
    nv_link_slot_info_t slot[2];
    char board[17];            /* hal_board_name(), NUL-terminated, at most 16 chars */
} nv_link_info_t;

/* INFO reply payload: 49 + board length bytes (protocol 2). Returns the length (0 if cap is too
 * small). */
size_t nv_link_info_pack(uint8_t *out, size_t cap, const nv_link_info_t *info);
bool nv_link_info_unpack(const uint8_t *p, size_t n, nv_link_info_t *info);

/* Little-endian helpers shared by the payload code. */
static inline void nv_le16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static inline void nv_le32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}
static inline uint16_t nv_rd16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static inline uint32_t nv_rd32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

#endif /* NV_LINK_H */
