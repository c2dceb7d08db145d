/* bind_dxl.c - nervo._nvcore wrappers of the DYNAMIXEL packets (nv_dxl.h) and the host-link
 * codec (nv_link.h), so Python tests can hold the C bytes against dynamixel_sdk and against
 * nervo.host.robot.link. Thin: every byte is made by firmware/core.
 *
 * Parsers run on a fresh decoder per call, fed one byte at a time exactly as the firmware
 * does, and return what came out plus the decoder's counters.
 */
#include "nvcore_bind.h"
#include "nv_dxl.h"
#include "nv_link.h"
#include "nv_link_server.h"
#include "nv_slots.h"
/* The servo conversions live in the firmware application (firmware/app), not the core. The
 * onboard terminals of the simulator must equal them bit for bit, so setup.py builds that one
 * application file (it needs only core headers) into the extension too. */
#include "nv_servo_map.h"

#define OUT_CAP 4096

static PyObject *bytes_or_error(const uint8_t *out, size_t n, const char *what)
{
    if (n == 0) {
        PyErr_Format(PyExc_ValueError, "%s: cannot build it (ID out of range, or too long)", what);
        return NULL;
    }
    return PyBytes_FromStringAndSize((const char *)out, (Py_ssize_t)n);
}

static int check_u8(long v, const char *name)
{
    if (v < 0 || v > 255) {
        PyErr_Format(PyExc_ValueError, "%s = %ld is not a byte (0..255)", name, v);
        return -1;
    }
    return 0;
}

static int check_u16(long v, const char *name)
{
    if (v < 0 || v > 0xFFFF) {
        PyErr_Format(PyExc_ValueError, "%s = %ld is not a u16 (0..65535)", name, v);
        return -1;
    }
    return 0;
}

/* ---- DYNAMIXEL builders ---- */

static PyObject *py_dxl_packet(PyObject *self, PyObject *args)
{
    (void)self;
    int proto;
    long id, inst;
    Py_buffer p;
    if (!PyArg_ParseTuple(args, "illy*", &proto, &id, &inst, &p)) return NULL;
    PyObject *r = NULL;
    if (check_u8(id, "id") == 0 && check_u8(inst, "inst") == 0) {
        uint8_t out[OUT_CAP];
        size_t n = proto == 1 ? nv_dxl1_build(out, sizeof out, (uint8_t)id, (uint8_t)inst, p.buf, (size_t)p.len)
                              : nv_dxl2_build(out, sizeof out, (uint8_t)id, (uint8_t)inst, p.buf, (size_t)p.len);
        r = bytes_or_error(out, n, "dxl_packet");
    }
    PyBuffer_Release(&p);
    return r;
}

static PyObject *py_dxl_status(PyObject *self, PyObject *args)
{
    (void)self;
    int proto;
    long id, err;
    Py_buffer p;
    if (!PyArg_ParseTuple(args, "illy*", &proto, &id, &err, &p)) return NULL;
    PyObject *r = NULL;
    if (check_u8(id, "id") == 0 && check_u8(err, "error") == 0) {
        uint8_t out[OUT_CAP];
        size_t n = proto == 1 ? nv_dxl1_status(out, sizeof out, (uint8_t)id, (uint8_t)err, p.buf, (size_t)p.len)
                              : nv_dxl2_status(out, sizeof out, (uint8_t)id, (uint8_t)err, p.buf, (size_t)p.len);
        r = bytes_or_error(out, n, "dxl_status");
    }
    PyBuffer_Release(&p);
    return r;
}

static PyObject *py_dxl_ping(PyObject *self, PyObject *args)
{
    (void)self;
    int proto;
    long id;
    if (!PyArg_ParseTuple(args, "il", &proto, &id) || check_u8(id, "id")) return NULL;
    uint8_t out[32];
    size_t n = proto == 1 ? nv_dxl1_ping(out, sizeof out, (uint8_t)id) : nv_dxl2_ping(out, sizeof out, (uint8_t)id);
    return bytes_or_error(out, n, "dxl_ping");
}

static PyObject *py_dxl_read(PyObject *self, PyObject *args)
{
    (void)self;
    int proto;
    long id, addr, len;
    if (!PyArg_ParseTuple(args, "illl", &proto, &id, &addr, &len) || check_u8(id, "id") ||
        check_u16(addr, "addr") || check_u16(len, "length"))
        return NULL;
    uint8_t out[32];
    size_t n;
    if (proto == 1) {
        if (check_u8(addr, "addr") || check_u8(len, "length")) return NULL;
        n = nv_dxl1_read(out, sizeof out, (uint8_t)id, (uint8_t)addr, (uint8_t)len);
    } else {
        n = nv_dxl2_read(out, sizeof out, (uint8_t)id, (uint16_t)addr, (uint16_t)len);
    }
    return bytes_or_error(out, n, "dxl_read");
}

