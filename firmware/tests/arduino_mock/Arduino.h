/* Arduino.h (mock) - the slice of the Arduino APIs that firmware/hal/arduino uses, as this
 * project models them (signatures from the Teensy 4 core and arduino-esp32 2.x/3.x), for
 * `make arduino-check`:
 *   - g++ -fsyntax-only of the port against these declarations, once per board define;
 *   - test_hal_arduino.cpp: the port linked with mock_arduino.cpp (a simulated UART that can
 *     echo, a USB serial with a given room, LittleFS files and NVS in memory, a clock the test owns)
 *     for the Teensy and ESP32 defines.
 * It proves the port matches the APIs as modelled here and behaves on that model. The real
 * builds are `make boards` (OpenRB-150, Teensy 4.1, against the vendors' cores) and PlatformIO;
 * the ESP32 is only checked here (no Xtensa toolchain on the build machines). */
#ifndef NV_MOCK_ARDUINO_H
#define NV_MOCK_ARDUINO_H

#include <stddef.h>
#include <stdint.h>

#define HIGH 0x1
#define LOW 0x0
#define INPUT 0x0
#define OUTPUT 0x1

unsigned long micros(void);
unsigned long millis(void);
void yield(void);
void pinMode(uint32_t pin, uint32_t mode);
void digitalWrite(uint32_t pin, uint32_t value);

class Print {
public:
    virtual ~Print() {}
    virtual size_t write(uint8_t b) = 0;
    virtual size_t write(const uint8_t *buf, size_t n);
    virtual int availableForWrite();
};

class Stream : public Print {
public:
    virtual int available() = 0;
    virtual int read() = 0;
    virtual int peek() = 0;
    virtual void flush() = 0;
};

#if defined(NV_BOARD_TEENSY41)
/* Teensy 4 core: HardwareSerial.h format bits, usb_serial_class, IntervalTimer, imxrt.h */
#define LED_BUILTIN 13
#define SERIAL_8N1 0x00
#define SERIAL_HALF_DUPLEX 0x200
class HardwareSerial : public Stream {
public:
    void begin(uint32_t baud, uint16_t format = 0);
    void addMemoryForRead(void *buffer, size_t length);
    void transmitterEnable(uint8_t pin);
    int available() override;
    int read() override;
    int peek() override;
    void flush() override;
    size_t write(uint8_t b) override;
    using Print::write;
};
extern HardwareSerial Serial1;
class usb_serial_class : public Stream {
public:
    void begin(long baud);
    int available() override;
    int read() override;
    int peek() override;
    void flush() override;
    int availableForWrite() override;
    size_t write(uint8_t b) override;
    size_t write(const uint8_t *buf, size_t n) override;
};
extern usb_serial_class Serial;
class IntervalTimer {
public:
    bool begin(void (*fn)(), unsigned long period_us);
    void end();
};
/* imxrt.h's SCB_AIRCR is a volatile register; here a write is recorded (mock_arduino.cpp) */
struct nv_mock_reg {
    nv_mock_reg &operator=(uint32_t v);
};
extern nv_mock_reg SCB_AIRCR_reg;
#define SCB_AIRCR SCB_AIRCR_reg
/* imxrt.h WDOG1 and its clock gate; WSR counts services (0x5555 then 0xAAAA) */
struct nv_mock_wsr {
    nv_mock_wsr &operator=(uint16_t v);
    uint16_t last = 0;
    int services = 0;
};
extern uint16_t WDOG1_WCR, WDOG1_WMCR;
extern uint32_t CCM_CCGR3;
extern nv_mock_wsr WDOG1_WSR;
#define CCM_CCGR_ON 3
#define CCM_CCGR3_WDOG1(n) ((uint32_t)(((n) & 0x03) << 16))
#define WDOG_WCR_WDE ((uint16_t)(1 << 2))
#define WDOG_WCR_SRS ((uint16_t)(1 << 4))
#define WDOG_WCR_WDA ((uint16_t)(1 << 5))
#define WDOG_WCR_WT(n) ((uint16_t)(((n) & 0xFF) << 8))

#elif defined(NV_BOARD_ESP32)
/* arduino-esp32: HardwareSerial(uart_nr), begin(baud, config, rxPin, txPin) */
#define LED_BUILTIN 2
#define SERIAL_8N1 0x800001c
class HardwareSerial : public Stream {
public:
    explicit HardwareSerial(int uart_nr);
    void begin(unsigned long baud, uint32_t config = SERIAL_8N1, int8_t rxPin = -1, int8_t txPin = -1,
               bool invert = false, unsigned long timeout_ms = 20000UL, uint8_t rxfifo_full_thrhd = 112);
    void updateBaudRate(unsigned long baud);
    size_t setRxBufferSize(size_t size);
    int available() override;
    int read() override;
    int peek() override;
    void flush() override;
    int availableForWrite() override;
    size_t write(uint8_t b) override;
    size_t write(const uint8_t *buf, size_t n) override;
};
extern HardwareSerial Serial;

/* The OpenRB-150 has no mock: `make boards` builds it against ROBOTIS' own core. */
#endif

#endif /* NV_MOCK_ARDUINO_H */
