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
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet "maturin>=1.7,<2" numpy pandas matplotlib scipy tqdm pydicom mcap pyarrow pytest websockets
	touch $(STAMP)

install: $(STAMP)

# Builds the Rust core into the venv (incremental: quick when nothing changed).
build: $(STAMP)
	$(VENV)/bin/maturin develop --release --quiet

demo: build
	$(VENV)/bin/pneumri compare --rig desai2011 --profile fig6 --out demo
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

clean:
	rm -rf $(VENV) target demo
