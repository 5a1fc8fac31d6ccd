# neuroflow-r1 board firmware (STM32G474RE). `make -C firmware/ports/stm32g4` builds
# firmware.elf/.bin and prints its size; flash with any SWD probe (e.g. `openocd -f
# interface/stlink.cfg -f target/stm32g4x.cfg -c "program firmware.elf verify reset exit"`).
# The firmware folder, wherever it is: a checkout's firmware/, or the installed package's
# _firmware/ (then neuroflow-hil passes BUILD, BOARD_FILE, BOARDGEN and PYTHON).
FW      := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/../..)
ROOT    := $(abspath $(FW)/..)
BOARD   ?= neuroflow-r1
BOARD_FILE ?= $(ROOT)/boards/$(BOARD).toml
BOARDGEN   ?= $(ROOT)/neuroflow_hil/firmware/boardgen.py
BUILD   ?= $(FW)/build/stm32g4
PYTHON  ?= $(if $(wildcard $(ROOT)/.venv/bin/python),$(ROOT)/.venv/bin/python,python3)
CC      := arm-none-eabi-gcc
OBJCOPY := arm-none-eabi-objcopy
SIZE    := arm-none-eabi-size

ARCH    := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
CFLAGS  := $(ARCH) -std=c11 -Os -g -Wall -Wextra -Werror -ffunction-sections -fdata-sections \
           -I$(BUILD) -I$(FW)/core/include -I$(FW)/ports/common -I.
LDFLAGS := $(ARCH) -nostartfiles -T stm32g4.ld -Wl,--gc-sections --specs=nano.specs --specs=nosys.specs

CORE_SRC   := $(wildcard $(FW)/core/src/*.c)
COMMON_SRC := $(addprefix $(FW)/ports/common/,analog_board.c hal_analog.c ltc2688.c adg1414.c ad7606.c)
PORT_SRC   := startup.c port.c

.PHONY: all clean
all: $(BUILD)/firmware.bin

$(BUILD)/board.h: $(BOARD_FILE) $(BOARDGEN)
	@mkdir -p $(BUILD)
	$(PYTHON) -m neuroflow_hil.firmware.boardgen $< $@

$(BUILD)/firmware.elf: $(PORT_SRC) $(COMMON_SRC) $(CORE_SRC) stm32g4.ld $(BUILD)/board.h $(wildcard *.h $(FW)/core/include/*.h $(FW)/ports/common/*.h)
	$(CC) $(CFLAGS) $(LDFLAGS) $(PORT_SRC) $(COMMON_SRC) $(CORE_SRC) -o $@

$(BUILD)/firmware.bin: $(BUILD)/firmware.elf
	$(OBJCOPY) -O binary $< $@
	$(SIZE) $<

clean:
	rm -rf $(BUILD)
