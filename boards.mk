# boards.mk - the firmware built for real boards against the vendors' own Arduino cores
# (included by the Makefile; `make boards`, run by `make test`). docs/boards/<board>.md.
#
# The cores are build inputs, like a system package: this file points the compiler at them and
# never copies them. Every location is a make variable. The defaults take, in order, an install
# of the same core by arduino-cli / Arduino IDE 2 (~/.arduino15), by PlatformIO
# (~/.platformio), and else $(NV_VENDOR), whose default ../shared/vendor sits beside the
# repository on the build machines. Override any of them on the command line:
#   make boards NV_VENDOR=/opt/cores
#   make boards OPENRB_CORE=~/.arduino15/packages/OpenRB-150/hardware/samd/0.2.1
# Everything is written under $(BUILD)/boards/<board>/ (the cores may be read-only).
#
# Flags, defines and link lines are those of each vendor's platform.txt / boards.txt (OpenRB-150)
# and Makefile (Teensy 4), with the project's own sources at -Wall -Wextra -Werror on top; the
# vendors' sources build with their own warning level (-w in platform.txt). ESP32 is not built
# here: Debian has no Xtensa toolchain (docs/boards/esp32.md).

NV_VENDOR ?= ../shared/vendor
ARM_CXX     ?= arm-none-eabi-g++
ARM_OBJCOPY ?= arm-none-eabi-objcopy
newest_dir = $(lastword $(sort $(wildcard $(1))))

# --- ROBOTIS OpenRB-150 (SAMD21G18A, Cortex-M0+) --------------------------------------------
# arduino-cli: the OpenRB-150 board package (core OpenRB-150:samd) and Arduino's CMSIS tools.
OPENRB_CORE ?= $(or $(call newest_dir,$(HOME)/.arduino15/packages/OpenRB-150/hardware/samd/*),$(NV_VENDOR)/openrb150-core)
# the folder holding CMSIS/Device/ATMEL (sam.h, samd21/)
CMSIS_ATMEL ?= $(or $(call newest_dir,$(HOME)/.arduino15/packages/arduino/tools/CMSIS-Atmel/*),$(call newest_dir,$(HOME)/.platformio/packages/framework-cmsis-atmel),$(NV_VENDOR)/cmsis-atmel/CMSIS-Atmel)
# the folder holding core_cm0plus.h and cmsis_gcc.h
CMSIS_CORE  ?= $(or $(call newest_dir,$(HOME)/.arduino15/packages/arduino/tools/CMSIS/*/CMSIS/Include),$(call newest_dir,$(HOME)/.platformio/packages/framework-cmsis/CMSIS/Include),$(NV_VENDOR)/cmsis5-core/Include)

OB := $(BUILD)/boards/openrb150
OPENRB_VARIANT := $(OPENRB_CORE)/variants/OpenRB-150
# boards.txt OpenRB-150.build.*: mcu, f_cpu, board, common/extra flags, usb_flags
OPENRB_DEFS := -mcpu=cortex-m0plus -mthumb -DF_CPU=48000000L -DARDUINO=10819 -DARDUINO_OpenRB \
    -DARDUINO_ARCH_SAMD -D__OPENRB_150__ -DUSE_ARDUINO_MKR_PIN_LAYOUT -D__SAMD21G18A__ \
    -DUSB_VID=0x2F5D -DUSB_PID=0x2202 -DUSBCON '-DUSB_MANUFACTURER="ROBOTIS"' '-DUSB_PRODUCT="OpenRB-150"'
OPENRB_INC := -isystem $(OPENRB_CORE)/cores/arduino -isystem $(OPENRB_CORE)/cores/arduino/api/deprecated \
    -isystem $(OPENRB_CORE)/cores/arduino/api/deprecated-avr-comp -isystem $(OPENRB_VARIANT) \
    -isystem $(CMSIS_CORE) -isystem $(CMSIS_ATMEL)/CMSIS/Device/ATMEL -isystem $(OPENRB_CORE)/libraries/Wire
# platform.txt compiler.c.flags / compiler.cpp.flags (-Os, the default optimization_flags)
OPENRB_CFLAGS   := -c -g -Os -std=gnu11 -ffunction-sections -fdata-sections -nostdlib \
    --param max-inline-insns-single=500 -MMD $(OPENRB_DEFS) $(OPENRB_INC)