static PyObject *py_dxl_write(PyObject *self, PyObject *args)
{
    (void)self;
    int proto;
    long id, addr;
    Py_buffer d;
    if (!PyArg_ParseTuple(args, "illy*", &proto, &id, &addr, &d)) return NULL;
    PyObject *r = NULL;
    if (check_u8(id, "id") == 0 && check_u16(addr, "addr") == 0 && check_u16((long)d.len, "len(data)") == 0) {
        uint8_t out[OUT_CAP];
        size_t n = 0;
        if (proto == 1) {
            if (check_u8(addr, "addr") == 0 && check_u8((long)d.len, "len(data)") == 0)
                n = nv_dxl1_write(out, sizeof out, (uint8_t)id, (uint8_t)addr, d.buf, (uint8_t)d.len);
        } else {
            n = nv_dxl2_write(out, sizeof out, (uint8_t)id, (uint16_t)addr, d.buf, (uint16_t)d.len);
        }
        if (!PyErr_Occurred()) r = bytes_or_error(out, n, "dxl_write");
    }
    PyBuffer_Release(&d);
    return r;
}

static PyObject *py_dxl_reboot(PyObject *self, PyObject *args)
{
    (void)self;
    long id;
    if (!PyArg_ParseTuple(args, "l", &id) || check_u8(id, "id")) return NULL;
    uint8_t out[32];
    return bytes_or_error(out, nv_dxl2_reboot(out, sizeof out, (uint8_t)id), "dxl_reboot");
}

static PyObject *py_dxl_sync_read(PyObject *self, PyObject *args)
{
    (void)self;
    long addr, len;
    Py_buffer ids;
    int fast = 0;
    if (!PyArg_ParseTuple(args, "lly*|p", &addr, &len, &ids, &fast)) return NULL;
    PyObject *r = NULL;
    if (check_u16(addr, "addr") == 0 && check_u16(len, "length") == 0) {
        uint8_t out[OUT_CAP];
        size_t n = nv_dxl2_sync_read(out, sizeof out, (uint16_t)addr, (uint16_t)len, ids.buf,
                                     (size_t)ids.len, fast != 0);
        r = bytes_or_error(out, n, "dxl_sync_read");
    }
    PyBuffer_Release(&ids);
    return r;
}

static PyObject *py_dxl_sync_write(PyObject *self, PyObject *args)
{
    (void)self;
    int proto;
    long addr, len;
    Py_buffer ids, data;
    if (!PyArg_ParseTuple(args, "illy*y*", &proto, &addr, &len, &ids, &data)) return NULL;
    PyObject *r = NULL;
    if (check_u16(addr, "addr") == 0 && check_u16(len, "length") == 0) {
        if ((size_t)data.len != (size_t)ids.len * (size_t)len) {
            PyErr_Format(PyExc_ValueError, "dxl_sync_write: data has %zd bytes, need len(ids) * length = %zd",
                         data.len, ids.len * (Py_ssize_t)len);
        } else {
            uint8_t out[OUT_CAP];
            size_t n = 0;
            if (proto == 1) {
                if (check_u8(addr, "addr") == 0 && check_u8(len, "length") == 0)
                    n = nv_dxl1_sync_write(out, sizeof out, (uint8_t)addr, (uint8_t)len, ids.buf,
                                           (size_t)ids.len, data.buf);
            } else {
                n = nv_dxl2_sync_write(out, sizeof out, (uint16_t)addr, (uint16_t)len, ids.buf,
                                       (size_t)ids.len, data.buf);
            }
            if (!PyErr_Occurred()) r = bytes_or_error(out, n, "dxl_sync_write");
        }
    }
    PyBuffer_Release(&ids);
    PyBuffer_Release(&data);
    return r;
}

