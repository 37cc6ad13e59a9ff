# pneumri: `make demo` and `make test` set everything up from a fresh clone.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
STAMP := $(VENV)/.deps-installed
export VIRTUAL_ENV := $(abspath $(VENV))

.PHONY: all install build demo test test-rust test-python bench clean

all: build

$(STAMP): pyproject.toml
	@echo "==> setting up .venv: Python packages (pip; a minute or two on a fresh clone)"
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --progress-bar off "maturin>=1.7,<2" numpy pandas matplotlib scipy tqdm pydicom mcap pyarrow pytest pyigtl hypothesis websockets "dask[distributed]"
	touch $(STAMP)

install: $(STAMP)

# Builds the Rust core into the venv (incremental: quick when nothing changed).
build: $(STAMP)
	@echo "==> building the Rust core into .venv (cargo; minutes the first time, seconds after)"
	$(VENV)/bin/maturin develop --release

demo: build
	@echo "==> comparing SMC I, II, III and PID on the paper's rig (Fig. 6 protocol)"
	$(VENV)/bin/pneumri compare --rig desai2011 --profile fig6 --out demo --overwrite
	@echo "figure: demo/compare.png   table: demo/metrics.md"

test: build test-rust test-python

test-rust:
	cargo test --release --workspace --exclude pneumri-py --quiet

test-python: build
	$(PY) -m pytest tests/python

bench: build
	$(PY) bench/bench_sim.py
	$(PY) bench/bench_line.py
	$(PY) bench/bench_pi.py
	$(PY) bench/bench_rt_jitter.py --seconds 10
	$(PY) bench/bench_identify.py
	$(PY) bench/bench_sweep.py
	$(PY) bench/bench_igtl.py

clean:
	rm -rf $(VENV) target demo