OPENRB_CXXFLAGS := -c -g -Os -std=gnu++11 -ffunction-sections -fdata-sections -fno-threadsafe-statics \
    -nostdlib --param max-inline-insns-single=500 -fno-rtti -fno-exceptions -MMD $(OPENRB_DEFS) $(OPENRB_INC)
OPENRB_SFLAGS   := -c -g -x assembler-with-cpp -MMD $(OPENRB_DEFS) $(OPENRB_INC)
# recipe.c.combine.pattern, with compiler.ldflags
OPENRB_LDFLAGS := -Os -Wl,--gc-sections -mcpu=cortex-m0plus -mthumb \
    -T$(OPENRB_VARIANT)/linker_scripts/gcc/flash_with_bootloader.ld -Wl,-Map,$(OB)/nervo.map \
    --specs=nano.specs --specs=nosys.specs -Wl,--cref -Wl,--check-sections \
    -Wl,--unresolved-symbols=report-all -Wl,--warn-common -Wl,--warn-section-align
# the project's numbers for this board (hal_arduino.h, nv_app.h; docs/boards/openrb150.md)
OPENRB_NV := -DNV_BOARD_OPENRB150 -DNV_MAX_JOINTS=12u -DNV_APP_MAX_IMAGE=3072u -DNV_APP_TXQ_BYTES=1024u \
    -DNV_BUS_RXQ_BYTES=256u $(NV_OPENRB_FLAGS)

