# Nervo. `make demo` and `make test` set up everything they need: a venv with the pip
# dependencies, the Python extension built from firmware/core, and the native C builds.
# `make help` lists the targets.

PYTHON    ?= python3
VENV      := .venv
VPY       := $(VENV)/bin/python
NERVO     := $(VENV)/bin/nervo
BUILD     := build
ARM_CC    ?= arm-none-eabi-gcc
ARM_SIZE  ?= arm-none-eabi-size

CORE_SRC  := $(wildcard firmware/core/*.c)
CORE_HDR  := $(wildcard firmware/core/*.h) firmware/hal/hal.h
BIND_SRC  := $(wildcard firmware/bindings/python/*.c)
CTEST_SRC := $(wildcard firmware/tests/test_*.c)
CTEST_BIN := $(patsubst firmware/tests/%.c,$(BUILD)/native/%,$(CTEST_SRC))
# the episode kernel's own C (sim/kernel/): its unit tests run natively with the core's
KTEST_SRC := $(wildcard sim/kernel/tests/test_*.c)
KTEST_BIN := $(patsubst sim/kernel/tests/%.c,$(BUILD)/native/kernel/%,$(KTEST_SRC))

WARN      := -Wall -Wextra -Werror -Wno-missing-field-initializers
NATIVE_CFLAGS := -std=c11 -O1 -g $(WARN) -Ifirmware/core -Ifirmware/hal -Ifirmware/tests \
                 -fsanitize=address,undefined -fno-sanitize-recover=all
ARM_CPUS  := cortex-m0plus cortex-m4 cortex-m7
ARM_CFLAGS := -std=c11 -Os $(WARN) -mthumb -ffreestanding -ffunction-sections -fdata-sections \
              -Ifirmware/core -Ifirmware/hal

.PHONY: system-deps lock results core-rules check-arm-toolchain check-qemu qemu-test help venv ext native ctest cross firmware-size pytest test demo clean dxl-header dxl-header-check

help:
	@echo "make demo           run the demo on the built-in simulated robot"
	@echo "make test           every test: C unit tests (sanitizers), arm builds, pytest"
	@echo "make qemu-test      the C unit tests on a Cortex-M4 under qemu-system-arm"
	@echo "make arduino-pio-check  the Arduino port against a mock API, Unity tests natively"
	@echo "make boards         the OpenRB-150 and Teensy 4.1 firmware against the vendors' cores, RAM check"
	@echo "make firmware-size  text/data/bss of the core for each Cortex-M target"
	@echo "make lock           refresh requirements.lock from pyproject.toml and requirements.in"
	@echo "make results        re-run the shipped gaits' held-out trials, rewrite docs/results.md's table"
	@echo "make clean          remove build products (keeps the venv)"

# --- Debian packages: installed when run as root, else the one apt-get line to run --------
# tools/debian-packages.txt is the one list (.ci/run goes through it too).
system-deps:
	@tools/system-deps

# --- Python: venv, locked dependencies, editable install, extension -----------------------
# requirements.lock pins every package with its hashes (docs/install.md); pyproject.toml keeps
# the compatible ranges for people who use nervo as a library. `make lock` refreshes the lock.
$(VENV)/.stamp: requirements.lock pyproject.toml setup.py | system-deps
	test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip "setuptools>=68" wheel
	$(VPY) -m pip install -q --require-hashes -r requirements.lock
	$(VPY) -m pip install -q --no-deps --no-build-isolation -e .
	touch $@

UV_VERSION := 0.13.15
lock: $(VENV)/.stamp
	$(VPY) -m pip install -q "uv==$(UV_VERSION)"
	$(VENV)/bin/uv pip compile pyproject.toml requirements.in --extra sim --extra test --extra ray \
	    --universal --python-version 3.11 --generate-hashes -q -o requirements.lock
	@echo "wrote requirements.lock; run make venv (or make test) to install from it"

venv: $(VENV)/.stamp

# pip install -e builds the extension once; rebuild it in place whenever the C changes.
$(BUILD)/.ext-stamp: $(VENV)/.stamp $(CORE_SRC) $(CORE_HDR) $(BIND_SRC) $(wildcard sim/kernel/*.[ch]) \
                    firmware/app/nv_servo_map.c firmware/app/nv_servo_map.h firmware/app/nv_dxl_models.h setup.py
	@mkdir -p $(BUILD)
	$(VPY) setup.py -q build_ext --inplace
	touch $@

ext: $(BUILD)/.ext-stamp

# --- native C unit tests, under AddressSanitizer and UBSan --------------------------------
$(BUILD)/native/%: firmware/tests/%.c $(CORE_SRC) $(CORE_HDR) firmware/tests/nv_test.h
	@mkdir -p $(dir $@)
	$(CC) $(NATIVE_CFLAGS) -o $@ $< $(CORE_SRC)

$(BUILD)/native/kernel/%: sim/kernel/tests/%.c sim/kernel/nv_regform.c sim/kernel/nv_regform.h $(CORE_SRC) $(CORE_HDR) firmware/tests/nv_test.h
	@mkdir -p $(dir $@)
	$(CC) $(NATIVE_CFLAGS) -Isim/kernel -o $@ $< sim/kernel/nv_regform.c $(CORE_SRC)

native: $(CTEST_BIN) $(KTEST_BIN)

ctest: native
	@set -e; for t in $(CTEST_BIN) $(KTEST_BIN); do $$t; done

# --- cross builds of the portable core ----------------------------------------------------
define ARM_RULES
$(BUILD)/arm/$(1)/%.o: firmware/core/%.c $(CORE_HDR)
	@mkdir -p $$(dir $$@)
	$$(ARM_CC) $$(ARM_CFLAGS) -mcpu=$(1) -c -o $$@ $$<
ARM_OBJ_$(1) := $$(patsubst firmware/core/%.c,$(BUILD)/arm/$(1)/%.o,$$(CORE_SRC))
endef
$(foreach cpu,$(ARM_CPUS),$(eval $(call ARM_RULES,$(cpu))))

# --- the C unit tests again, on a Cortex-M4 under qemu-system-arm (mps2-an386) -------------
BM_DIR    := firmware/hal/baremetal
BM_SRC    := $(BM_DIR)/startup_mps2.c $(BM_DIR)/uart_cmsdk.c $(BM_DIR)/syscalls.c
QEMU      ?= qemu-system-arm
QEMU_RUN  := $(QEMU) -M mps2-an386 -nographic -monitor none -serial stdio \
             -semihosting-config enable=on,target=native -kernel
QTEST_BIN := $(patsubst firmware/tests/%.c,$(BUILD)/qemu/%.elf,$(CTEST_SRC))
QEMU_CFLAGS := -std=c11 -O2 $(WARN) -mcpu=cortex-m4 -mthumb -mfloat-abi=soft \
               -Ifirmware/core -Ifirmware/hal -Ifirmware/tests -I$(BM_DIR) -DNV_TEST_ON_TARGET=1 \
               --specs=nano.specs -nostartfiles -T $(BM_DIR)/mps2_an386.ld -Wl,--gc-sections

$(BUILD)/qemu/%.elf: firmware/tests/%.c $(CORE_SRC) $(CORE_HDR) $(BM_SRC) firmware/tests/nv_test.h | check-arm-toolchain
	@mkdir -p $(dir $@)
	$(ARM_CC) $(QEMU_CFLAGS) -o $@ $< $(CORE_SRC) $(BM_SRC)

check-qemu:
	@command -v $(QEMU) >/dev/null || { echo "error: $(QEMU) not found. Install it with: apt-get install -y qemu-system-arm"; exit 1; }

qemu-test: check-qemu $(QTEST_BIN)
	@set -e; for t in $(QTEST_BIN); do echo "== $$t on qemu mps2-an386 (Cortex-M4)"; timeout 300 $(QEMU_RUN) $$t; done

check-arm-toolchain:
	@command -v $(ARM_CC) >/dev/null || { echo "error: $(ARM_CC) not found. Install it with: apt-get install -y gcc-arm-none-eabi libnewlib-arm-none-eabi"; exit 1; }

# the template port must always compile, so a new port that starts from it links
$(BUILD)/arm/hal_template.o: firmware/hal/hal_template.c firmware/hal/hal.h
	@mkdir -p $(dir $@)
	$(ARM_CC) $(ARM_CFLAGS) -mcpu=cortex-m0plus -c -o $@ $<

cross: check-arm-toolchain $(foreach cpu,$(ARM_CPUS),$(ARM_OBJ_$(cpu))) $(BUILD)/arm/hal_template.o

# The core promises no floating point and no heap: on a Cortex-M0+ (no FPU) any float or double
# operation would call an __aeabi_f*/__aeabi_d* helper, and the heap is malloc and friends.
core-rules: cross
	@bad=$$(arm-none-eabi-nm -u $(BUILD)/arm/cortex-m0plus/*.o | grep -E '__aeabi_[fd]|__aeabi_[if]2[fd]|\b(malloc|calloc|realloc|free)\b' || true); \
	if [ -n "$$bad" ]; then echo "error: firmware/core uses floating point or the heap:"; echo "$$bad"; exit 1; fi; \
	echo "firmware/core: no floating point, no heap (checked in the cortex-m0plus objects)"
	@# the words too, comments included: a reader of the core should never meet them
	@bad=$$(grep -n -w -E 'malloc|calloc|realloc|free' firmware/core/*.c firmware/core/*.h || true); \
	if [ -n "$$bad" ]; then echo "error: firmware/core mentions dynamic allocation:"; echo "$$bad"; exit 1; fi

firmware-size: cross
	@for cpu in $(ARM_CPUS); do \
	  echo "== firmware/core for $$cpu (arm-none-eabi-gcc -Os, freestanding)"; \
	  $(ARM_SIZE) -t $(BUILD)/arm/$$cpu/*.o | awk 'NR > 1 { n = $$6; sub(".*/", "", n); if (n == "(TOTALS)") n = "total"; \
	    printf "  %-16s text %6s  data %4s  bss %5s\n", n, $$1, $$2, $$3 }'; \
	done

# --- the firmware's copy of the DYNAMIXEL table (docs/servo_map.md "The DYNAMIXEL table") -------
# firmware/app/nv_dxl_models.h is generated from host/servo/data/dxl_models.json and committed (the
# firmware builds without Python); the check regenerates it into build/ and compares.
dxl-header: $(VENV)/.stamp
	$(VPY) tools/gen_dxl_header.py --out firmware/app/nv_dxl_models.h

dxl-header-check: $(VENV)/.stamp
	$(VPY) tools/gen_dxl_header.py --out $(BUILD)/dxl/nv_dxl_models.h --check firmware/app/nv_dxl_models.h

# --- everything ---------------------------------------------------------------------------
pytest: ext
	$(VPY) -m pytest

test: system-deps dxl-header-check ctest core-rules qemu-test firmware-builds arduino-pio-check boards fuzz-ci pytest

# The main job on the built-in simulated robot, in two minutes or so (out/ is git-ignored):
# evolve a gait for the virtual Dynamixel quadruped, compile it, upload it over the host link to
# the real firmware driving the simulated servos, and compare its walk with the simulation's.
DEMO := out/demo/quadruped_xl330
demo: system-deps ext firmware-posix
	@mkdir -p $(DEMO)
	@echo "== 1/6 one Matsuoka oscillator unit through the fixed-point C core"
	$(NERVO) cpg --tau 1 --T 12 --b 2.5 --u0 1 --w 2 --h 0.01 --seconds 400 --csv out/cpg.csv --plot out/cpg.png
	@echo "== 2/6 evolve a gait for the Dynamixel quadruped (8 x XL330): GA + GP over the firmware's"
	@echo "   own controller in MuJoCo, 3 randomized 10 s trials per individual, 40 x 10 generations"
	$(NERVO) evolve quadruped_xl330 --quick --steps 10000 --generations 10 --resume $(DEMO)
	@echo "== 3/6 the gait image as the board runs it (the OpenRB-150 is a Cortex-M0+)"
	$(NERVO) compile $(DEMO)/best.gait --target cortex-m0plus
	@echo "== 4/6 start the virtual robot (posix firmware + simulated servos, lockstep), set the servo"
	@echo "   map and upload the gait over the host link, START, walk 10 s; beside it, nervo replay"
	$(NERVO) virtual-robot quadruped_xl330 --gait $(DEMO)/best.gait --seconds 10 --speed 0 --compare --plot $(DEMO)/firmware_vs_replay.png
	@echo "== 5/6 draw the walk"
	$(NERVO) replay $(DEMO)/best.gait --render $(DEMO)/quadruped_xl330.gif --size 320x240 --fps 15
	@echo "== 6/6 the same path for the gait a 27-minute evolution found (docs/results/quadruped_xl330)"
	$(NERVO) virtual-robot quadruped_xl330 --gait docs/results/quadruped_xl330/best.gait --seconds 10 --speed 0 --compare
	@echo "wrote out/cpg.png and, in $(DEMO): best.gait, fitness.png, firmware_vs_replay.png, quadruped_xl330.gif"

# The held-out table of docs/results.md: 20 perturbed trials per shipped gait, flat and ramp,
# into docs/results/<body>/heldout_<terrain>.json, then the table from those records
# (sim/evaluator/results_cli.py). Slow: minutes per gait.
results: ext
	$(NERVO) results --evaluate

clean:
	rm -rf $(BUILD) nervo/*.so

# --- firmware application: posix and QEMU builds ---
# firmware/app (the control loop and the robot commands) over hal.h, built for the PC
# (firmware/hal/posix: bus, link and clock on file descriptors, for hardware-in-the-loop) and
# for QEMU's mps2-an386 (firmware/hal/baremetal: UART1 link, UART2 bus). docs/firmware.md.
APP_SRC   := $(wildcard firmware/app/*.c)
APP_HDR   := $(wildcard firmware/app/*.h)
POSIX_DIR := firmware/hal/posix
POSIX_FW  := $(BUILD)/posix/nervo-fw
MPS2_FW   := $(BUILD)/mps2/nervo-fw.elf
POSIX_CFLAGS := -std=c11 -O2 -g $(WARN) -D_POSIX_C_SOURCE=200809L -D_DEFAULT_SOURCE \
                -Ifirmware/core -Ifirmware/hal -Ifirmware/app -I$(POSIX_DIR)

.PHONY: app-rules firmware-posix firmware-qemu firmware-builds firmware-app-test

# test_app links the application too: these explicit rules win over the pattern rules above
$(BUILD)/native/test_app: firmware/tests/test_app.c $(CORE_SRC) $(CORE_HDR) $(APP_SRC) $(APP_HDR) firmware/tests/nv_test.h
	@mkdir -p $(dir $@)
	$(CC) $(NATIVE_CFLAGS) -Ifirmware/app -o $@ $< $(CORE_SRC) $(APP_SRC)

$(BUILD)/qemu/test_app.elf: firmware/tests/test_app.c $(CORE_SRC) $(CORE_HDR) $(APP_SRC) $(APP_HDR) $(BM_SRC) firmware/tests/nv_test.h | check-arm-toolchain
	@mkdir -p $(dir $@)
	$(ARM_CC) $(QEMU_CFLAGS) -Ifirmware/app -o $@ $< $(CORE_SRC) $(APP_SRC) $(BM_SRC)

$(POSIX_FW): $(POSIX_DIR)/hal_posix.c $(POSIX_DIR)/main_posix.c $(wildcard $(POSIX_DIR)/*.h) $(CORE_SRC) $(CORE_HDR) $(APP_SRC) $(APP_HDR)
	@mkdir -p $(dir $@)
	$(CC) $(POSIX_CFLAGS) -o $@ $(POSIX_DIR)/hal_posix.c $(POSIX_DIR)/main_posix.c $(CORE_SRC) $(APP_SRC)

MPS2_SRC := $(BM_DIR)/startup_mps2.c $(BM_DIR)/uart_cmsdk.c $(BM_DIR)/syscalls.c \
            $(BM_DIR)/hal_mps2.c $(BM_DIR)/mps2_io.c $(BM_DIR)/main_mps2.c
$(MPS2_FW): $(MPS2_SRC) $(BM_DIR)/mps2_io.h $(CORE_SRC) $(CORE_HDR) $(APP_SRC) $(APP_HDR) $(BM_DIR)/mps2_an386.ld | check-arm-toolchain
	@mkdir -p $(dir $@)
	$(ARM_CC) $(filter-out -Ifirmware/tests -DNV_TEST_ON_TARGET=1,$(QEMU_CFLAGS)) -Ifirmware/app \
	    -o $@ $(MPS2_SRC) $(CORE_SRC) $(APP_SRC)
	$(ARM_SIZE) $@

firmware-posix: $(POSIX_FW)
firmware-qemu: $(MPS2_FW)
# The application keeps the core's promises (no floating point, no heap), checked the same way
# in Cortex-M0+ objects, and includes no board header (it builds with only core and hal.h).
APP_M0_OBJ := $(patsubst firmware/app/%.c,$(BUILD)/arm/app-m0plus/%.o,$(APP_SRC))
$(BUILD)/arm/app-m0plus/%.o: firmware/app/%.c $(APP_HDR) $(CORE_HDR) | check-arm-toolchain
	@mkdir -p $(dir $@)
	$(ARM_CC) $(ARM_CFLAGS) -Ifirmware/app -mcpu=cortex-m0plus -c -o $@ $<

app-rules: $(APP_M0_OBJ)
	@bad=$$(arm-none-eabi-nm -u $(APP_M0_OBJ) | grep -E '__aeabi_[fd]|__aeabi_[if]2[fd]|\b(malloc|calloc|realloc|free)\b' || true); \
	if [ -n "$$bad" ]; then echo "error: firmware/app uses floating point or the heap:"; echo "$$bad"; exit 1; fi; \
	echo "firmware/app: no floating point, no heap (checked in the cortex-m0plus objects)"

# `make test` builds both before pytest runs their tests (tests/firmware/test_*_firmware.py)
firmware-builds: app-rules firmware-posix firmware-qemu

# both firmware builds, then their end-to-end tests (posix over a pty and sockets, QEMU over
# its UARTs); `make test` runs this through its prerequisites
firmware-app-test: firmware-posix firmware-qemu ext
	$(VPY) -m pytest -q tests/firmware/test_posix_firmware.py tests/firmware/test_qemu_firmware.py

# --- Arduino port and PlatformIO tests: what can be checked here ---
# PlatformIO cannot download its platforms on this machine, so no `pio run` or `pio test` runs
# here. `make boards` (boards.mk) builds the OpenRB-150 and Teensy 4.1 images against the
# vendors' real cores. What the mock adds (docs/boards/<board>.md, "What is checked here"):
#   arduino-check    (a) g++ -fsyntax-only -Wall -Wextra -Werror of firmware/hal/arduino/*.cpp
#                    against the mock Arduino API in firmware/tests/arduino_mock, for the Teensy
#                    (also with a buffer direction pin) and the ESP32, which cannot be built
#                    here (no Xtensa toolchain); (b) the port linked with that mock's behaviour
#                    (mock_arduino.cpp) and run under ASan + UBSan for the Teensy and ESP32
#                    defines (echo filter, direction pin, link, storage, both watchdog layers).
#                    It proves the port behaves on the mock's model of those APIs.
#   pio-unity-test   the Unity tests of firmware/pio_test (the ones `pio test -e native` runs),
#                    compiled with the unity.h shim of firmware/tests/unity_shim, ASan + UBSan.
ARDUINO_SRC    := $(wildcard firmware/hal/arduino/*.cpp)
ARDUINO_HDR    := $(wildcard firmware/hal/arduino/*.h) $(wildcard firmware/tests/arduino_mock/*.h)
ARDUINO_MOCK   := firmware/tests/arduino_mock
ARDUINO_BOARDS := TEENSY41 TEENSY41_DIRPIN ESP32
ARDUINO_RUN_BOARDS := TEENSY41 ESP32
ARDUINO_INC    := -I$(ARDUINO_MOCK) -Ifirmware/hal/arduino -Ifirmware/hal -Ifirmware/core -Ifirmware/app
ARDUINO_CXXFLAGS := -std=gnu++17 -Wall -Wextra -Werror $(ARDUINO_INC)
arduino_define = $(if $(filter TEENSY41_DIRPIN,$(1)),-DNV_BOARD_TEENSY41 -DNV_TEENSY_BUS_DIR_PIN=2,-DNV_BOARD_$(1))
PIO_UNITY_SRC  := $(wildcard firmware/pio_test/test_*/test_main.c)
PIO_UNITY_BIN  := $(patsubst firmware/pio_test/%/test_main.c,$(BUILD)/pio-unity/%,$(PIO_UNITY_SRC))

.PHONY: arduino-check pio-unity-test arduino-pio-check

$(BUILD)/arduino-check/%.stamp: $(ARDUINO_SRC) $(ARDUINO_HDR) $(CORE_HDR) $(APP_HDR)
	@mkdir -p $(dir $@)
	$(CXX) -fsyntax-only $(ARDUINO_CXXFLAGS) $(call arduino_define,$*) $(ARDUINO_SRC)
	@touch $@

$(BUILD)/arduino-check/test_hal_%: $(ARDUINO_MOCK)/test_hal_arduino.cpp $(ARDUINO_MOCK)/mock_arduino.cpp firmware/hal/arduino/hal_arduino.cpp $(ARDUINO_HDR) firmware/hal/hal.h
	@mkdir -p $(dir $@)
	$(CXX) -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all $(ARDUINO_CXXFLAGS) -DNV_BOARD_$* \
	    -o $@ $(ARDUINO_MOCK)/test_hal_arduino.cpp $(ARDUINO_MOCK)/mock_arduino.cpp firmware/hal/arduino/hal_arduino.cpp

arduino-check: $(foreach b,$(ARDUINO_BOARDS),$(BUILD)/arduino-check/$(b).stamp) $(foreach b,$(ARDUINO_RUN_BOARDS),$(BUILD)/arduino-check/test_hal_$(b))
	@echo "firmware/hal/arduino: matches the mock Arduino API for $(ARDUINO_BOARDS) (syntax only, not a board build)"
	@set -e; for b in $(ARDUINO_RUN_BOARDS); do $(BUILD)/arduino-check/test_hal_$$b; done

$(BUILD)/pio-unity/%: firmware/pio_test/%/test_main.c firmware/tests/unity_shim/unity.h $(CORE_SRC) $(CORE_HDR)
	@mkdir -p $(dir $@)
	$(CC) $(NATIVE_CFLAGS) -Ifirmware/tests/unity_shim -o $@ $< $(CORE_SRC)

pio-unity-test: $(PIO_UNITY_BIN)
	@set -e; for t in $(PIO_UNITY_BIN); do $$t; done

arduino-pio-check: arduino-check pio-unity-test

# --- QEMU firmware in lockstep with the simulator (sim/robot/virtual_robot_qemu.py) ---
# The mps2-an386 image with hal_mps2_lockstep.c instead of hal_mps2.c: its clock is the
# simulator's, over UART3 (docs/hil_clock.md, docs/bench_bus.md "QEMU"). Hooked into nothing
# else: `nervo virtual-robot BODY --firmware qemu` and hil_tests/test_virtual_robot_qemu.py
# build it with this target.
MPS2_LOCKSTEP_FW  := $(BUILD)/mps2/nervo-fw-lockstep.elf
MPS2_LOCKSTEP_SRC := $(BM_DIR)/startup_mps2.c $(BM_DIR)/uart_cmsdk.c $(BM_DIR)/syscalls.c \
                     $(BM_DIR)/hal_mps2_lockstep.c $(BM_DIR)/mps2_io.c $(BM_DIR)/main_mps2.c
.PHONY: firmware-qemu-lockstep
$(MPS2_LOCKSTEP_FW): $(MPS2_LOCKSTEP_SRC) $(BM_DIR)/mps2_io.h $(CORE_SRC) $(CORE_HDR) $(APP_SRC) $(APP_HDR) $(BM_DIR)/mps2_an386.ld | check-arm-toolchain
	@mkdir -p $(dir $@)
	$(ARM_CC) $(filter-out -Ifirmware/tests -DNV_TEST_ON_TARGET=1,$(QEMU_CFLAGS)) -Ifirmware/app \
	    -o $@ $(MPS2_LOCKSTEP_SRC) $(CORE_SRC) $(APP_SRC)
	$(ARM_SIZE) $@
firmware-qemu-lockstep: $(MPS2_LOCKSTEP_FW)

# --- real boards: the firmware against the vendors' Arduino cores (boards.mk) ---
include boards.mk
# --- libFuzzer targets (docs/fuzzing.md) ---
# Five parsers of untrusted bytes, each a libFuzzer target under ASan + UBSan: the host-link
# frame parser, the DYNAMIXEL status parser (both protocols), the gait image loader, the VM
# verifier and the servo-map decoder. The corpus is seeded at build time from the test vectors
# (firmware/tests/fuzz_seeds.c: the encoders' frames, the shipped gait images and their
# programs) under build/fuzz/seeds. `make fuzz-ci` (part of `make test`) runs FUZZ_CI_RUNS_*
# inputs each; `make fuzz` runs FUZZ_RUNS each (docs/fuzzing.md records one such run).
FUZZ_CC      ?= clang
FUZZ_CFLAGS  := -std=c11 -O1 -g $(WARN) -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
                -Ifirmware/core -Ifirmware/hal -Ifirmware/app -Isim/kernel
FUZZ_TARGETS := link dxl gait vm servo_map
FUZZ_BIN     := $(patsubst %,$(BUILD)/fuzz/fuzz_%,$(FUZZ_TARGETS))
# inputs per target in `make fuzz-ci`: about 45 s in all on a loaded 2-core machine (the gait
# loader ticks what it loads, the slowest per input)
FUZZ_CI_RUNS_link := 30000
FUZZ_CI_RUNS_dxl := 20000
FUZZ_CI_RUNS_gait := 15000
FUZZ_CI_RUNS_vm := 100000
FUZZ_CI_RUNS_servo_map := 200000
FUZZ_RUNS    ?= 10000000
FUZZ_MAX_LEN_link := 1200
FUZZ_MAX_LEN_dxl := 600
FUZZ_MAX_LEN_gait := 4096
FUZZ_MAX_LEN_vm := 600
FUZZ_MAX_LEN_servo_map := 260
FUZZ_GAITS   := $(wildcard docs/results/*/best.gait)
FUZZ_SRC_link := firmware/core/nv_link.c firmware/core/nv_crc.c
FUZZ_SRC_dxl := firmware/core/nv_dxl.c firmware/core/nv_crc.c
FUZZ_SRC_gait := $(CORE_SRC)
FUZZ_SRC_vm := firmware/core/nv_vm.c sim/kernel/nv_regform.c
FUZZ_SRC_servo_map := firmware/app/nv_servo_map.c

.PHONY: check-clang fuzz-ci fuzz
check-clang:
	@command -v $(FUZZ_CC) >/dev/null || { echo "error: $(FUZZ_CC) not found (libFuzzer). Install it with: apt-get install -y clang"; exit 1; }

$(BUILD)/fuzz/fuzz_%: firmware/tests/fuzz_%.c $(CORE_SRC) $(CORE_HDR) $(APP_HDR) firmware/app/nv_servo_map.c sim/kernel/nv_regform.c sim/kernel/nv_regform.h | check-clang
	@mkdir -p $(dir $@)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -o $@ $< $(FUZZ_SRC_$*)

$(BUILD)/fuzz/seeds/.stamp: firmware/tests/fuzz_seeds.c $(CORE_SRC) $(CORE_HDR) $(APP_HDR) firmware/app/nv_servo_map.c $(FUZZ_GAITS)
	@rm -rf $(BUILD)/fuzz/seeds && mkdir -p $(addprefix $(BUILD)/fuzz/seeds/,$(FUZZ_TARGETS))
	$(CC) $(NATIVE_CFLAGS) -Ifirmware/app -o $(BUILD)/fuzz/fuzz_seeds firmware/tests/fuzz_seeds.c $(CORE_SRC) firmware/app/nv_servo_map.c
	$(BUILD)/fuzz/fuzz_seeds $(BUILD)/fuzz/seeds $(FUZZ_GAITS)
	@touch $@

# run_fuzz(target, runs, log suffix): one target from its seeds, into a scratch corpus copy (so
# the seeds stay the test vectors); a crash stops make with libFuzzer's report and the input.
define run_fuzz
	@c=$(BUILD)/fuzz/corpus/$(1); mkdir -p $$c; cp -n $(BUILD)/fuzz/seeds/$(1)/* $$c/ 2>/dev/null || true; \
	echo "== fuzz_$(1): $(2) runs"; \
	$(BUILD)/fuzz/fuzz_$(1) -runs=$(2) -max_len=$(FUZZ_MAX_LEN_$(1)) -seed=1 -print_final_stats=1 \
	    -artifact_prefix=$(BUILD)/fuzz/crash-$(1)- $$c > $(BUILD)/fuzz/$(1)$(3).log 2>&1 || \
	    { tail -40 $(BUILD)/fuzz/$(1)$(3).log; exit 1; }; \
	grep -E '^stat::number_of_executed_units|^Done' $(BUILD)/fuzz/$(1)$(3).log | tr '\n' ' '; echo

endef

fuzz-ci: $(FUZZ_BIN) $(BUILD)/fuzz/seeds/.stamp
	$(foreach t,$(FUZZ_TARGETS),$(call run_fuzz,$(t),$(FUZZ_CI_RUNS_$(t)),-ci))

fuzz: $(FUZZ_BIN) $(BUILD)/fuzz/seeds/.stamp
	$(foreach t,$(FUZZ_TARGETS),$(call run_fuzz,$(t),$(FUZZ_RUNS),))