static PyObject *py_dxl_fast_reply(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer ids, errs, data;
    long len;
    if (!PyArg_ParseTuple(args, "y*y*y*l", &ids, &errs, &data, &len)) return NULL;
    PyObject *r = NULL;
    if (check_u16(len, "length") == 0) {
        if (errs.len != ids.len || (size_t)data.len != (size_t)ids.len * (size_t)len) {
            PyErr_SetString(PyExc_ValueError, "dxl_fast_reply: need one error byte per ID and len(ids) * length data bytes");
        } else {
            uint8_t out[OUT_CAP];
            size_t n = nv_dxl2_fast_reply(out, sizeof out, ids.buf, errs.buf, (size_t)ids.len, data.buf,
                                          (uint16_t)len);
            r = bytes_or_error(out, n, "dxl_fast_reply");
        }
    }
    PyBuffer_Release(&ids);
    PyBuffer_Release(&errs);
    PyBuffer_Release(&data);
    return r;
}

/* ---- DYNAMIXEL parser ---- */

static PyObject *status_tuple(const nv_dxl_status_t *st)
{
    return Py_BuildValue("{s:i,s:i,s:O,s:i,s:y#}", "id", st->id, "error", st->error, "alert",
                         st->alert ? Py_True : Py_False, "err_num", st->err_num, "data",
                         (const char *)st->data, (Py_ssize_t)st->n_data);
}

/* dxl_parse(data, proto=2) -> (frames, counters): frames are dicts with id, inst, params and,
 * for status packets, status (id, error, alert, err_num, data). */
static PyObject *py_dxl_parse(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer in;
    int proto = 2;
    if (!PyArg_ParseTuple(args, "y*|i", &in, &proto)) return NULL;
    if (proto != 1 && proto != 2) {
        PyBuffer_Release(&in);
        PyErr_Format(PyExc_ValueError, "proto must be 1 or 2, got %d", proto);
        return NULL;
    }
    nv_dxl_rx_t *rx = PyMem_Malloc(sizeof *rx);
    PyObject *frames = PyList_New(0);
    if (rx == NULL || frames == NULL) {
        PyMem_Free(rx);
        Py_XDECREF(frames);
        PyBuffer_Release(&in);
        return PyErr_NoMemory();
    }
    nv_dxl_rx_init(rx, proto == 1 ? NV_DXL_PROTO_1 : NV_DXL_PROTO_2);
    const uint8_t *p = in.buf;
    for (Py_ssize_t i = 0; i < in.len; i++) {
        if (nv_dxl_rx_feed(rx, p[i]) != NV_DXL_RX_FRAME) continue;
        const nv_dxl_frame_t *f = &rx->frame;
        nv_dxl_status_t st;
        PyObject *status = nv_dxl_status_parse(f, &st) ? status_tuple(&st) : Py_NewRef(Py_None);
        PyObject *d = status ? Py_BuildValue("{s:i,s:i,s:y#,s:N}", "id", f->id, "inst", f->inst, "params",
                                             (const char *)f->params, (Py_ssize_t)f->n_params,
                                             "status", status)
                             : NULL;
        if (d == NULL || PyList_Append(frames, d) < 0) {
            Py_XDECREF(d);
            Py_DECREF(frames);
            PyMem_Free(rx);
            PyBuffer_Release(&in);
            return NULL;
        }
        Py_DECREF(d);
    }
    PyObject *counts = Py_BuildValue("{s:k,s:k,s:k,s:k,s:k}", "frames", (unsigned long)rx->count.frames,
                                     "bad_crc", (unsigned long)rx->count.bad_crc, "bad_len",
                                     (unsigned long)rx->count.bad_len, "bad_id", (unsigned long)rx->count.bad_id,
                                     "junk_bytes", (unsigned long)rx->count.junk_bytes);
    PyMem_Free(rx);
    PyBuffer_Release(&in);
    if (counts == NULL) {
        Py_DECREF(frames);
        return NULL;
    }
    return Py_BuildValue("(NN)", frames, counts);
}

