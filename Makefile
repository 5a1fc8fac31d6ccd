# Two entry points do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
CLI    := $(VENV)/bin/neuroflow-hil
STAMP  := $(VENV)/.installed

.PHONY: install system-deps firmware demo test lint fuzz bench report dist clean

# The package build compiles the C kernels (hatch_build.py): an edit to them reinstalls.
$(STAMP): pyproject.toml hatch_build.py $(wildcard neuroflow_hil/native/*.c neuroflow_hil/native/*.h)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# Debian packages for the firmware (Cortex-M toolchain, QEMU, clang for fuzzing) and Python's C
# headers for the compiled kernels.
system-deps:
	PYTHON=$(PYTHON) bash scripts/install_system_deps.sh

# Every firmware image: emulated board (Cortex-M3 and M4), the neuroflow-r1 board, the host port.
firmware: install system-deps
	$(MAKE) -C firmware/ports/qemu-mps2 CPU=cortex-m3
	$(MAKE) -C firmware/ports/qemu-mps2 CPU=cortex-m4
	$(MAKE) -C firmware/ports/stm32g4
	$(MAKE) -C firmware host

demo: install
	$(CLI) demo --source synthetic:vehicle --chip sim:// --out out/demo

lint: install
	$(PY) -m ruff check .

# Two passes: the whole suite as on a bare clone (NEUROFLOW_DATA names an empty folder, so the
# tests of the optional real data sets skip, each with its reason), then just those tests with
# the optional data (NEUROFLOW_DATA, by default the data folder beside the checkout; they skip again
# where it is absent).
test: install system-deps lint
	@empty=$$(mktemp -d) && echo "== the suite as on a bare clone (NEUROFLOW_DATA=$$empty)" && \
	    NEUROFLOW_DATA=$$empty $(PY) -m pytest -q; rc=$$?; rmdir $$empty; exit $$rc
	@echo "== the tests of the optional real data"
	$(PY) -m pytest -q -m optional_data

# The sdist and the wheel built from it (with the compiled kernels), checked by twine.
DIST ?= dist
dist: install
	rm -rf $(DIST)
	$(PY) -m build --outdir $(DIST) .
	$(PY) -m twine check --strict $(DIST)/*

# The simulator step's cost, then the conventional-vs-neuromorphic benchmark on the four
# synthetic scenes with a verdict per target (summary on stdout, tables on stderr; the whole
# JSON documents in out/bench/).
bench: install
	mkdir -p out/bench
	$(PY) scripts/bench_sim.py > out/bench/sim.json
	$(PY) scripts/bench_scenes.py --frames 30 --out out/bench/scenes.json

# The whole product in one document: every Fig. 2 procedure on the simulated chip, the
# four-scene benchmark (Farneback, the seed's engine, and DIS-fast), then the reproduction report
# as a web page and a PDF (headless Chromium), all in out/report/.
REPORT_FRAMES ?= 30
report: install system-deps
	rm -rf out/report && mkdir -p out/report
	$(CLI) characterize all --chip sim:// --db out/report/runs.db --no-progress
	$(PY) scripts/bench_scenes.py --frames $(REPORT_FRAMES) --flow farneback,dis-fast \
	    --out out/report/scenes.json > out/report/scenes-summary.json
	$(CLI) report --db out/report/runs.db --bench out/report/scenes.json \
	    -o out/report/report.html --pdf out/report/report.pdf

# libFuzzer on the firmware's frame decoder and dispatcher for FUZZ_SECONDS (default 60).
FUZZ_SECONDS ?= 60
fuzz: install system-deps
	$(MAKE) -C firmware fuzz FUZZ_SECONDS=$(FUZZ_SECONDS)

clean:
	rm -rf $(VENV) out build dist firmware/build .pytest_cache .ruff_cache neuroflow_hil/native/*.so
