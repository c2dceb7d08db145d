/* LittleFS.h (mock) - PJRC's LittleFS_Program and the Teensy FS.h File, as firmware/hal/arduino
 * uses them: files in memory (mock_arduino.cpp), kept over a mock board reset like flash. */
#ifndef NV_MOCK_LITTLEFS_H
#define NV_MOCK_LITTLEFS_H
#include <stddef.h>
#include <stdint.h>

#include <string>

#define FILE_READ  0
#define FILE_WRITE 1
#define FILE_WRITE_BEGIN 2
enum SeekMode { SeekSet = 0, SeekCur = 1, SeekEnd = 2 };

class File {
public:
    File() = default;
    File(const std::string &name, uint8_t mode) : name_(name), mode_(mode), open_(true) {}
    explicit operator bool() const { return open_; }
    uint64_t size();
    bool seek(uint64_t pos, int mode);
    size_t read(void *buf, size_t n);
    size_t write(const void *buf, size_t n);
    void close();
private:
    std::string name_;
    uint8_t mode_ = FILE_READ;
    bool open_ = false;
    uint64_t pos_ = 0;
    bool positioned_ = false;
};

class LittleFS_Program {
public:
    bool begin(uint32_t size);
    File open(const char *path, uint8_t mode = FILE_READ);
};
#endif