/* dxl_fast_reply_split(packet, ids, length) -> list of status dicts; ValueError if refused */
static PyObject *py_dxl_fast_reply_split(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer pkt, ids;
    long len;
    if (!PyArg_ParseTuple(args, "y*y*l", &pkt, &ids, &len)) return NULL;
    PyObject *r = NULL;
    nv_dxl_rx_t *rx = PyMem_Malloc(sizeof *rx);
    nv_dxl_status_t st[NV_DXL_MAX_SERVOS];
    if (rx == NULL) {
        PyErr_NoMemory();
    } else if (check_u16(len, "length") == 0) {
        nv_dxl_rx_init(rx, NV_DXL_PROTO_2);
        bool got = false;
        const uint8_t *p = pkt.buf;
        for (Py_ssize_t i = 0; i < pkt.len && !got; i++) got = nv_dxl_rx_feed(rx, p[i]) == NV_DXL_RX_FRAME;
        if (!got || ids.len > (Py_ssize_t)NV_DXL_MAX_SERVOS ||
            !nv_dxl2_fast_reply_split(&rx->frame, ids.buf, (size_t)ids.len, (uint16_t)len, st)) {
            PyErr_SetString(PyExc_ValueError, "not a Fast Sync Read reply for these IDs and length");
        } else {
            r = PyList_New(ids.len);
            for (Py_ssize_t k = 0; r != NULL && k < ids.len; k++) {
                PyObject *d = status_tuple(&st[k]);
                if (d == NULL) {
                    Py_CLEAR(r);
                    break;
                }
                PyList_SET_ITEM(r, k, d);
            }
        }
    }
    PyMem_Free(rx);
    PyBuffer_Release(&pkt);
    PyBuffer_Release(&ids);
    return r;
}

static PyObject *py_dxl_timeout_us(PyObject *self, PyObject *args, PyObject *kw)
{
    (void)self;
    static char *kwlist[] = {"baud", "return_delay_us", "margin_us", "reply_bytes", "n_replies", NULL};
    unsigned long baud, rd, margin, bytes, n;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "kkkkk", kwlist, &baud, &rd, &margin, &bytes, &n)) return NULL;
    nv_dxl_timing_t t = {.baud = (uint32_t)baud, .return_delay_us = (uint32_t)rd, .margin_us = (uint32_t)margin};
    return PyLong_FromUnsignedLong(nv_dxl_timeout_us(&t, (uint32_t)bytes, (uint32_t)n));
}

/* ---- host link ---- */

static PyObject *py_link_encode(PyObject *self, PyObject *args, PyObject *kw)
{
    (void)self;
    static char *kwlist[] = {"cmd", "seq", "payload", "version", NULL};
    long cmd, seq, version = NV_LINK_VERSION;
    Py_buffer p;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "lly*|l", kwlist, &cmd, &seq, &p, &version)) return NULL;
    PyObject *r = NULL;
    if (check_u8(cmd, "cmd") == 0 && check_u16(seq, "seq") == 0 && check_u8(version, "version") == 0) {
        uint8_t out[NV_LINK_MAX_WIRE];
        size_t n = nv_link_encode(out, sizeof out, (uint8_t)version, (uint8_t)cmd, (uint16_t)seq, p.buf,
                                  (size_t)p.len);
        if (n == 0)
            PyErr_Format(PyExc_ValueError, "link_encode: payload of %zd bytes is above the maximum %u",
                         p.len, NV_LINK_MAX_PAYLOAD);
        else
            r = PyBytes_FromStringAndSize((const char *)out, (Py_ssize_t)n);
    }
    PyBuffer_Release(&p);
    return r;
}

static PyObject *py_link_encode_error(PyObject *self, PyObject *args)
{
    (void)self;
    long seq, cmd, code;
    const char *text = NULL;
    if (!PyArg_ParseTuple(args, "lll|z", &seq, &cmd, &code, &text) || check_u16(seq, "seq") ||
        check_u8(cmd, "cmd") || check_u8(code, "code"))
        return NULL;
    uint8_t out[NV_LINK_MAX_WIRE];
    size_t n = nv_link_encode_error(out, sizeof out, (uint16_t)seq, (uint8_t)cmd, (nv_link_err_t)code, text);
    return PyBytes_FromStringAndSize((const char *)out, (Py_ssize_t)n);
}

/* link_decode(data) -> list of ("frame", version, cmd, seq, payload) and
 * ("refused", code, header_known, version, cmd, seq) in the order they happened */
