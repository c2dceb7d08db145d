/* nv_dxl.h - DYNAMIXEL bus master: Protocol 2.0 and 1.0 packets, a byte-at-a-time parser,
 * status and Fast Sync Read reply parsing, timeouts from the baud rate, per-servo counters,
 * and the transactions (ping, read, write, sync write, sync read, fast sync read, reboot,
 * scan) over a small port struct. docs/dynamixel.md says what is implemented and why.
 *
 * Packet formats (ROBOTIS e-manual, "Protocol 2.0" and "Protocol 1.0"):
 *   2.0 instruction: FF FF FD 00 ID LEN_L LEN_H INST PARAM... CRC_L CRC_H
 *   2.0 status:      FF FF FD 00 ID LEN_L LEN_H 55 ERR PARAM... CRC_L CRC_H
 *       LEN = bytes after LEN (instruction, stuffed parameters, CRC). CRC-16/BUYPASS
 *       (nv_crc16_dxl) over every byte from the first FF to the last parameter, after stuffing.
 *       Stuffing: in instruction + parameters, every FF FF FD is followed by an extra FD.
 *   1.0 instruction: FF FF ID LEN INST PARAM... CHK
 *   1.0 status:      FF FF ID LEN ERR PARAM... CHK
 *       LEN = parameters + 2; CHK = ~(ID + LEN + INST/ERR + parameters) & 0xFF; no stuffing.
 *
 * Nothing here keeps state outside the structs the caller passes: no function-static data,
 * so two buses (or a test's fake servo and the master) can run side by side.
 * Bad bytes from the bus are input, not bugs: they are counted and skipped, never trusted.
 */
#ifndef NV_DXL_H
#define NV_DXL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define NV_DXL_BROADCAST_ID  0xFEu
#define NV_DXL2_MAX_ID       252u   /* 2.0: IDs 0..252; 253 (0xFD) and 255 are reserved */
#define NV_DXL1_MAX_ID       253u   /* 1.0: IDs 0..253 */

typedef enum nv_dxl_proto {
    NV_DXL_PROTO_1 = 1,
    NV_DXL_PROTO_2 = 2,
} nv_dxl_proto_t;

/* Instruction codes (e-manual, Protocol 2.0 "Instruction"; 1.0 uses the same values for the
 * ones it has: PING, READ, WRITE, REG_WRITE, ACTION, FACTORY_RESET, REBOOT, SYNC_WRITE). */
enum nv_dxl_inst {
    NV_DXL_INST_PING           = 0x01,
    NV_DXL_INST_READ           = 0x02,
    NV_DXL_INST_WRITE          = 0x03,
    NV_DXL_INST_REG_WRITE      = 0x04,
    NV_DXL_INST_ACTION         = 0x05,
    NV_DXL_INST_FACTORY_RESET  = 0x06,
    NV_DXL_INST_REBOOT         = 0x08,
    NV_DXL_INST_STATUS         = 0x55,
    NV_DXL_INST_SYNC_READ      = 0x82,
    NV_DXL_INST_SYNC_WRITE     = 0x83,
    NV_DXL_INST_FAST_SYNC_READ = 0x8A,
};

/* Protocol 2.0 status error byte: bit 7 is the Alert bit (the servo has a hardware error; read
 * Hardware Error Status, address 70 on X series), bits 0..6 a number for this instruction. */
#define NV_DXL2_ERR_ALERT        0x80u
#define NV_DXL2_ERR_RESULT_FAIL  1u
#define NV_DXL2_ERR_INSTRUCTION  2u
#define NV_DXL2_ERR_CRC          3u
#define NV_DXL2_ERR_DATA_RANGE   4u
#define NV_DXL2_ERR_DATA_LENGTH  5u
#define NV_DXL2_ERR_DATA_LIMIT   6u
#define NV_DXL2_ERR_ACCESS       7u

/* Protocol 1.0 status error bits (e-manual, Protocol 1.0 "Status Packet"). Voltage,
 * overheating and overload are hardware faults; the others refuse the instruction. */
