/* mock_arduino.cpp - behaviour behind the mock Arduino API (Arduino.h here), for
 * test_hal_arduino.cpp. Only what the port's behaviour depends on is modelled: a UART that
 * queues received bytes and can echo what it sends, a USB serial with a settable room, the
 * Teensy LittleFS files and ESP32 NVS in memory, the chips' watchdog registers, a clock that advances on every read. */
#include "Arduino.h"

#include <map>
#include <string>
#include <stdlib.h>
#include <string.h>

#include "hal_arduino.h"
#include "mock_control.h"

mock_uart mock_bus, mock_link;
int mock_link_room = 1 << 20;
uint32_t mock_now_us, mock_step_us = 1;
int mock_pin_level[64];
int mock_nvs_puts;
void (*mock_timer_fn)();
jmp_buf mock_reset_jump;
bool mock_reset_armed;

static void mock_board_reset(void)
{
    if (mock_reset_armed) longjmp(mock_reset_jump, 1);
    abort();
}

unsigned long micros(void)
{
    uint32_t t = mock_now_us;
    mock_now_us += mock_step_us;
    return t;
}
unsigned long millis(void) { return micros() / 1000u; }
void yield(void) {}
void pinMode(uint32_t pin, uint32_t mode)
{
    (void)pin;
    (void)mode;
}
void digitalWrite(uint32_t pin, uint32_t value)
{
    if (pin < 64) mock_pin_level[pin] = (int)value;
}

size_t Print::write(const uint8_t *buf, size_t n)
{
    size_t k = 0;
    while (k < n && write(buf[k]) == 1) k++;
    return k;
}
int Print::availableForWrite() { return 0; }

static int uart_read(mock_uart &u)
{
    if (u.rx.empty()) return -1;
    int c = u.rx.front();
    u.rx.erase(u.rx.begin());
    return c;
}
static size_t uart_send(mock_uart &u, uint8_t b, int dir_pin)
{
    u.wire.push_back(b);
    u.dir_at_byte.push_back(dir_pin >= 0 ? mock_pin_level[dir_pin] : -1);
    if (u.echo) u.rx.push_back(b);
    return 1;
}

#if defined(NV_BOARD_TEENSY41)
HardwareSerial Serial1;
usb_serial_class Serial;
nv_mock_reg SCB_AIRCR_reg;
nv_mock_reg &nv_mock_reg::operator=(uint32_t v)
{
    if (v == 0x05FA0004u) mock_board_reset();
    return *this;
}
void HardwareSerial::begin(uint32_t baud, uint16_t format)
{
    mock_bus.baud = baud;
    mock_bus.format = format;
    mock_bus.begins++;
}
void HardwareSerial::addMemoryForRead(void *buffer, size_t length)
{
    (void)buffer;
    (void)length;
}
void HardwareSerial::transmitterEnable(uint8_t pin) { mock_bus.dir_pin = pin; }
int HardwareSerial::available() { return (int)mock_bus.rx.size(); }
int HardwareSerial::read() { return uart_read(mock_bus); }
int HardwareSerial::peek() { return mock_bus.rx.empty() ? -1 : mock_bus.rx.front(); }
void HardwareSerial::flush() {}
size_t HardwareSerial::write(uint8_t b) { return uart_send(mock_bus, b, -1); }

void usb_serial_class::begin(long baud) { mock_link.baud = (uint32_t)baud; }
int usb_serial_class::available() { return (int)mock_link.rx.size(); }
int usb_serial_class::read() { return uart_read(mock_link); }
int usb_serial_class::peek() { return mock_link.rx.empty() ? -1 : mock_link.rx.front(); }
void usb_serial_class::flush() {}
int usb_serial_class::availableForWrite() { return mock_link_room; }
size_t usb_serial_class::write(uint8_t b) { return uart_send(mock_link, b, -1); }
size_t usb_serial_class::write(const uint8_t *buf, size_t n) { return Print::write(buf, n); }

bool IntervalTimer::begin(void (*fn)(), unsigned long period_us)
{
    (void)period_us;
    mock_timer_fn = fn;
    return true;
}
void IntervalTimer::end() { mock_timer_fn = nullptr; }

uint16_t WDOG1_WCR, WDOG1_WMCR;
uint32_t CCM_CCGR3;
nv_mock_wsr WDOG1_WSR;
nv_mock_wsr &nv_mock_wsr::operator=(uint16_t v)
{
    if (last == 0x5555u && v == 0xAAAAu) services++;
    last = v;
    return *this;
}

