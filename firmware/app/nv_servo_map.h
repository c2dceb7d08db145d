/* nv_servo_map.h - how the gait's joints meet the robot's servos: for each joint the servo's ID,
 * direction, zero offset, tick limits, protocol, model and baud rate, plus the few numbers the
 * control loop's safety rules need (max joint speed, soft-start speed, how to stop, how many
 * failed reads mean the bus is gone, the loop's watchdog). docs/firmware.md "Servo map" has the
 * SERVO_MAP_SET/GET payload byte by byte; this is its only codec on the board.
 *
 * Conversions (docs/firmware.md "Units"), integer only, no division in the tick:
 *   angle_rad   = direction * (ticks - zero_ticks) * rad_per_tick          (Q16.16)
 *   ticks       = zero_ticks + direction * angle_rad / rad_per_tick         (rounded)
 *   velocity    = direction * raw_velocity * rad_s_per_unit                (Q16.16 rad/s)
 *   load        = direction * raw_load * load_unit                         (Q16.16 N m)
 * with rad_per_tick, rad_s_per_unit and load_unit held in Q0.32 (value * 2^32) per model, so
 * that 2 pi / 4096 (X series) keeps 9 significant digits instead of Q16's 2.
 */
#ifndef NV_SERVO_MAP_H
#define NV_SERVO_MAP_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "nv_ctrl.h"
#include "nv_fixed.h"

#define NV_SERVO_MAP_FORMAT       1u
#define NV_SERVO_MAP_HEADER_BYTES 20u
#define NV_SERVO_MAP_JOINT_BYTES  12u
#define NV_SERVO_MAP_MAX_BYTES    (NV_SERVO_MAP_HEADER_BYTES + NV_MAX_JOINTS * NV_SERVO_MAP_JOINT_BYTES)

/* What the loop does on a stop that is not an ESTOP (ESTOP always turns the torque off). */
enum nv_stop_mode {
    NV_STOP_HOLD = 0,        /* goal = last present position, torque stays on */
    NV_STOP_TORQUE_OFF = 1,  /* torque off: the robot goes limp */
};

/* A servo's control table and units, chosen by its model number (ROBOTIS e-manual). */
typedef struct nv_servo_model {
    uint16_t model;
    uint8_t proto;                /* 1 or 2 */
    const char *name;
    uint16_t addr_torque_enable;  /* 1 byte */
    uint16_t addr_goal_position;  /* goal_bytes */
    uint8_t goal_bytes;
    uint16_t addr_present;        /* first byte of the block read each tick */
    uint8_t present_bytes;        /* length of that block */
    uint8_t off_load, off_velocity, off_position;   /* offsets inside the block */
    uint8_t velocity_bytes, position_bytes;
    bool velocity_sign_bit10;     /* AX: bits 0-9 magnitude, bit 10 = clockwise (negative) */
    bool load_sign_bit10;         /* AX Present Load, 0..2047: bits 0-9 magnitude, bit 10 =
                                     clockwise (negative); X series: two's complement */
    int64_t rad_per_tick_q32;     /* radians per position tick, * 2^32 */
    int64_t ticks_per_rad_q16;    /* position ticks per radian, * 2^16 */
    int64_t rad_s_per_unit_q32;   /* rad/s per velocity unit, * 2^32 */
    int64_t load_unit_q32;        /* N m per Present Current/Load unit, * 2^32 (the servo's
                                     torque, ours: the stall torque over its register count);
                                     0 if this firmware has no datasheet figure for the model */
    int16_t range_min_ticks;      /* Goal Position range in position control mode: */
    int16_t range_max_ticks;      /* X series 0..4095, AX-12A 0..1023 (the e-manual) */
} nv_servo_model_t;

/* NULL if the model number is not one this firmware knows. */
const nv_servo_model_t *nv_servo_model_find(uint16_t model);

typedef struct nv_servo_joint {
    uint8_t servo_id;
    int8_t direction;             /* +1: servo ticks grow with the joint angle; -1: mirrored */
    uint8_t proto;                /* 1 or 2 */
    uint8_t baud_code;            /* NV_BAUD_* code (the X series Baud Rate register values) */
    uint16_t model;
    int16_t zero_ticks;           /* ticks at joint angle 0 */
    int16_t min_ticks, max_ticks; /* the goal is always clamped to these */
} nv_servo_joint_t;