#define NV_DXL1_ERR_VOLTAGE      0x01u
#define NV_DXL1_ERR_ANGLE        0x02u
#define NV_DXL1_ERR_OVERHEAT     0x04u
#define NV_DXL1_ERR_RANGE        0x08u
#define NV_DXL1_ERR_CHECKSUM     0x10u
#define NV_DXL1_ERR_OVERLOAD     0x20u
#define NV_DXL1_ERR_INSTRUCTION  0x40u
#define NV_DXL1_ERR_HARDWARE     (NV_DXL1_ERR_VOLTAGE | NV_DXL1_ERR_OVERHEAT | NV_DXL1_ERR_OVERLOAD)

/* ---------------------------------------------------------------------------------------
 * Builders. Each writes one whole packet to out and returns its length in bytes, or 0 if cap
 * is too small or an argument is out of range (an ID above the protocol's maximum that is not
 * the broadcast ID, a length that does not fit the LEN field). They never write past cap.
 * --------------------------------------------------------------------------------------- */

/* Any 2.0 packet: header, stuffing, LEN, CRC. Also builds status packets (inst 0x55, params
 * starting with the error byte), which the simulated bus and the tests use. */
size_t nv_dxl2_build(uint8_t *out, size_t cap, uint8_t id, uint8_t inst,
                     const uint8_t *params, size_t n_params);
size_t nv_dxl2_ping(uint8_t *out, size_t cap, uint8_t id);
size_t nv_dxl2_read(uint8_t *out, size_t cap, uint8_t id, uint16_t addr, uint16_t len);
size_t nv_dxl2_write(uint8_t *out, size_t cap, uint8_t id, uint16_t addr,
                     const uint8_t *data, uint16_t len);
size_t nv_dxl2_reboot(uint8_t *out, size_t cap, uint8_t id);
/* Sync Read (0x82) or, with fast, Fast Sync Read (0x8A): same request, different reply. */
size_t nv_dxl2_sync_read(uint8_t *out, size_t cap, uint16_t addr, uint16_t len,
                         const uint8_t *ids, size_t n_ids, bool fast);
/* data holds n_ids * len bytes, servo k's at data + k * len. */
size_t nv_dxl2_sync_write(uint8_t *out, size_t cap, uint16_t addr, uint16_t len,
                          const uint8_t *ids, size_t n_ids, const uint8_t *data);
/* A 2.0 status packet: error byte then params (stuffed like any packet). */
size_t nv_dxl2_status(uint8_t *out, size_t cap, uint8_t id, uint8_t error,
                      const uint8_t *params, size_t n_params);
/* The reply to a Fast Sync Read, as the chained servos put it on the wire (never stuffed):
 *   FF FF FD 00 FE LEN_L LEN_H 55 { ERR_k ID_k DATA_k[len] CRC_k(2) } for k = 0..n-1
 * The last CRC is the packet's CRC (all the master checks); this builder writes the CRC of
 * the packet so far into each earlier CRC_k. errors and data give each servo's error byte and
 * len data bytes. */
size_t nv_dxl2_fast_reply(uint8_t *out, size_t cap, const uint8_t *ids, const uint8_t *errors,
                          size_t n_ids, const uint8_t *data, uint16_t len);

size_t nv_dxl1_build(uint8_t *out, size_t cap, uint8_t id, uint8_t inst,
                     const uint8_t *params, size_t n_params);
size_t nv_dxl1_ping(uint8_t *out, size_t cap, uint8_t id);
size_t nv_dxl1_read(uint8_t *out, size_t cap, uint8_t id, uint8_t addr, uint8_t len);
size_t nv_dxl1_write(uint8_t *out, size_t cap, uint8_t id, uint8_t addr,
                     const uint8_t *data, uint8_t len);
size_t nv_dxl1_sync_write(uint8_t *out, size_t cap, uint8_t addr, uint8_t len,
                          const uint8_t *ids, size_t n_ids, const uint8_t *data);
/* A 1.0 status packet: FF FF ID LEN ERR params CHK. */
size_t nv_dxl1_status(uint8_t *out, size_t cap, uint8_t id, uint8_t error,
                      const uint8_t *params, size_t n_params);

