/* Wire.h - the Arduino Wire (I2C master) API as hal_arduino.cpp uses it for the BNO055, for the
 * syntax checks of make arduino-check. The methods are the cores' (Teensy, ESP32, SAMD
 * ArduinoCore): begin, setClock, beginTransmission, write, endTransmission (0 = ACK, 2 = NACK on
 * the address), requestFrom (bytes received), available, read. This stub models a bus with no
 * device on it: every transmission is NACKed and nothing is received. */
#ifndef NV_MOCK_WIRE_H
#define NV_MOCK_WIRE_H

#include <stddef.h>
#include <stdint.h>

class TwoWire {
public:
    void begin(void) {}
    void setClock(uint32_t hz) { (void)hz; }
    void beginTransmission(uint8_t address) { (void)address; }
    size_t write(uint8_t b) { (void)b; return 1; }
    uint8_t endTransmission(bool stop = true) { (void)stop; return 2; }
    uint8_t requestFrom(uint8_t address, uint8_t quantity) { (void)address; (void)quantity; return 0; }
    int available(void) { return 0; }
    int read(void) { return -1; }
};

static TwoWire Wire;

#endif /* NV_MOCK_WIRE_H */
