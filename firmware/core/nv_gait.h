/* nv_gait.h - the gait image: one versioned, CRC-32-protected, little-endian binary holding a
 * whole controller (body signature, Matsuoka parameters, joint map, constants, feed programs).
 * Layout, byte by byte, with a hex example: docs/gait_image.md. The Python writer/reader is
 * nervo.host.gait.gait_image; both refuse the same images with the same texts.
 *
 * Checks, in this order (the first failure is reported):
 *   1. length: at least NV_GAIT_MIN_BYTES                        NV_GAIT_ERR_SHORT
 *   2. magic "NVGI"                                               NV_GAIT_ERR_MAGIC
 *   3. format version == NV_GAIT_VERSION                          NV_GAIT_ERR_VERSION
 *   4. header's total length == len                               NV_GAIT_ERR_LENGTH
 *   5. CRC-32 (nv_crc32) of everything before the last 4 bytes    NV_GAIT_ERR_CRC
 *   6. counts within this firmware's limits                       NV_GAIT_ERR_LIMITS
 *   7. every section aligned, in order, inside the image          NV_GAIT_ERR_LAYOUT
 *   8. body name hash matches the stored name                     NV_GAIT_ERR_NAME
 *   9. servo IDs <= 252 and distinct                              NV_GAIT_ERR_SERVO_ID
 *  10. no Q16 field is INT32_MIN                                  NV_GAIT_ERR_Q16
 *  11. body signature == *expect (when expect is not NULL)        NV_GAIT_ERR_BODY
 *  12. nv_ctrl_init: parameters                                   NV_GAIT_ERR_PARAMS
 *                    every program through nv_vm_verify           NV_GAIT_ERR_PROGRAM
 * Checks 1-10 read only the image; a corrupted or hostile image gets an error, never a crash.
 */
#ifndef NV_GAIT_H
#define NV_GAIT_H

#include <stddef.h>
#include <stdint.h>

#include "nv_ctrl.h"

#define NV_GAIT_MAGIC        0x4947564Eu /* "NVGI" read as a little-endian u32 */
#define NV_GAIT_VERSION      1u
#define NV_GAIT_HEADER_BYTES 64u
#define NV_GAIT_MIN_BYTES    (NV_GAIT_HEADER_BYTES + 4u) /* header + CRC */
#define NV_GAIT_MAX_SERVO_ID 252u /* DYNAMIXEL Protocol 2.0: 253-255 are reserved/broadcast */

/* What a gait is built for. A gait loads only on a body with the same signature. */
typedef struct nv_body_sig {
    uint32_t name_hash;                 /* nv_gait_body_hash(body name) */
    uint8_t n_joints;
    uint8_t n_terminals;                /* sensor terminals (without the 4 constants) */
    uint8_t servo_id[NV_MAX_JOINTS];    /* DYNAMIXEL ID of joint j's servo */
} nv_body_sig_t;

typedef enum nv_gait_err {
    NV_GAIT_OK = 0,
    NV_GAIT_ERR_SHORT,        /* fewer bytes than the smallest image */
    NV_GAIT_ERR_MAGIC,        /* not a gait image */
    NV_GAIT_ERR_VERSION,      /* a format version this firmware does not read */
    NV_GAIT_ERR_LENGTH,       /* header's total length differs from the bytes given */
    NV_GAIT_ERR_CRC,          /* CRC-32 mismatch: corrupted */
    NV_GAIT_ERR_LIMITS,       /* joints 0 or above NV_MAX_JOINTS, terminals above NV_MAX_TERMINALS */
    NV_GAIT_ERR_LAYOUT,       /* header size or a section misaligned, out of order or outside */
    NV_GAIT_ERR_NAME,         /* stored body name hash does not match the stored name */
    NV_GAIT_ERR_SERVO_ID,     /* a servo ID above 252 or used by two joints */
    NV_GAIT_ERR_Q16,          /* a Q16.16 field holds INT32_MIN */
    NV_GAIT_ERR_BODY,         /* built for another body */
    NV_GAIT_ERR_PARAMS,       /* nv_ctrl_init refused the parameters or joint map */
    NV_GAIT_ERR_PROGRAM,      /* a feed program fails nv_vm_verify */
} nv_gait_err_t;

