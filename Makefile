# Quickstart: `make demo` (the main job: python -m learned.pipeline on the bundled dataset), `make test`
# (both set up .venv on first use).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.stamp
# torch first, pinned: the CPU build lies on local disk; an unpinned torch would pull a multi-GB CUDA build
TORCH  ?= torch==2.13.0

.PHONY: setup constraints demo demo-loop demo-loop-v2 demo-simulate test bench bench-pipeline clean clean-runs

setup: $(STAMP)

# Re-runs only when pyproject.toml is newer than the stamp (or the venv is missing).
$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -c constraints.txt "$(TORCH)"
	$(PY) -m pip install -c constraints.txt -e ".[dev]"
	touch $@

# the pinned versions of constraints.txt, from the current .venv (after a deliberate upgrade)
constraints: setup
	{ sed -n 1,2p constraints.txt; $(PY) -m pip freeze --exclude-editable | grep -v '^pyflakes==' | sed 's/^torch==\([0-9.]*\)+cpu$$/torch==\1/'; } > constraints.txt.new
	mv constraints.txt.new constraints.txt

demo: setup
	$(PY) -m learned.pipeline --dataset datasets/virtual-rig-v1 --out out/pipeline --resume
	@echo "open out/pipeline/report.html; the firmware is in out/pipeline/firmware, the tables in out/pipeline/export"

# the recording loop: two rounds on the bundled rig (round 1's table recorded by the virtual rig, 3 trials a
# profile, learnt from and corrected in round 2); out/loop/report.html compares the rounds' closed loops
# (docs/measurements.md, 2026-12-18 session 12: round 2 median 0.168 rad/s, 0.30 ms; p95 0.570 rad/s, 1.13 ms)
demo-loop: setup
	$(PY) -m learned.pipeline --dataset datasets/virtual-rig-v1 --out out/loop --rounds 2 --resume
	@echo "open out/loop/report.html; each round's run is out/loop/round<k>, its recordings out/loop/recordings/round<k>"

# the loop on datasets/virtual-rig-v2 (the plain physics fails at every speed there): a first pass and three
# rounds that learn from the recordings of the table before (docs/measurements.md, 2026-12-18 session 12: round 4 median 0.63 rad/s, 1.30 ms, no fizzle)
demo-loop-v2: setup
	$(PY) -m learned.pipeline --dataset datasets/virtual-rig-v2 --out out/loop-v2 --preset virtual-rig-v2 --rounds 4 --resume
	@echo "open out/loop-v2/report.html"

# the old demo: one simulated launch per model (Fig. 4 c/f)
demo-simulate: setup
	$(PY) -m sysid.simulate --model simple --poly 0.1 2 --plot out/demo_simple.png --trajectory out/demo_simple.csv
	$(PY) -m sysid.simulate --model rotor --poly 0.1 2 --plot out/demo.png --trajectory out/demo.csv
	@echo "wrote out/demo.png, out/demo.csv, out/demo_simple.png, out/demo_simple.csv"

test: setup
	$(PY) -m pytest -q --durations=25

bench: setup
	$(PY) benchmarks/bench_simulate.py
	$(PY) benchmarks/bench_load.py
	$(PY) benchmarks/bench_fit.py
	$(PY) benchmarks/bench_shoot.py
	$(PY) benchmarks/bench_help.py
	$(if $(INVERSE_CKPT),$(PY) benchmarks/bench_inverse.py --checkpoint $(INVERSE_CKPT),@echo "bench_inverse.py skipped: make bench INVERSE_CKPT=path/to/inverse.ckpt")

# the main job against the settings it replaced, side by side (~20 min)
bench-pipeline: setup
	$(PY) benchmarks/bench_pipeline.py --out out/bench_pipeline_$$(date +%Y%m%d_%H%M%S)

# build artefacts and caches only: out/ (runs, checkpoints, tables) and .venv stay; `make clean-runs` asks first
clean:
	rm -rf .pytest_cache .hypothesis firmware/build
	find sysid learned tests benchmarks scripts -name __pycache__ -type d -prune -exec rm -rf {} +

# deletes out/ (every run, checkpoint and exported table) after a confirmation
clean-runs:
	@test -d out || { echo "no out/ folder"; exit 0; }; \
	du -sh out; printf "delete out/ with every run, checkpoint and table in it? [y/N] "; read ans; \
	if [ "$$ans" = y ]; then rm -rf out && echo "deleted out/"; else echo "kept out/"; fi