/* ---------------------------------------------------------------------------------------
 * Parser: one byte at a time into a caller-owned nv_dxl_rx_t.
 *
 * It hunts for a header, reads LEN, waits for the whole packet, checks the CRC (2.0) or the
 * checksum (1.0), removes the stuffing (2.0, except a Fast Sync Read reply: ID 0xFE with
 * instruction 0x55, which is never stuffed), and reports NV_DXL_RX_FRAME. A packet with a bad
 * CRC, a LEN too small or too large for the buffer, or a reserved ID is counted and the parser
 * resynchronises on the next header inside the bytes it already holds, so a truncated packet
 * followed by a good one loses only the truncated one. It never reads or writes outside buf.
 * --------------------------------------------------------------------------------------- */

#ifndef NV_DXL_RX_CAP
/* Largest packet the parser accepts, raw. 256 holds a Fast Sync Read reply of 16 servos x 10
 * bytes (8 + 16 * 14 = 232). */
#define NV_DXL_RX_CAP 256u
#endif

typedef struct nv_dxl_frame {
    uint8_t proto;           /* NV_DXL_PROTO_1 or _2 */
    uint8_t id;
    uint8_t inst;            /* 2.0: the instruction (0x55 for a status). 1.0: the byte after
                                LEN, which is the instruction or, in a status, the error byte */
    const uint8_t *params;   /* n_params bytes after inst, unstuffed; points into the parser's
                                buffer and stays valid until the next nv_dxl_rx_feed */
    uint16_t n_params;
} nv_dxl_frame_t;

typedef struct nv_dxl_rx_counters {
    uint32_t frames;         /* good packets */
    uint32_t bad_crc;        /* CRC (2.0) or checksum (1.0) mismatches */
    uint32_t bad_len;        /* LEN below the minimum or above NV_DXL_RX_CAP */
    uint32_t bad_id;         /* a reserved ID in a header */
    uint32_t junk_bytes;     /* bytes discarded while hunting for a header */
} nv_dxl_rx_counters_t;

typedef struct nv_dxl_rx {
    uint8_t proto;
    uint16_t n;              /* bytes held in buf */
    uint16_t done;           /* length of the packet reported last, dropped at the next feed */
    nv_dxl_rx_counters_t count;
    nv_dxl_frame_t frame;    /* the last packet reported */
    uint8_t buf[NV_DXL_RX_CAP];
} nv_dxl_rx_t;

typedef enum nv_dxl_rx_result {
    NV_DXL_RX_MORE = 0,      /* no complete packet yet */
    NV_DXL_RX_FRAME = 1,     /* rx->frame holds a good packet */
} nv_dxl_rx_result_t;

void nv_dxl_rx_init(nv_dxl_rx_t *rx, nv_dxl_proto_t proto);
/* Drop held bytes (at the start of a transaction); keeps the counters. */
void nv_dxl_rx_clear(nv_dxl_rx_t *rx);
nv_dxl_rx_result_t nv_dxl_rx_feed(nv_dxl_rx_t *rx, uint8_t byte);

/* A status packet, decoded. */
typedef struct nv_dxl_status {
    uint8_t id;
    uint8_t error;           /* the raw error byte */
    bool alert;              /* hardware error: 2.0 Alert bit, 1.0 voltage/overheat/overload */
    uint8_t err_num;         /* 2.0: error & 0x7F (0 = none, NV_DXL2_ERR_*). 1.0: the bits
                                that refused the instruction (angle, range, checksum, inst) */
    const uint8_t *data;
    uint16_t n_data;
} nv_dxl_status_t;

/* Decode a status frame. False if it is not one: a 2.0 frame whose instruction is not 0x55 or
 * without an error byte (1.0 frames always have one). */
bool nv_dxl_status_parse(const nv_dxl_frame_t *f, nv_dxl_status_t *st);

/* Split a Fast Sync Read reply into one status per servo. ids are the IDs in request order,
 * len the data bytes asked for each; out gets n_ids statuses (data pointing into the frame).
 * Returns false if the frame is not such a reply, its length is not n_ids * (len + 4) after the
 * instruction, or a segment's ID is not the one requested at that place. Only the packet's
 * CRC (the last segment's, checked by the parser) is relied on. */
