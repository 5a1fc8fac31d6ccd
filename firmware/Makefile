# Firmware: host build, core unit tests (ASan/UBSan), fuzzing, vector check.
#   make -C firmware host          the host-port firmware (build/host/nf_host)
#   make -C firmware test          core unit tests with -fsanitize=address,undefined (also on 16x16),
#                                  the analog drivers and the bridge client
#   make -C firmware fuzz          libFuzzer on the frame decoder + dispatcher, FUZZ_SECONDS=60
#   make -C firmware fuzz-smoke    the same for 20 s (part of `make test`)
#   make -C firmware fuzz-16x16    the fuzzer on a 16x16 build of the core
#   make -C firmware bench         the core's own cost per frame (JSON, fake hardware layer)
#   make -C firmware vectors       rewrite vectors/*.json and core/tests/nf_vectors.h
#   make -C firmware qemu-test     the same core tests on the emulated Cortex-M (ports/qemu-mps2)
# This folder, wherever it is: a checkout's firmware/, or the installed package's _firmware/
# (then neuroflow-hil passes BUILD, BOARD_FILE, BOARDGEN and PYTHON).
FW      := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
ROOT    := $(abspath $(FW)/..)
BUILD   ?= $(FW)/build
BOARD   ?= qemu-mps2
BOARD_FILE ?= $(ROOT)/boards/$(BOARD).toml
BOARDGEN   ?= $(ROOT)/neuroflow_hil/firmware/boardgen.py
PYTHON  ?= $(if $(wildcard $(ROOT)/.venv/bin/python),$(ROOT)/.venv/bin/python,python3)
CC      ?= cc
CLANG   ?= clang
FUZZ_SECONDS ?= 60
# FUZZ_JOBS > 1: parallel workers, their logs in build/fuzz/fuzz-N.log
FUZZ_JOBS    ?= 1