/* nv_gait_detail_t.which for NV_GAIT_ERR_LAYOUT and NV_GAIT_ERR_Q16 */
enum nv_gait_section {
    NV_GAIT_SEC_HEADER = 0,
    NV_GAIT_SEC_NAME,
    NV_GAIT_SEC_SERVO_IDS,
    NV_GAIT_SEC_CPG,
    NV_GAIT_SEC_JOINTS,
    NV_GAIT_SEC_CONSTS,
    NV_GAIT_SEC_PROGRAM_TABLE,
    NV_GAIT_SEC_PROGRAM_CODE,
};

/* nv_gait_detail_t.which for NV_GAIT_ERR_LIMITS and NV_GAIT_ERR_BODY */
enum nv_gait_field {
    NV_GAIT_FIELD_NAME = 0,   /* BODY only */
    NV_GAIT_FIELD_JOINTS,
    NV_GAIT_FIELD_SERVO_ID,   /* BODY only */
    NV_GAIT_FIELD_TERMINALS,
};

/* The numbers behind an error, for nv_gait_describe (and for a host to show). */
typedef struct nv_gait_detail {
    uint32_t value;       /* what the image holds (length, magic, version, computed CRC, offset, ...) */
    uint32_t expected;    /* what was wanted (limit, this firmware's version, stored CRC, ...) */
    uint32_t extra;       /* LAYOUT: section size; BODY servo: the body's servo ID */
    uint16_t index;       /* joint, neuron or Q16 value index */
    uint8_t which;        /* section (LAYOUT, Q16) or field (LIMITS, BODY) */
    nv_ctrl_err_t ctrl;   /* PARAMS: nv_ctrl_init's reason */
    nv_vm_err_t vm;       /* PROGRAM: nv_vm_verify's reason */
    uint16_t vm_offset;   /* PROGRAM: byte offset in that program */
} nv_gait_detail_t;

/* Everything an image holds, decoded (nv_gait_decode), and nv_gait_load's working space.
 * name and program[i].code point into the image. Entries past n_neurons / n_joints are 0. */
typedef struct nv_gait_decoded {
    nv_body_sig_t body;
    const uint8_t *name;                /* UTF-8, not NUL-terminated */
    uint8_t name_bytes;
    nv_cpg_params_t params;
    nv_joint_map_t joint[NV_MAX_JOINTS];
    q16_t consts[NV_VM_N_CONSTS];
    nv_program_t program[NV_MAX_NEURONS];
} nv_gait_decoded_t;

/* The 32-bit hash of a body name (its UTF-8 bytes) in the signature: CRC-32 (zlib.crc32). */
uint32_t nv_gait_body_hash(const uint8_t *name, size_t len);

/* Check the image (all of the above) and build the controller in *out. Programs are referenced
 * inside image: the caller keeps the buffer alive and unchanged while *out is used. expect is
 * NULL to accept any body. Uses about 4.6 KB of stack for the decoded image; a firmware short
 * of stack calls nv_gait_load_ex with a static scratch. */
nv_gait_err_t nv_gait_load(const uint8_t *image, size_t len, const nv_body_sig_t *expect,
                           nv_ctrl_t *out);

/* nv_gait_load, also filling *detail (may be NULL) and using *scratch (may be NULL: a local on
 * the stack) to hold the decoded image; *scratch then holds what was loaded. */
nv_gait_err_t nv_gait_load_ex(const uint8_t *image, size_t len, const nv_body_sig_t *expect,
                              nv_ctrl_t *out, nv_gait_detail_t *detail, nv_gait_decoded_t *scratch);

/* Checks 1-10 only, then decode everything into *out (for tools and telemetry: which body a
 * stored gait is for, its parameters) without building a controller. */
nv_gait_err_t nv_gait_decode(const uint8_t *image, size_t len, nv_gait_decoded_t *out,
                             nv_gait_detail_t *detail);

/* Checks 1-10 only, then the image's body signature into *sig (may be NULL): which body a
 * stored gait is for, without building a controller. */
nv_gait_err_t nv_gait_body_sig(const uint8_t *image, size_t len, nv_body_sig_t *sig,
                               nv_gait_detail_t *detail);

/* A short English text for an error code; never NULL. */
const char *nv_gait_strerror(nv_gait_err_t err);

/* The full message with the numbers, e.g. "gait format version 2, this firmware reads 1", into
 * buf (always NUL-terminated, cut to size). Returns buf. docs/gait_image.md lists every form. */
char *nv_gait_describe(nv_gait_err_t err, const nv_gait_detail_t *detail, char *buf, size_t size);

#endif /* NV_GAIT_H */
