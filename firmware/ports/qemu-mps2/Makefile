# qemu-mps2 port: the firmware image for `qemu-system-arm -M mps2-an385` (Cortex-M3, default)
# or `-M mps2-an386` (Cortex-M4, CPU=cortex-m4), and the core unit tests as semihosting images.
#   make -C firmware/ports/qemu-mps2            firmware.elf
#   make -C firmware/ports/qemu-mps2 test       run every core test on the emulated Cortex-M
# The firmware folder, wherever it is: a checkout's firmware/, or the installed package's
# _firmware/ (then neuroflow-hil passes BUILD, BOARD_FILE, BOARDGEN and PYTHON).
FW      := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/../..)
ROOT    := $(abspath $(FW)/..)
CPU     ?= cortex-m3
MACHINE ?= $(if $(filter cortex-m4,$(CPU)),mps2-an386,mps2-an385)
BOARD   ?= qemu-mps2
BOARD_FILE ?= $(ROOT)/boards/$(BOARD).toml
BOARDGEN   ?= $(ROOT)/neuroflow_hil/firmware/boardgen.py
BUILD   ?= $(FW)/build/qemu-mps2-$(CPU)
PYTHON  ?= $(if $(wildcard $(ROOT)/.venv/bin/python),$(ROOT)/.venv/bin/python,python3)
CC      := arm-none-eabi-gcc
SIZE    := arm-none-eabi-size
QEMU    ?= qemu-system-arm

ARCH    := -mcpu=$(CPU) -mthumb $(if $(filter cortex-m4,$(CPU)),-mfloat-abi=soft,)
CFLAGS  := $(ARCH) -std=c11 -Os -g -Wall -Wextra -Werror -ffunction-sections -fdata-sections \
           -I$(BUILD) -I$(FW)/core/include -I$(FW)/ports/common -I. $(EXTRA_CFLAGS)
LDFLAGS := $(ARCH) -nostartfiles -T mps2.ld -Wl,--gc-sections

CORE_SRC   := $(wildcard $(FW)/core/src/*.c)
COMMON_SRC := $(addprefix $(FW)/ports/common/,analog_bridge.c analog_board.c hal_analog.c \
              ltc2688.c adg1414.c ad7606.c)
PORT_SRC   := startup.c uart.c eth.c semihost.c port.c
TEST_SRC   := $(wildcard $(FW)/core/tests/test_*.c)
TEST_LIB   := $(filter-out $(TEST_SRC),$(wildcard $(FW)/core/tests/*.c))
TEST_ELFS  := $(patsubst $(FW)/core/tests/%.c,$(BUILD)/tests/%.elf,$(TEST_SRC))
DRIVER_SRC := $(addprefix $(FW)/ports/common/,ltc2688.c adg1414.c ad7606.c analog_board.c)
DRIVER_ELF := $(BUILD)/tests/test_drivers.elf

.PHONY: all test clean
all: $(BUILD)/firmware.elf

$(BUILD)/board.h: $(BOARD_FILE) $(BOARDGEN)
	@mkdir -p $(BUILD)
	$(PYTHON) -m neuroflow_hil.firmware.boardgen $< $@

$(BUILD)/firmware.elf: $(PORT_SRC) $(COMMON_SRC) $(CORE_SRC) mps2.ld $(BUILD)/board.h $(wildcard *.h $(FW)/core/include/*.h $(FW)/ports/common/*.h)
	$(CC) $(CFLAGS) $(LDFLAGS) --specs=nano.specs --specs=nosys.specs \
	    $(PORT_SRC) $(COMMON_SRC) $(CORE_SRC) -o $@
	$(SIZE) $@

# Core tests: the core with its fake HAL and its own fixed test board.h (core/tests first on
# the include path), run under semihosting; exit code = failures.
TEST_CFLAGS := $(ARCH) -std=c11 -O1 -g -Wall -Wextra -Werror -DNF_SEMIHOSTING \
               -I$(FW)/core/tests -I$(FW)/core/include
$(BUILD)/tests/%.elf: $(FW)/core/tests/%.c $(TEST_LIB) $(CORE_SRC) startup.c mps2.ld $(wildcard $(FW)/core/tests/*.h)
	@mkdir -p $(dir $@)
	$(CC) $(TEST_CFLAGS) $(LDFLAGS) --specs=nano.specs --specs=rdimon.specs \
	    startup.c $< $(TEST_LIB) $(CORE_SRC) -o $@

# The shared analog drivers against a recording bus, with this port's generated board.h.
$(DRIVER_ELF): $(FW)/ports/common/tests/test_drivers.c $(DRIVER_SRC) startup.c mps2.ld $(BUILD)/board.h $(wildcard $(FW)/ports/common/*.h)
	@mkdir -p $(dir $@)
	$(CC) $(ARCH) -std=c11 -O1 -g -Wall -Wextra -Werror -DNF_SEMIHOSTING -I$(BUILD) \
	    -I$(FW)/ports/common -I$(FW)/core/include $(LDFLAGS) --specs=nano.specs --specs=rdimon.specs \
	    startup.c $< $(DRIVER_SRC) -o $@

test: $(TEST_ELFS) $(DRIVER_ELF)
	@fail=0; for t in $(TEST_ELFS) $(DRIVER_ELF); do \
	    echo "== $$(basename $$t) on $(MACHINE)"; \
	    timeout 120 $(QEMU) -M $(MACHINE) -semihosting-config enable=on,target=native \
	        -nographic -monitor none -serial none -kernel $$t || fail=$$((fail+1)); \
	done; \
	if [ $$fail -ne 0 ]; then echo "$$fail test image(s) failed"; exit 1; fi

clean:
	rm -rf $(BUILD)
