# Quickstart: `make demo`, `make test` (both set up .venv on first use).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.stamp
# torch first, pinned: the CPU build lies on local disk; an unpinned torch would pull a multi-GB CUDA build
TORCH  ?= torch==2.13.0

.PHONY: setup demo test bench clean

setup: $(STAMP)

# Re-runs only when pyproject.toml is newer than the stamp (or the venv is missing).
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install "$(TORCH)"
	$(PY) -m pip install -e ".[dev]"
	touch $@

demo: setup
	$(PY) -m sysid.simulate --model simple --poly 0.1 2 --plot out/demo_simple.png --trajectory out/demo_simple.csv
	$(PY) -m sysid.simulate --model rotor --poly 0.1 2 --plot out/demo.png --trajectory out/demo.csv
	@echo "wrote out/demo.png, out/demo.csv, out/demo_simple.png, out/demo_simple.csv"

test: setup
	$(PY) -m pytest -q

bench: setup
	$(PY) benchmarks/bench_simulate.py
	$(PY) benchmarks/bench_load.py
	$(PY) benchmarks/bench_fit.py
	$(PY) benchmarks/bench_shoot.py

clean:
	rm -rf out .pytest_cache