bool nv_dxl2_fast_reply_split(const nv_dxl_frame_t *f, const uint8_t *ids, size_t n_ids,
                              uint16_t len, nv_dxl_status_t *out);

/* ---------------------------------------------------------------------------------------
 * Timing. A byte on the wire is 10 bits (start, 8 data, stop).
 * --------------------------------------------------------------------------------------- */

typedef struct nv_dxl_timing {
    uint32_t baud;               /* bits per second, > 0 */
    uint32_t return_delay_us;    /* the servos' Return Delay Time: register value x 2 us
                                    (default 250 -> 500 us; 0 on a tuned bus) */
    uint32_t margin_us;          /* slack for the servo's processing and the UART/USB latency
                                    of the board (an FTDI adapter at latency 1 needs ~1000) */
} nv_dxl_timing_t;

/* Time to send n bytes at baud, rounded up: ceil(n * 10 * 1e6 / baud) microseconds. */
uint32_t nv_dxl_bytes_us(uint32_t baud, uint32_t n_bytes);

/* How long to wait, after our request's last byte, for n_replies status packets that total
 * reply_bytes bytes: n_replies * return_delay_us + nv_dxl_bytes_us(reply_bytes) + margin_us.
 * (Each servo of a Sync Read waits its return delay after the one before it.) Saturates at
 * 2^31 - 1 so a deadline compares wrap-safe. */
uint32_t nv_dxl_timeout_us(const nv_dxl_timing_t *t, uint32_t reply_bytes, uint32_t n_replies);

/* How long a whole transaction may take, counted from the instant its request's first byte
 * starts on the wire: nv_dxl_bytes_us(request_bytes) + nv_dxl_timeout_us(reply_bytes,
 * n_replies). Every transaction below waits this long. The request's own time matters at a low
 * baud: a 15-byte Fast Sync Read probe takes 2.6 ms to send at 57600 bit/s, more than the slack
 * of a typical margin (docs/dynamixel.md "Timeouts"). */
uint32_t nv_dxl_txn_timeout_us(const nv_dxl_timing_t *t, uint32_t request_bytes,
                               uint32_t reply_bytes, uint32_t n_replies);

/* ---------------------------------------------------------------------------------------
 * Transactions over a port. The port is three callbacks so the same code runs over hal.h on
 * a board and over a fake bus in a host test; a board fills it with hal_bus_write,
 * hal_bus_read and hal_time_us (firmware/hal/<port>).
 * --------------------------------------------------------------------------------------- */

typedef struct nv_dxl_port {
    void *ctx;
    /* Send all bytes; returns when the last one has left (hal_bus_write). */
    void (*write)(void *ctx, const uint8_t *data, size_t len);
    /* Non-blocking: copy up to cap received bytes, return how many (hal_bus_read). */
    size_t (*read)(void *ctx, uint8_t *buf, size_t cap);
    /* Monotonic microseconds, wrapping (hal_time_us). */
    uint32_t (*time_us)(void *ctx);
} nv_dxl_port_t;

#ifndef NV_DXL_MAX_SERVOS
#define NV_DXL_MAX_SERVOS 32u
#endif
#define NV_DXL_TX_CAP 512u

/* Per-servo counters, for telemetry and for the control loop's "bus stops answering" rule. */
typedef struct nv_dxl_servo_counters {
    uint8_t id;
    bool no_fast;            /* this servo does not answer Fast Sync Read: use Sync Read */
    uint8_t last_error;      /* last status error byte */
    uint32_t replies;        /* good status packets */
    uint32_t timeouts;       /* no (complete) reply in time */
    uint32_t corrupt;        /* a reply that failed its CRC or had the wrong shape */
    uint32_t status_errors;  /* replies with a non-zero err_num */
    uint32_t alerts;         /* replies with the hardware-error bit */
    uint32_t consecutive_fail; /* timeouts + corrupt since the last good reply */
} nv_dxl_servo_counters_t;

typedef enum nv_dxl_result {
    NV_DXL_OK = 0,
    NV_DXL_TIMEOUT,          /* no reply (or not all of it) before the timeout */
    NV_DXL_CORRUPT,          /* a reply arrived but failed the CRC, or had the wrong shape */
    NV_DXL_STATUS_ERROR,     /* the servo answered with err_num != 0 (data not valid) */
    NV_DXL_BAD_ARG,          /* a bug in the caller: packet too large, bad ID, too many servos */
} nv_dxl_result_t;

