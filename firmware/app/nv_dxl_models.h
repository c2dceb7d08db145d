/* nv_dxl_models.h - GENERATED from host/servo/data/dxl_models.json by tools/gen_dxl_header.py:
 * do not edit. Change the table and run `make dxl-header` (docs/servo_map.md "The DYNAMIXEL
 * table"); `make test` fails while this file and the table disagree.
 *
 * NV_DXL_MODELS initialises nv_servo_model_t (nv_servo_map.h), one model a line: model number,
 * protocol, name, Torque Enable, Goal Position and its bytes, the present block read each tick
 * and its bytes, the offsets of load, velocity and position in it, velocity and position
 * bytes, sign bit 10 of velocity and of load, rad per tick (Q0.32), ticks per rad (Q16.16),
 * rad/s per velocity unit (Q0.32), N m per load unit (Q0.32; 0: no datasheet figure, a gait
 * that reads loads is refused), Goal Position range. */
#ifndef NV_DXL_MODELS_H
#define NV_DXL_MODELS_H

#define NV_DXL_MODELS \
    /* XL330-M288: 4096 counts over 360 deg, 0.229 rev/min a unit */ \
    {1200, 2, "XL330-M288", 64, 116, 4, 126, 10, 0, 2, 6, 4, 4, false, false, 6588397, 42722830, 102996854, 1519308, 0, 4095}, \
    /* XL430-W250: 4096 counts over 360 deg, 0.229 rev/min a unit */ \
    {1060, 2, "XL430-W250", 64, 116, 4, 126, 10, 0, 2, 6, 4, 4, false, false, 6588397, 42722830, 102996854, 6012954, 0, 4095}, \
    /* AX-12A: 1024 counts over 300 deg, 0.111 rev/min a unit */ \
    {12, 1, "AX-12A", 24, 30, 2, 36, 6, 4, 2, 0, 2, 2, true, true, 21961324, 12816849, 49924240, 6297606, 0, 1023}, \
    /* XM430-W350: 4096 counts over 360 deg, 0.229 rev/min a unit */ \
    {1020, 2, "XM430-W350", 64, 116, 4, 126, 10, 0, 2, 6, 4, 4, false, false, 6588397, 42722830, 102996854, 0, 0, 4095}, \
    /* XM430-W210: 4096 counts over 360 deg, 0.229 rev/min a unit */ \
    {1030, 2, "XM430-W210", 64, 116, 4, 126, 10, 0, 2, 6, 4, 4, false, false, 6588397, 42722830, 102996854, 0, 0, 4095}, \
    /* XL330-M077: 4096 counts over 360 deg, 0.229 rev/min a unit */ \
    {1190, 2, "XL330-M077", 64, 116, 4, 126, 10, 0, 2, 6, 4, 4, false, false, 6588397, 42722830, 102996854, 0, 0, 4095}, \

/* The model numbers above, for error texts. */
#define NV_DXL_MODEL_NUMBERS_TEXT "12, 1020, 1030, 1060, 1190, 1200"

/* The servo map's baud codes: the X series Baud Rate register values, bit/s by code. */
#define NV_DXL_BAUD_BPS {9600u, 57600u, 115200u, 1000000u, 2000000u, 3000000u, 4000000u, 4500000u}

#endif /* NV_DXL_MODELS_H */