static PyObject *py_link_decode(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer in;
    if (!PyArg_ParseTuple(args, "y*", &in)) return NULL;
    nv_link_rx_t *rx = PyMem_Malloc(sizeof *rx);
    PyObject *events = PyList_New(0);
    if (rx == NULL || events == NULL) {
        PyMem_Free(rx);
        Py_XDECREF(events);
        PyBuffer_Release(&in);
        return PyErr_NoMemory();
    }
    nv_link_rx_init(rx);
    const uint8_t *p = in.buf;
    for (Py_ssize_t i = 0; i < in.len; i++) {
        nv_link_rx_result_t res = nv_link_rx_feed(rx, p[i]);
        PyObject *e = NULL;
        if (res == NV_LINK_RX_FRAME) {
            e = Py_BuildValue("(siiiy#)", "frame", rx->frame.version, rx->frame.cmd, rx->frame.seq,
                              (const char *)rx->frame.payload, (Py_ssize_t)rx->frame.n);
        } else if (res == NV_LINK_RX_REFUSED) {
            bool known = nv_link_rx_header_known(rx);
            e = Py_BuildValue("(siOiii)", "refused", (int)nv_link_rx_last_error(rx), known ? Py_True : Py_False,
                              known ? rx->frame.version : -1, known ? rx->frame.cmd : -1,
                              known ? rx->frame.seq : -1);
        } else {
            continue;
        }
        if (e == NULL || PyList_Append(events, e) < 0) {
            Py_XDECREF(e);
            Py_DECREF(events);
            PyMem_Free(rx);
            PyBuffer_Release(&in);
            return NULL;
        }
        Py_DECREF(e);
    }
    PyMem_Free(rx);
    PyBuffer_Release(&in);
    return events;
}

static PyObject *py_link_strerror(PyObject *self, PyObject *args)
{
    (void)self;
    int code;
    if (!PyArg_ParseTuple(args, "i", &code)) return NULL;
    return PyUnicode_FromString(nv_link_strerror((nv_link_err_t)code));
}

static PyObject *py_link_version_text(PyObject *self, PyObject *args)
{
    (void)self;
    long v;
    if (!PyArg_ParseTuple(args, "l", &v) || check_u8(v, "version")) return NULL;
    char text[128];
    nv_link_version_text(text, sizeof text, (uint8_t)v);
    return PyUnicode_FromString(text);
}

static PyObject *py_cobs_encode(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer in;
    if (!PyArg_ParseTuple(args, "y*", &in)) return NULL;
    size_t cap = (size_t)in.len + (size_t)in.len / 254u + 2u;
    uint8_t *out = PyMem_Malloc(cap);
    PyObject *r = NULL;
    if (out == NULL) {
        PyErr_NoMemory();
    } else {
        size_t n = nv_cobs_encode(out, cap, in.buf, (size_t)in.len);
        r = PyBytes_FromStringAndSize((const char *)out, (Py_ssize_t)n);
    }
    PyMem_Free(out);
    PyBuffer_Release(&in);
    return r;
}

/* link_info_pack(dict) -> bytes; keys as nv_link_info_t, slots as a list of two dicts */
static PyObject *py_link_info_pack(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *d;
    if (!PyArg_ParseTuple(args, "O!", &PyDict_Type, &d)) return NULL;
    nv_link_info_t info;
    memset(&info, 0, sizeof info);
    info.boot_slot = 0xFF;
    static const char *const u8_keys[] = {"fw_major", "fw_minor", "fw_patch", "run_state", "stop_reason",
                                          "active_slot", "n_joints", "n_terminals", "boot_slot"};
    uint8_t *u8_fields[] = {&info.fw_major, &info.fw_minor, &info.fw_patch, &info.run_state,
                            &info.stop_reason, &info.active_slot, &info.n_joints, &info.n_terminals,
                            &info.boot_slot};
    for (size_t k = 0; k < sizeof u8_keys / sizeof u8_keys[0]; k++) {
        PyObject *v = PyDict_GetItemString(d, u8_keys[k]);
        if (v == NULL) continue;
        long x = PyLong_AsLong(v);
        if ((x == -1 && PyErr_Occurred()) || check_u8(x, u8_keys[k])) return NULL;
        *u8_fields[k] = (uint8_t)x;
    }
    PyObject *h = PyDict_GetItemString(d, "body_name_hash");
    if (h != NULL) {
        info.body_name_hash = (uint32_t)PyLong_AsUnsignedLongMask(h);
        if (PyErr_Occurred()) return NULL;
    }
    PyObject *ac = PyDict_GetItemString(d, "active_crc");
    if (ac != NULL) {
        info.active_crc = (uint32_t)PyLong_AsUnsignedLongMask(ac);
        if (PyErr_Occurred()) return NULL;
    }
    PyObject *b = PyDict_GetItemString(d, "board");
    if (b != NULL) {
        const char *s = PyUnicode_AsUTF8(b);
        if (s == NULL) return NULL;
        strncpy(info.board, s, sizeof info.board - 1u);
    }
    PyObject *slots = PyDict_GetItemString(d, "slots");
    for (Py_ssize_t k = 0; slots != NULL && k < 2 && k < PySequence_Length(slots); k++) {
        PyObject *s = PySequence_GetItem(slots, k);
        if (s == NULL) return NULL;
        PyObject *v;
        if ((v = PyDict_GetItemString(s, "valid")) != NULL) info.slot[k].valid = PyObject_IsTrue(v) == 1;
        /* a valid slot without a state is bootable (as link.SlotInfo) */
        info.slot[k].state = info.slot[k].valid ? NV_LINK_SLOT_BOOTABLE : NV_LINK_SLOT_EMPTY;
        if ((v = PyDict_GetItemString(s, "state")) != NULL) info.slot[k].state = (uint8_t)PyLong_AsLong(v);
        if ((v = PyDict_GetItemString(s, "seq")) != NULL) info.slot[k].seq = (uint32_t)PyLong_AsUnsignedLongMask(v);
        if ((v = PyDict_GetItemString(s, "len")) != NULL) info.slot[k].len = (uint32_t)PyLong_AsUnsignedLongMask(v);
        if ((v = PyDict_GetItemString(s, "crc")) != NULL) info.slot[k].crc = (uint32_t)PyLong_AsUnsignedLongMask(v);
        Py_DECREF(s);
        if (PyErr_Occurred()) return NULL;
    }
    uint8_t out[NV_LINK_MAX_PAYLOAD];
    size_t n = nv_link_info_pack(out, sizeof out, &info);
    return PyBytes_FromStringAndSize((const char *)out, (Py_ssize_t)n);
}

