/* esp_task_wdt.h (mock) - ESP-IDF 4's task watchdog calls; mock_arduino.cpp records them. */
#ifndef NV_MOCK_ESP_TASK_WDT_H
#define NV_MOCK_ESP_TASK_WDT_H
#include <stdint.h>
typedef int esp_err_t;
#define ESP_OK 0
esp_err_t esp_task_wdt_init(uint32_t timeout_s, bool panic);
esp_err_t esp_task_wdt_add(void *task);
esp_err_t esp_task_wdt_delete(void *task);
esp_err_t esp_task_wdt_reset(void);
#endif