#include "LittleFS.h"
static std::map<std::string, std::vector<uint8_t>> lfs_files;
static bool lfs_mounted;
bool LittleFS_Program::begin(uint32_t size)
{
    lfs_mounted = size >= 65536u;
    return lfs_mounted;
}
File LittleFS_Program::open(const char *path, uint8_t mode)
{
    if (!lfs_mounted) return File();
    if (mode == FILE_READ && lfs_files.find(path) == lfs_files.end()) return File();
    lfs_files[path];   /* a write mode creates it */
    return File(path, mode);
}
uint64_t File::size() { return lfs_files[name_].size(); }
bool File::seek(uint64_t pos, int mode)
{
    if (mode != SeekSet || pos > lfs_files[name_].size()) return false;
    pos_ = pos;
    positioned_ = true;
    return true;
}
size_t File::read(void *buf, size_t n)
{
    std::vector<uint8_t> &d = lfs_files[name_];
    size_t k = pos_ >= d.size() ? 0 : (d.size() - pos_ < n ? (size_t)(d.size() - pos_) : n);
    memcpy(buf, d.data() + pos_, k);
    pos_ += k;
    return k;
}
size_t File::write(const void *buf, size_t n)
{
    if (mode_ == FILE_READ) return 0;
    std::vector<uint8_t> &d = lfs_files[name_];
    if (mode_ == FILE_WRITE && !positioned_) pos_ = d.size();   /* FILE_WRITE appends */
    if (d.size() < pos_ + n) d.resize(pos_ + n);
    memcpy(d.data() + pos_, buf, n);
    pos_ += n;
    return n;
}
void File::close() { open_ = false; }

void mock_reset_world(void)
{
    mock_bus = mock_uart();
    mock_link = mock_uart();
    lfs_files.clear();
    lfs_mounted = false;
    WDOG1_WCR = 0;
    WDOG1_WSR = nv_mock_wsr();
}

#elif defined(NV_BOARD_ESP32)
HardwareSerial Serial(0);
static const int esp32_dir_pin = NV_ESP32_BUS_DIR_PIN;
static mock_uart &uart_of(int nr) { return nr == 0 ? mock_link : mock_bus; }
/* HardwareSerial objects are static in the port: keep their UART numbers beside them */
static std::map<const HardwareSerial *, int> &uart_nrs()
{
    static std::map<const HardwareSerial *, int> m;
    return m;
}
HardwareSerial::HardwareSerial(int uart_nr) { uart_nrs()[this] = uart_nr; }
static int uart_nr_of(const HardwareSerial *s) { return uart_nrs()[s]; }
void HardwareSerial::begin(unsigned long baud, uint32_t config, int8_t rxPin, int8_t txPin, bool invert,
                           unsigned long timeout_ms, uint8_t rxfifo_full_thrhd)
{
    (void)rxPin;
    (void)txPin;
    (void)invert;
    (void)timeout_ms;
    (void)rxfifo_full_thrhd;
    mock_uart &u = uart_of(uart_nr_of(this));
    u.baud = (uint32_t)baud;
    u.format = config;
    u.begins++;
}
void HardwareSerial::updateBaudRate(unsigned long baud) { uart_of(uart_nr_of(this)).baud = (uint32_t)baud; }
size_t HardwareSerial::setRxBufferSize(size_t size) { return size; }
int HardwareSerial::available() { return (int)uart_of(uart_nr_of(this)).rx.size(); }
int HardwareSerial::read() { return uart_read(uart_of(uart_nr_of(this))); }
int HardwareSerial::peek()
{
    mock_uart &u = uart_of(uart_nr_of(this));
    return u.rx.empty() ? -1 : u.rx.front();
}
void HardwareSerial::flush() {}
int HardwareSerial::availableForWrite() { return uart_nr_of(this) == 0 ? mock_link_room : 128; }
size_t HardwareSerial::write(uint8_t b)
{
    int nr = uart_nr_of(this);
    return uart_send(uart_of(nr), b, nr == 0 ? -1 : esp32_dir_pin);
}
size_t HardwareSerial::write(const uint8_t *buf, size_t n) { return Print::write(buf, n); }

uint32_t mock_twdt_timeout_s;
bool mock_twdt_added;
int mock_twdt_resets;
#include "esp_task_wdt.h"
esp_err_t esp_task_wdt_init(uint32_t timeout_s, bool panic)
{
    mock_twdt_timeout_s = panic ? timeout_s : 0;
    return ESP_OK;
}
esp_err_t esp_task_wdt_add(void *task)
{
    (void)task;
    mock_twdt_added = true;
    return ESP_OK;
}
esp_err_t esp_task_wdt_delete(void *task)
{
    (void)task;
    mock_twdt_added = false;
    return ESP_OK;
}
esp_err_t esp_task_wdt_reset(void)
{
    mock_twdt_resets++;
    return ESP_OK;
}

void esp_restart(void)
{
    mock_board_reset();
    abort();
}

#include "Preferences.h"
static std::map<std::string, std::vector<uint8_t>> nvs;
bool Preferences::begin(const char *name, bool readOnly, const char *partition_label)
{
    (void)name;
    (void)readOnly;
    (void)partition_label;
    return true;
}
size_t Preferences::putBytes(const char *key, const void *value, size_t len)
{
    mock_nvs_puts++;
    const uint8_t *p = (const uint8_t *)value;
    nvs[key] = std::vector<uint8_t>(p, p + len);
    return len;
}
/* arduino-esp32: 0 for a missing key or a buffer shorter than the blob, else the blob size */
size_t Preferences::getBytes(const char *key, void *buf, size_t maxLen)
{
    auto it = nvs.find(key);
    if (it == nvs.end() || it->second.size() > maxLen) return 0;
    memcpy(buf, it->second.data(), it->second.size());
    return it->second.size();
}

void mock_reset_world(void)
{
    mock_bus = mock_uart();
    mock_link = mock_uart();
    nvs.clear();
    mock_nvs_puts = 0;
}
#endif