/* ---- the firmware's link server over RAM storage, for host tests of LinkClient ---- */

typedef struct ram_board {
    nv_link_server_t srv;
    nv_slots_t slots;
    uint32_t size;
    uint8_t *mem;
    uint8_t loaded;       /* the slot ACTIVATE took (0xFF: none), as a firmware's running gait */
    uint32_t loaded_crc;  /* its image's own CRC-32 (last 4 bytes) */
} ram_board_t;

static bool ram_read(void *ctx, uint32_t off, uint8_t *buf, size_t len)
{
    ram_board_t *b = ctx;
    if (off > b->size || len > b->size - off) return false;
    memcpy(buf, b->mem + off, len);
    return true;
}

static bool ram_write(void *ctx, uint32_t off, const uint8_t *data, size_t len)
{
    ram_board_t *b = ctx;
    if (off > b->size || len > b->size - off) return false;
    memcpy(b->mem + off, data, len);
    return true;
}

static void ram_board_free(PyObject *cap)
{
    ram_board_t *b = PyCapsule_GetPointer(cap, "nervo.link_server");
    if (b) {
        PyMem_Free(b->mem);
        PyMem_Free(b);
    }
}

static void ram_info(void *ctx, nv_link_info_t *info)
{
    ram_board_t *b = ctx;
    strcpy(info->board, "python-ram");
    info->active_slot = b->loaded;
    info->active_crc = b->loaded == NV_SLOTS_NONE ? 0u : b->loaded_crc;
}

static uint8_t ram_running_slot(void *ctx) { return ((ram_board_t *)ctx)->loaded; }

/* ACTIVATE took the slot: it is the "running" gait from now on (no controller here) */
static void ram_activate_take(void *ctx, uint8_t slot)
{
    ram_board_t *b = ctx;
    uint8_t crc[4] = {0};
    uint32_t len = b->slots.hdr[slot].len;
    b->loaded = slot;
    b->loaded_crc = len >= 4 && nv_slots_read(&b->slots, slot, len - 4u, crc, 4) == NV_SLOTS_OK
                        ? nv_rd32(crc) : 0u;
}

/* link_server_new(storage_bytes=8192) -> board: nv_link_server over erased RAM storage; only
 * INFO, UPLOAD_*, ACTIVATE are served (the robot commands answer E_COMMAND). The slot ACTIVATE
 * took counts as the running gait: INFO names it, uploads never write it. */