typedef struct nv_dxl_bus {
    nv_dxl_port_t port;
    nv_dxl_timing_t timing;
    uint8_t proto;
    uint8_t n_servos;
    /* When the last byte we wrote leaves the wire, by port.time_us, as computed from the baud
     * at each write; tx_queued says the value is set. A port whose write returns before the
     * bytes are out (a pty or socket on the posix port, a UART with a FIFO or DMA) would
     * otherwise start a reply's timeout while earlier packets, such as the Sync Writes of the
     * goals and of Torque Enable, are still going out ahead of the request. */
    bool tx_queued;
    uint32_t tx_end_us;
    nv_dxl_servo_counters_t servo[NV_DXL_MAX_SERVOS];
    nv_dxl_rx_t rx;
    uint8_t tx[NV_DXL_TX_CAP];
} nv_dxl_bus_t;

void nv_dxl_bus_init(nv_dxl_bus_t *bus, nv_dxl_proto_t proto, const nv_dxl_port_t *port,
                     const nv_dxl_timing_t *timing);
/* The counters of servo id, added on first use; NULL if NV_DXL_MAX_SERVOS are in use. */
nv_dxl_servo_counters_t *nv_dxl_servo(nv_dxl_bus_t *bus, uint8_t id);

/* Ping: model number and firmware version (2.0; 1.0 servos report neither: both 0). */
nv_dxl_result_t nv_dxl_ping(nv_dxl_bus_t *bus, uint8_t id, uint16_t *model, uint8_t *fw);
nv_dxl_result_t nv_dxl_read(nv_dxl_bus_t *bus, uint8_t id, uint16_t addr, uint16_t len,
                            uint8_t *out);
/* Write and wait for the status (none for the broadcast ID). */
nv_dxl_result_t nv_dxl_write(nv_dxl_bus_t *bus, uint8_t id, uint16_t addr, const uint8_t *data,
                             uint16_t len);
/* No servo answers a sync write; returns once it is sent. */
nv_dxl_result_t nv_dxl_sync_write(nv_dxl_bus_t *bus, uint16_t addr, uint16_t len,
                                  const uint8_t *ids, size_t n_ids, const uint8_t *data);
/* Sync Read (2.0): out gets n_ids * len bytes; res[k] is servo k's result. Returns NV_DXL_OK
 * if every servo answered well, else the first bad result. */
nv_dxl_result_t nv_dxl_sync_read(nv_dxl_bus_t *bus, uint16_t addr, uint16_t len,
                                 const uint8_t *ids, size_t n_ids, uint8_t *out,
                                 nv_dxl_result_t *res);
/* Fast Sync Read for the servos not marked no_fast, then Sync Read for the rest; if the fast
 * reply fails as a whole, those servos are read again by Sync Read in the same call (one fast
 * failure costs a Sync Read, not a lost tick). Same outputs as nv_dxl_sync_read. */
nv_dxl_result_t nv_dxl_fast_sync_read(nv_dxl_bus_t *bus, uint16_t addr, uint16_t len,
                                      const uint8_t *ids, size_t n_ids, uint8_t *out,
                                      nv_dxl_result_t *res);
/* Ask one servo for a Fast Sync Read of addr/len and mark it no_fast if it does not answer
 * one properly. Returns true if it supports it. */
bool nv_dxl_probe_fast(nv_dxl_bus_t *bus, uint8_t id, uint16_t addr, uint16_t len);
nv_dxl_result_t nv_dxl_reboot(nv_dxl_bus_t *bus, uint8_t id);
/* Broadcast ping (2.0): every servo answers in turn. Writes up to cap IDs found, in reply
 * order, and returns how many. Waits long enough for IDs 0..252 to answer. */
size_t nv_dxl_scan(nv_dxl_bus_t *bus, uint8_t *ids, size_t cap);

const char *nv_dxl_strresult(nv_dxl_result_t r);

#endif /* NV_DXL_H */