WARN    := -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion -Werror
SAN     := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
CORE_INC := -I$(FW)/core/include
CORE_SRC := $(wildcard $(FW)/core/src/*.c)
CORE_HDR := $(wildcard $(FW)/core/include/*.h)

TEST_DIR  := $(FW)/core/tests
TEST_SRC  := $(wildcard $(TEST_DIR)/test_*.c)
TEST_LIB  := $(filter-out $(TEST_SRC),$(wildcard $(TEST_DIR)/*.c))
TEST_BINS := $(patsubst $(TEST_DIR)/%.c,$(BUILD)/tests/%,$(TEST_SRC))

HOST_DIR  := $(FW)/ports/host
COMMON    := $(FW)/ports/common
HOST_SRC  := $(wildcard $(HOST_DIR)/*.c) \
             $(addprefix $(COMMON)/,analog_bridge.c analog_board.c hal_analog.c ltc2688.c adg1414.c ad7606.c)
HOST_BIN  := $(BUILD)/host/nf_host
HOST_LIB  := $(BUILD)/host/libnf_host.so

FUZZ_BIN    := $(BUILD)/fuzz/fuzz_frames
FUZZ_CORPUS := $(BUILD)/fuzz/corpus
FUZZ_SEEDS  := $(BUILD)/fuzz/seeds

.PHONY: all host test test-16x16 fuzz fuzz-16x16 fuzz-smoke fuzz-build bench vectors vectors-check qemu-test clean
all: host test

# ----- board header -------------------------------------------------------------------------
$(BUILD)/host/board.h: $(BOARD_FILE) $(BOARDGEN)
	@mkdir -p $(dir $@)
	$(PYTHON) -m neuroflow_hil.firmware.boardgen $< $@

# ----- host port ----------------------------------------------------------------------------
host: $(HOST_BIN) $(HOST_LIB)
$(HOST_BIN): $(HOST_SRC) $(CORE_SRC) $(CORE_HDR) $(wildcard $(HOST_DIR)/*.h $(COMMON)/*.h) $(BUILD)/host/board.h
	$(CC) -std=c11 -O2 -g -D_GNU_SOURCE -Wall -Wextra -Werror -I$(BUILD)/host $(CORE_INC) -I$(COMMON) \
	    $(HOST_SRC) $(CORE_SRC) -o $@

# The same firmware as a shared library whose analog bridge is a function call
# (neuroflow_hil/firmware/host_inproc.py runs it with the bridge in the same process).
$(HOST_LIB): $(HOST_SRC) $(CORE_SRC) $(CORE_HDR) $(wildcard $(HOST_DIR)/*.h $(COMMON)/*.h) $(BUILD)/host/board.h
	$(CC) -std=c11 -O2 -g -D_GNU_SOURCE -DNF_HOST_LIBRARY -fPIC -shared -Wall -Wextra -Werror \
	    -I$(BUILD)/host $(CORE_INC) -I$(COMMON) $(HOST_SRC) $(CORE_SRC) -o $@

# ----- unit tests (fixed test board: core/tests/board.h) -------------------------------------
$(BUILD)/tests/test_duty: TEST_FLAGS := -DNF_TEST_DUTY_PPM=500000u
$(BUILD)/tests/%: $(TEST_DIR)/%.c $(TEST_LIB) $(CORE_SRC) $(CORE_HDR) $(wildcard $(TEST_DIR)/*.h)
	@mkdir -p $(dir $@)
	$(CC) -std=c11 -O1 -g $(WARN) $(SAN) $(TEST_FLAGS) -I$(TEST_DIR) $(CORE_INC) $< $(TEST_LIB) $(CORE_SRC) -o $@

# The shared analog drivers and the bridge client on the host, with the host port's board.h.
PORT_TEST_DIR  := $(COMMON)/tests
PORT_TEST_LIB  := $(addprefix $(COMMON)/,analog_bridge.c hal_analog.c ltc2688.c adg1414.c ad7606.c analog_board.c)
PORT_TEST_BINS := $(BUILD)/port-tests/test_drivers $(BUILD)/port-tests/test_bridge_client
$(BUILD)/port-tests/test_drivers: PORT_TEST_SRC := $(filter-out %/analog_bridge.c %/hal_analog.c,$(PORT_TEST_LIB))
$(BUILD)/port-tests/test_bridge_client: PORT_TEST_SRC := $(PORT_TEST_LIB)
$(BUILD)/port-tests/%: $(PORT_TEST_DIR)/%.c $(PORT_TEST_LIB) $(wildcard $(COMMON)/*.h) $(BUILD)/host/board.h
	@mkdir -p $(dir $@)
	$(CC) -std=c11 -O1 -g $(WARN) $(SAN) -I$(BUILD)/host -I$(COMMON) $(CORE_INC) $< $(PORT_TEST_SRC) -o $@

test: vectors-check $(TEST_BINS) test-16x16 $(PORT_TEST_BINS)
	@fail=0; for t in $(TEST_BINS) $(PORT_TEST_BINS); do \
	    echo "== $$(basename $$t)"; $$t || fail=$$((fail+1)); \
	done; \
	if [ $$fail -ne 0 ]; then echo "$$fail test program(s) failed"; exit 1; fi

# The board-independent tests again on a 16x16 array (core/tests/board.h, NF_TEST_BOARD_16X16).
BIG_TESTS := codec retry watchdog pipeline
BIG_BINS  := $(patsubst %,$(BUILD)/tests-16x16/test_%,$(BIG_TESTS))
$(BUILD)/tests-16x16/%: $(TEST_DIR)/%.c $(TEST_LIB) $(CORE_SRC) $(CORE_HDR) $(wildcard $(TEST_DIR)/*.h)
	@mkdir -p $(dir $@)
	$(CC) -std=c11 -O1 -g $(WARN) $(SAN) -DNF_TEST_BOARD_16X16 -I$(TEST_DIR) $(CORE_INC) $< $(TEST_LIB) $(CORE_SRC) -o $@

test-16x16: $(BIG_BINS)
	@fail=0; for t in $(BIG_BINS); do \
	    echo "== $$(basename $$t) (16x16)"; $$t || fail=$$((fail+1)); \
	done; \
	if [ $$fail -ne 0 ]; then echo "$$fail 16x16 test program(s) failed"; exit 1; fi

vectors-check:
	$(PYTHON) $(FW)/vectors/generate.py --check

vectors:
	$(PYTHON) $(FW)/vectors/generate.py

# ----- fuzzing (on a 50 % duty-cycle build of the test board, so the duty interlock is in play)
fuzz-build: $(FUZZ_BIN)
$(FUZZ_BIN): $(FW)/core/fuzz/fuzz_frames.c $(TEST_DIR)/fake_hal.c $(CORE_SRC) $(CORE_HDR) $(TEST_DIR)/fake_hal.h
	@mkdir -p $(dir $@)
	$(CLANG) -std=c11 -O1 -g -Wall -Wextra -Werror -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
	    -DNF_TEST_DUTY_PPM=500000u \
	    -I$(TEST_DIR) $(CORE_INC) $< $(TEST_DIR)/fake_hal.c $(CORE_SRC) -o $@

$(FUZZ_SEEDS)/.stamp: $(wildcard $(FW)/vectors/*.json) $(FW)/core/fuzz/seeds.py
	@mkdir -p $(FUZZ_SEEDS)
	$(PYTHON) $(FW)/core/fuzz/seeds.py $(FW)/vectors $(FUZZ_SEEDS)
	@touch $@

fuzz: $(FUZZ_BIN) $(FUZZ_SEEDS)/.stamp
	@mkdir -p $(FUZZ_CORPUS)
	cd $(BUILD)/fuzz && $(FUZZ_BIN) -max_total_time=$(FUZZ_SECONDS) -max_len=4096 \
	    $(if $(filter-out 1,$(FUZZ_JOBS)),-jobs=$(FUZZ_JOBS) -workers=$(FUZZ_JOBS)) \
	    -dict=$(FW)/core/fuzz/frames.dict -print_final_stats=1 \
	    -artifact_prefix=$(BUILD)/fuzz/ $(FUZZ_CORPUS) $(FUZZ_SEEDS)

FUZZ_BIG := $(BUILD)/fuzz/fuzz_frames_16x16
$(FUZZ_BIG): $(FW)/core/fuzz/fuzz_frames.c $(TEST_DIR)/fake_hal.c $(CORE_SRC) $(CORE_HDR) $(TEST_DIR)/fake_hal.h $(TEST_DIR)/board.h
	@mkdir -p $(dir $@)
	$(CLANG) -std=c11 -O1 -g -Wall -Wextra -Werror -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
	    -DNF_TEST_BOARD_16X16 -I$(TEST_DIR) $(CORE_INC) $< $(TEST_DIR)/fake_hal.c $(CORE_SRC) -o $@

fuzz-16x16: $(FUZZ_BIG) $(FUZZ_SEEDS)/.stamp
	@mkdir -p $(BUILD)/fuzz/corpus-16x16
	cd $(BUILD)/fuzz && $(FUZZ_BIG) -max_total_time=$(FUZZ_SECONDS) -max_len=16384 \
	    -dict=$(FW)/core/fuzz/frames.dict -print_final_stats=1 \
	    -artifact_prefix=$(BUILD)/fuzz/16x16- $(BUILD)/fuzz/corpus-16x16 $(FUZZ_SEEDS)

fuzz-smoke:
	$(MAKE) -f $(FW)/Makefile fuzz FUZZ_SECONDS=20

# ----- the core's own cost per frame (optimised, no sanitizers) -----------------------------
BENCH_BIN := $(BUILD)/bench/bench_core
$(BENCH_BIN): $(FW)/core/bench/bench_core.c $(TEST_DIR)/fake_hal.c $(CORE_SRC) $(CORE_HDR) $(TEST_DIR)/fake_hal.h
	@mkdir -p $(dir $@)
	$(CC) -std=c11 -O2 -D_POSIX_C_SOURCE=200809L $(WARN) -I$(TEST_DIR) $(CORE_INC) $< $(TEST_DIR)/fake_hal.c $(CORE_SRC) -o $@

bench: $(BENCH_BIN)
	@$(BENCH_BIN)

qemu-test:
	$(MAKE) -C $(FW)/ports/qemu-mps2 test

clean:
	rm -rf $(BUILD)/tests $(BUILD)/tests-16x16 $(BUILD)/host $(BUILD)/fuzz $(BUILD)/bench