static PyObject *py_link_server_new(PyObject *self, PyObject *args)
{
    (void)self;
    unsigned long size = 8192;
    if (!PyArg_ParseTuple(args, "|k", &size)) return NULL;
    if (size < 128 || size > (1ul << 24)) {
        PyErr_SetString(PyExc_ValueError, "storage_bytes must be in [128, 16 MiB]");
        return NULL;
    }
    ram_board_t *b = PyMem_Calloc(1, sizeof *b);
    uint8_t *mem = b ? PyMem_Malloc(size) : NULL;
    if (b == NULL || mem == NULL) {
        PyMem_Free(b);
        return PyErr_NoMemory();
    }
    memset(mem, 0xFF, size);
    b->mem = mem;
    b->size = (uint32_t)size;
    nv_storage_t st = {.ctx = b, .size = (uint32_t)size, .read = ram_read, .write = ram_write};
    nv_slots_init(&b->slots, &st, 1);
    b->loaded = NV_SLOTS_NONE;
    nv_link_app_t app = {.ctx = b, .info = ram_info, .running_slot = ram_running_slot,
                         .activate_take = ram_activate_take};
    nv_link_server_init(&b->srv, &b->slots, &app);
    PyObject *cap = PyCapsule_New(b, "nervo.link_server", ram_board_free);
    if (cap == NULL) {
        PyMem_Free(mem);
        PyMem_Free(b);
    }
    return cap;
}

/* link_server_feed(board, data) -> bytes: every reply the bytes caused, concatenated */
static PyObject *py_link_server_feed(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap;
    Py_buffer in;
    if (!PyArg_ParseTuple(args, "Oy*", &cap, &in)) return NULL;
    ram_board_t *b = PyCapsule_GetPointer(cap, "nervo.link_server");
    if (b == NULL) {
        PyBuffer_Release(&in);
        return NULL;
    }
    PyObject *out = PyBytes_FromStringAndSize(NULL, 0);
    const uint8_t *p = in.buf;
    for (Py_ssize_t i = 0; out != NULL && i < in.len; i++) {
        const uint8_t *rep;
        size_t m = nv_link_server_feed(&b->srv, p[i], &rep);
        if (m == 0) continue;
        PyObject *chunk = PyBytes_FromStringAndSize((const char *)rep, (Py_ssize_t)m);
        PyBytes_ConcatAndDel(&out, chunk);
    }
    PyBuffer_Release(&in);
    return out;
}

/* link_server_boot_slot(board) -> (slot, seq, bytes) of the newest valid slot after a rescan,
 * or None */
static PyObject *py_link_server_boot_slot(PyObject *self, PyObject *args)
{
    (void)self;
    PyObject *cap;
    if (!PyArg_ParseTuple(args, "O", &cap)) return NULL;
    ram_board_t *b = PyCapsule_GetPointer(cap, "nervo.link_server");
    if (b == NULL) return NULL;
    nv_slots_scan(&b->slots);
    uint8_t k = nv_slots_pick(&b->slots, NV_SLOTS_NONE);
    if (k == NV_SLOTS_NONE) Py_RETURN_NONE;
    uint32_t len = b->slots.hdr[k].len;
    PyObject *img = PyBytes_FromStringAndSize(NULL, (Py_ssize_t)len);
    if (img == NULL) return NULL;
    if (nv_slots_read(&b->slots, k, 0, (uint8_t *)PyBytes_AS_STRING(img), len) != NV_SLOTS_OK) {
        Py_DECREF(img);
        PyErr_SetString(PyExc_RuntimeError, "slot read failed");
        return NULL;
    }
    return Py_BuildValue("(ikN)", k, (unsigned long)b->slots.hdr[k].seq, img);
}

/* servo_load_to_q16(model_number, raw, direction=1) -> int: the firmware's load terminal
 * (N m in Q16) for Present Current/Load register value `raw` as the servo sends it (16 bits;
 * AX-12A: bits 0-9 the magnitude, bit 10 = clockwise), through the tick's own path: the raw
 * value placed in a present block, nv_servo_decode_present, nv_servo_load_to_nm. */
static PyObject *py_servo_load_to_q16(PyObject *self, PyObject *args)
{
    (void)self;
    long model, raw, direction = 1;
    if (!PyArg_ParseTuple(args, "ll|l", &model, &raw, &direction)) return NULL;
    const nv_servo_model_t *md =
        model >= 0 && model <= 0xFFFF ? nv_servo_model_find((uint16_t)model) : NULL;
    if (md == NULL) {
        PyErr_Format(PyExc_ValueError, "servo model number %ld is not one the firmware knows "
                     "(12, 1020, 1030, 1060, 1190, 1200)", model);
        return NULL;
    }
    if (direction != 1 && direction != -1) {
        PyErr_Format(PyExc_ValueError, "direction must be +1 or -1, got %ld", direction);
        return NULL;
    }
    if (raw < -32768 || raw > 0xFFFF) {
        PyErr_Format(PyExc_ValueError, "raw %ld is not a 16-bit register value", raw);
        return NULL;
    }
    nv_servo_joint_t j = {.servo_id = 1, .direction = (int8_t)direction, .proto = md->proto,
                          .baud_code = 3, .model = (uint16_t)model, .zero_ticks = 0,
                          .min_ticks = 0, .max_ticks = 1};
    uint8_t block[16] = {0};
    nv_le16(block + md->off_load, (uint16_t)raw);
    int32_t ticks, vel;
    int16_t load;
    nv_servo_decode_present(&j, block, &ticks, &vel, &load);
    return PyLong_FromLong((long)nv_servo_load_to_nm(&j, load));
}