OPENRB_VSRC := $(sort $(patsubst $(OPENRB_CORE)/%,%,\
    $(wildcard $(OPENRB_CORE)/cores/arduino/*.c $(OPENRB_CORE)/cores/arduino/*.cpp \
               $(OPENRB_CORE)/cores/arduino/*.S $(OPENRB_CORE)/cores/arduino/USB/*.c \
               $(OPENRB_CORE)/cores/arduino/USB/*.cpp $(OPENRB_CORE)/cores/arduino/api/*.cpp \
               $(OPENRB_VARIANT)/variant.cpp $(OPENRB_CORE)/libraries/Wire/Wire.cpp)))
OPENRB_VOBJ := $(patsubst %,$(OB)/vendor/%.o,$(OPENRB_VSRC))

$(OB)/vendor/%.c.o: $(OPENRB_CORE)/%.c
	@mkdir -p $(dir $@)
	@$(ARM_CC) $(OPENRB_CFLAGS) -w -o $@ $<
$(OB)/vendor/%.cpp.o: $(OPENRB_CORE)/%.cpp
	@mkdir -p $(dir $@)
	@$(ARM_CXX) $(OPENRB_CXXFLAGS) -w -o $@ $<
$(OB)/vendor/%.S.o: $(OPENRB_CORE)/%.S
	@mkdir -p $(dir $@)
	@$(ARM_CC) $(OPENRB_SFLAGS) -o $@ $<

# the project's sources: core, app, Arduino port, at the project's warning level
BOARD_SRC := $(CORE_SRC) $(APP_SRC) $(ARDUINO_SRC)
BOARD_NV_INC := -Ifirmware/core -Ifirmware/hal -Ifirmware/app -Ifirmware/hal/arduino
BOARD_WARN := $(WARN)
OPENRB_OBJ := $(patsubst firmware/%,$(OB)/nervo/%.o,$(BOARD_SRC))
$(OB)/nervo/%.c.o: firmware/%.c $(CORE_HDR) $(APP_HDR)
	@mkdir -p $(dir $@)
	@echo "  CC    $@"
	@$(ARM_CC) $(OPENRB_CFLAGS) -std=gnu11 $(BOARD_WARN) -fstack-usage $(OPENRB_NV) $(BOARD_NV_INC) -o $@ $<
$(OB)/nervo/%.cpp.o: firmware/%.cpp $(CORE_HDR) $(APP_HDR) $(wildcard firmware/hal/arduino/*.h)
	@mkdir -p $(dir $@)
	@echo "  CXX   $@"
	@$(ARM_CXX) $(OPENRB_CXXFLAGS) $(BOARD_WARN) -fstack-usage $(OPENRB_NV) $(BOARD_NV_INC) -o $@ $<

$(OB)/nervo.elf: $(OPENRB_OBJ) $(OPENRB_VOBJ) | check-arm-toolchain
	@echo "  LD    $@"
	@$(ARM_CXX) $(OPENRB_LDFLAGS) -o $@ $(OPENRB_OBJ) $(OPENRB_VOBJ) -Wl,--start-group -lm -Wl,--end-group
$(OB)/nervo.bin: $(OB)/nervo.elf
	$(ARM_OBJCOPY) -O binary $< $@
$(OB)/nervo.hex: $(OB)/nervo.elf
	$(ARM_OBJCOPY) -O ihex -R .eeprom $< $@

# --- PJRC Teensy 4.1 (i.MX RT1062, Cortex-M7) ------------------------------------------------
# arduino-cli: core teensy:avr; PlatformIO: framework-arduinoteensy.
TEENSY4_CORE ?= $(or $(call newest_dir,$(HOME)/.arduino15/packages/teensy/hardware/avr/*/cores/teensy4),$(wildcard $(HOME)/.platformio/packages/framework-arduinoteensy/cores/teensy4),$(NV_VENDOR)/teensy4-core/teensy4)
TEENSY4_LIBS ?= $(or $(call newest_dir,$(HOME)/.arduino15/packages/teensy/hardware/avr/*/libraries),$(wildcard $(HOME)/.platformio/packages/framework-arduinoteensy/libraries),$(NV_VENDOR)/teensy4-core/libraries)

TB := $(BUILD)/boards/teensy41
# teensy4/Makefile: CPUOPTIONS, OPTIONS (Teensy 4.1 lines), CPPFLAGS, CXXFLAGS, LDFLAGS
TEENSY_DEFS := -mcpu=cortex-m7 -mfloat-abi=hard -mfpu=fpv5-d16 -mthumb -DF_CPU=600000000 \
    -DUSB_SERIAL -DLAYOUT_US_ENGLISH -D__IMXRT1062__ -DARDUINO=10813 -DTEENSYDUINO=159 -DARDUINO_TEENSY41
# -isystem: the vendors' headers keep their own warnings out of the project's -Werror
TEENSY_INC := -isystem $(TEENSY4_CORE) -isystem $(TEENSY4_LIBS)/LittleFS/src -isystem $(TEENSY4_LIBS)/SPI
TEENSY_CFLAGS   := -c -g -O2 -MMD -ffunction-sections -fdata-sections $(TEENSY_DEFS) $(TEENSY_INC)
TEENSY_CXXFLAGS := $(TEENSY_CFLAGS) -std=gnu++17 -felide-constructors -fno-exceptions -fpermissive \
    -fno-rtti -Wno-error=narrowing
TEENSY_LDFLAGS := -Os -Wl,--gc-sections,--relax -mcpu=cortex-m7 -mfloat-abi=hard -mfpu=fpv5-d16 \
    -mthumb -T$(TEENSY4_CORE)/imxrt1062_t41.ld -Wl,-Map,$(TB)/nervo.map
TEENSY_NV := -DNV_BOARD_TEENSY41 $(NV_TEENSY_FLAGS)

# the core, LittleFS (the gait storage, on program flash) and SPI, which LittleFS includes
TEENSY_VSRC := $(sort $(patsubst $(TEENSY4_CORE)/%,core/%,\
    $(wildcard $(TEENSY4_CORE)/*.c $(TEENSY4_CORE)/*.cpp $(TEENSY4_CORE)/*.S)) \
    $(patsubst $(TEENSY4_LIBS)/%,libraries/%,$(wildcard $(TEENSY4_LIBS)/LittleFS/src/*.cpp \
        $(TEENSY4_LIBS)/LittleFS/src/littlefs/*.c $(TEENSY4_LIBS)/SPI/SPI.cpp)))
TEENSY_VOBJ := $(patsubst %,$(TB)/vendor/%.o,$(TEENSY_VSRC))

$(TB)/vendor/core/%.c.o: $(TEENSY4_CORE)/%.c
	@mkdir -p $(dir $@)
	@$(ARM_CC) $(TEENSY_CFLAGS) -w -o $@ $<
$(TB)/vendor/core/%.cpp.o: $(TEENSY4_CORE)/%.cpp
	@mkdir -p $(dir $@)
	@$(ARM_CXX) $(TEENSY_CXXFLAGS) -w -o $@ $<
$(TB)/vendor/core/%.S.o: $(TEENSY4_CORE)/%.S
	@mkdir -p $(dir $@)
	@$(ARM_CC) $(TEENSY_CFLAGS) -x assembler-with-cpp -o $@ $<
$(TB)/vendor/libraries/%.c.o: $(TEENSY4_LIBS)/%.c
	@mkdir -p $(dir $@)
	@$(ARM_CC) $(TEENSY_CFLAGS) -w -o $@ $<
$(TB)/vendor/libraries/%.cpp.o: $(TEENSY4_LIBS)/%.cpp
	@mkdir -p $(dir $@)
	@$(ARM_CXX) $(TEENSY_CXXFLAGS) -w -o $@ $<

TEENSY_OBJ := $(patsubst firmware/%,$(TB)/nervo/%.o,$(BOARD_SRC))
$(TB)/nervo/%.c.o: firmware/%.c $(CORE_HDR) $(APP_HDR)
	@mkdir -p $(dir $@)
	@echo "  CC    $@"
	@$(ARM_CC) $(TEENSY_CFLAGS) -std=gnu11 $(BOARD_WARN) -fstack-usage $(TEENSY_NV) $(BOARD_NV_INC) -o $@ $<
$(TB)/nervo/%.cpp.o: firmware/%.cpp $(CORE_HDR) $(APP_HDR) $(wildcard firmware/hal/arduino/*.h)
	@mkdir -p $(dir $@)
	@echo "  CXX   $@"
	@$(ARM_CXX) $(TEENSY_CXXFLAGS) $(BOARD_WARN) -fstack-usage $(TEENSY_NV) $(BOARD_NV_INC) -o $@ $<

$(TB)/nervo.elf: $(TEENSY_OBJ) $(TEENSY_VOBJ) | check-arm-toolchain
	@echo "  LD    $@"
	@$(ARM_CXX) $(TEENSY_LDFLAGS) -o $@ $(TEENSY_OBJ) $(TEENSY_VOBJ) -lm -lstdc++
$(TB)/nervo.hex: $(TB)/nervo.elf
	$(ARM_OBJCOPY) -O ihex -R .eeprom $< $@

-include $(shell find $(BUILD)/boards -name '*.d' 2>/dev/null)

# --- the targets ------------------------------------------------------------------------------
.PHONY: boards board-openrb150 board-teensy41 check-board-cores

check-board-cores:
	@for d in $(OPENRB_CORE)/cores/arduino $(CMSIS_ATMEL)/CMSIS/Device/ATMEL $(CMSIS_CORE) \
	          $(TEENSY4_CORE) $(TEENSY4_LIBS)/LittleFS; do \
	  test -d $$d || { echo "error: board core folder $$d not found. Install the cores (docs/boards/openrb150.md, teensy41.md) or give NV_VENDOR=DIR, OPENRB_CORE=, CMSIS_ATMEL=, CMSIS_CORE=, TEENSY4_CORE=, TEENSY4_LIBS="; exit 1; }; \
	done
	@$(ARM_CXX) -print-file-name=libstdc++.a | grep -q / || { echo "error: $(ARM_CXX) has no libstdc++. Install it with: apt-get install -y libstdc++-arm-none-eabi-newlib"; exit 1; }

board-openrb150: check-board-cores $(OB)/nervo.bin $(OB)/nervo.hex
board-teensy41: check-board-cores $(TB)/nervo.hex

# Each image's sections, and the RAM checks from the linked ELFs. The SAMD21's stack is what
# .data and .bss leave of its 32 KB (its linker script reserves none): at least
# NV_OPENRB_MIN_STACK bytes, and the worst case of the call graph (-fstack-usage, tools/
# stack_depth.py) plus the USB stack's heap must fit in it. The Teensy's stack is the rest of
# its DTCM. docs/boards/openrb150.md "RAM and stack".
NV_OPENRB_MIN_STACK ?= 4096
NV_OPENRB_HEAP_RESERVE ?= 512
boards: board-openrb150 board-teensy41
	@$(PYTHON) tools/board_ram.py --elf $(OB)/nervo.elf --name openrb150 --ram-start 0x20000000 \
	    --stack-top __StackTop --ram-end end --min-stack $(NV_OPENRB_MIN_STACK) \
	    --heap-reserve $(NV_OPENRB_HEAP_RESERVE) --su $(OB)/nervo --out $(OB)/ram.json
	@$(PYTHON) tools/board_ram.py --elf $(TB)/nervo.elf --name teensy41 --ram-start 0x20000000 \
	    --stack-top _estack --ram-end _ebss --min-stack 4096 --out $(TB)/ram.json
