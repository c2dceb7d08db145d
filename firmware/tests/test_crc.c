#include <string.h>

#include "nv_crc.h"
#include "nv_test.h"

int main(void)
{
    const uint8_t check[] = "123456789";
    NV_CHECK_EQ_INT(nv_crc32(0, check, 9), 0xCBF43926u);
    NV_CHECK_EQ_INT(nv_crc16_dxl(0, check, 9), 0xFEE8u);
    /* chaining gives the same as one call */
    NV_CHECK_EQ_INT(nv_crc32(nv_crc32(0, check, 4), check + 4, 5), 0xCBF43926u);
    NV_CHECK_EQ_INT(nv_crc16_dxl(nv_crc16_dxl(0, check, 4), check + 4, 5), 0xFEE8u);
    /* docs/field_notes.md vector: ping of ID 1 is FF FF FD 00 01 03 00 01 19 4E (CRC low byte first) */
    const uint8_t ping[] = {0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01};
    NV_CHECK_EQ_INT(nv_crc16_dxl(0, ping, sizeof ping), 0x4E19u);
    return nv_test_summary("test_crc");
}