PyMethodDef nv_bind_dxl_methods[] = {
    {"servo_load_to_q16", py_servo_load_to_q16, METH_VARARGS,
     "servo_load_to_q16(model_number, raw, direction=1) -> int: the firmware's load terminal "
     "(N m, Q16) of a Present Current/Load register value (firmware/app/nv_servo_map.c)."},
    {"link_server_new", py_link_server_new, METH_VARARGS, "link_server_new(storage_bytes=8192) -> board (RAM storage)."},
    {"link_server_feed", py_link_server_feed, METH_VARARGS, "link_server_feed(board, data) -> reply bytes."},
    {"link_server_boot_slot", py_link_server_boot_slot, METH_VARARGS, "link_server_boot_slot(board) -> (slot, seq, image) or None."},
    {"dxl_packet", py_dxl_packet, METH_VARARGS, "dxl_packet(proto, id, inst, params) -> bytes: any instruction packet."},
    {"dxl_status", py_dxl_status, METH_VARARGS, "dxl_status(proto, id, error, params) -> bytes: a status packet."},
    {"dxl_ping", py_dxl_ping, METH_VARARGS, "dxl_ping(proto, id) -> bytes."},
    {"dxl_read", py_dxl_read, METH_VARARGS, "dxl_read(proto, id, addr, length) -> bytes."},
    {"dxl_write", py_dxl_write, METH_VARARGS, "dxl_write(proto, id, addr, data) -> bytes."},
    {"dxl_reboot", py_dxl_reboot, METH_VARARGS, "dxl_reboot(id) -> bytes (Protocol 2.0)."},
    {"dxl_sync_read", py_dxl_sync_read, METH_VARARGS, "dxl_sync_read(addr, length, ids, fast=False) -> bytes (2.0)."},
    {"dxl_sync_write", py_dxl_sync_write, METH_VARARGS, "dxl_sync_write(proto, addr, length, ids, data) -> bytes."},
    {"dxl_fast_reply", py_dxl_fast_reply, METH_VARARGS, "dxl_fast_reply(ids, errors, data, length) -> bytes: a Fast Sync Read reply."},
    {"dxl_parse", py_dxl_parse, METH_VARARGS, "dxl_parse(data, proto=2) -> (frames, counters): the byte-at-a-time parser."},
    {"dxl_fast_reply_split", py_dxl_fast_reply_split, METH_VARARGS, "dxl_fast_reply_split(packet, ids, length) -> list of statuses."},
    {"dxl_timeout_us", (PyCFunction)(void (*)(void))py_dxl_timeout_us, METH_VARARGS | METH_KEYWORDS,
     "dxl_timeout_us(baud, return_delay_us, margin_us, reply_bytes, n_replies) -> int."},
    {"link_encode", (PyCFunction)(void (*)(void))py_link_encode, METH_VARARGS | METH_KEYWORDS,
     "link_encode(cmd, seq, payload, version=1) -> bytes: COBS frame with its 0x00."},
    {"link_encode_error", py_link_encode_error, METH_VARARGS, "link_encode_error(seq, req_cmd, code, text=None) -> bytes."},
    {"link_decode", py_link_decode, METH_VARARGS, "link_decode(data) -> list of frame/refused events."},
    {"link_strerror", py_link_strerror, METH_VARARGS, "link_strerror(code) -> str."},
    {"link_version_text", py_link_version_text, METH_VARARGS, "link_version_text(host_version) -> str."},
    {"cobs_encode", py_cobs_encode, METH_VARARGS, "cobs_encode(data) -> bytes (no delimiter)."},
    {"link_info_pack", py_link_info_pack, METH_VARARGS, "link_info_pack(dict) -> bytes: an INFO reply payload."},
    {NULL, NULL, 0, NULL},
};