typedef struct nv_servo_map {
    uint8_t n_joints;
    uint8_t stop_mode;                 /* enum nv_stop_mode */
    q16_t max_speed_rad_s;             /* a goal never moves faster than this */
    q16_t soft_start_speed_rad_s;      /* speed of the move to the gait's initial pose */
    uint16_t bus_fail_limit;           /* consecutive failed reads of one servo -> stop */
    uint16_t watchdog_ms;              /* a tick later than this past its deadline -> stop */
    uint16_t return_delay_us;          /* the servos' Return Delay Time, for timeouts */
    nv_servo_joint_t joint[NV_MAX_JOINTS];
    uint8_t error_joint;               /* nv_servo_map_decode refused this joint (0xFF: none, or
                                          a header field) */
} nv_servo_map_t;

/* Bus bit rate of a baud code: 0 9600, 1 57600, 2 115200, 3 1M, 4 2M, 5 3M, 6 4M, 7 4.5M
 * (the X series Baud Rate register, address 8). 0 if the code is unknown. */
uint32_t nv_servo_baud_bps(uint8_t baud_code);

/* Decode and check a SERVO_MAP_SET payload. On an error returns false and points *why at a
 * static text saying what is wrong and how to fix it, and map->error_joint names the joint
 * (0xFF for a header field); the rest of *map is then unspecified. Every joint's tick limits
 * must lie inside its servo model's Goal Position range (range_min_ticks..range_max_ticks). */
bool nv_servo_map_decode(const uint8_t *p, size_t n, nv_servo_map_t *map, const char **why);
/* The payload for SERVO_MAP_GET (and for storage): returns its length, 0 if cap is too small. */
size_t nv_servo_map_encode(const nv_servo_map_t *map, uint8_t *out, size_t cap);

/* The gait's limits as data (docs/servo_map.md "Limits"): joint j's tick limits must lie
 * inside the gait's joint limits [lo_rad, hi_rad] converted to ticks (nv_servo_rad_to_ticks,
 * one tick of slack either side for the host's outward rounding). Returns the first joint
 * that violates this, or 0xFF if none does; a map and a gait with different joint counts are
 * not compared here (START refuses them). */
uint8_t nv_servo_map_check_gait(const nv_servo_map_t *map, const nv_ctrl_t *gait);

/* --- conversions for joint j (the model must be known: nv_servo_map_decode checks it) --- */
q16_t nv_servo_ticks_to_rad(const nv_servo_joint_t *j, int32_t ticks);
int32_t nv_servo_rad_to_ticks(const nv_servo_joint_t *j, q16_t angle_rad);
q16_t nv_servo_velocity_to_rad_s(const nv_servo_joint_t *j, int32_t raw);
/* The load terminal: load_raw as nv_servo_decode_present gives it (signed) -> N m in Q16,
 * positive when the servo pushes toward growing joint angle. 0 for a model without a load
 * unit (nv_app_start refuses a gait that reads loads on one). */
q16_t nv_servo_load_to_nm(const nv_servo_joint_t *j, int32_t load_raw);
/* The IMU terminals (hal_imu_read: BNO055 Euler angles and gyro rates, 16 LSB per degree or
 * degree per second) in Q16 rad and rad/s: sat((raw * NV_IMU_DEG16_Q32 + 2^15) >> 16), the
 * arithmetic of sim/world/onboard_terminals.py (DEG16_Q32), bit for bit. */
#define NV_IMU_DEG16_Q32 4685083   /* round(pi / 180 / 16 * 2^32) */
q16_t nv_imu_deg16_to_q16(int32_t raw_deg16);
/* Position, velocity and load of one servo from its present block (little-endian, signed as
 * the control table says). Velocity and load come out signed either way: an AX's sign-magnitude
 * values (bit 10 = clockwise) become negative for clockwise, as an X series servo's two's
 * complement ones are, so load_raw -100 is 10 % of the stall torque clockwise on an AX. */
void nv_servo_decode_present(const nv_servo_joint_t *j, const uint8_t *block, int32_t *ticks,
                             int32_t *velocity_raw, int16_t *load_raw);
/* Goal ticks into goal_bytes little-endian bytes. */
void nv_servo_encode_goal(const nv_servo_joint_t *j, int32_t ticks, uint8_t *out);

#endif /* NV_SERVO_MAP_H */
