# Two entry points do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
CLI    := $(VENV)/bin/neuroflow-hil
STAMP  := $(VENV)/.installed

.PHONY: install system-deps demo test lint fuzz bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

# Debian packages for the firmware (Cortex-M toolchain, QEMU, clang for fuzzing).
system-deps:
	bash scripts/install_system_deps.sh

demo: install
	$(CLI) demo --source synthetic:vehicle --chip sim:// --out out/demo

lint: install
	$(PY) -m ruff check .

test: install system-deps lint
	$(PY) -m pytest -q

bench: install
	$(PY) scripts/bench_sim.py

clean:
	rm -rf $(VENV) out build firmware/build .pytest_cache .ruff_cache
