# crash_env: `make train` runs the main job, `make test` runs every test. Both set themselves up
# on a fresh machine (a .venv beside this file, reused when present).
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
NATIVE  := $(wildcard src/*.rs src/python/*.rs) Cargo.toml pyproject.toml

.PHONY: all install build train test test-rust test-python lint fmt bench bench-quick figures clean

all: test

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip

# Dependencies (torch with SB3 is the big one): installed once per venv.
$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install "maturin>=1.5,<2" "numpy>=1.24" "gymnasium>=1.0" "matplotlib>=3.7" "pyyaml>=6" \
	  "stable-baselines3>=2.3" tqdm rich tensorboard imageio "pytest>=7" "hypothesis>=6" "ruff>=0.5"
	touch $@

# The extension: an editable install puts the release-built _core beside the sources.
$(VENV)/.built: $(STAMP) $(NATIVE)
	VIRTUAL_ENV=$(abspath $(VENV)) $(BIN)/maturin develop --release
	touch $@

install: $(VENV)/.built
build: $(VENV)/.built

test-rust:
	cargo test --release
	cargo clippy --all-targets -- -D warnings
	cargo clippy --features python -- -D warnings
	cargo fmt --check

lint: $(STAMP)
	$(BIN)/ruff check crash_env tests training benchmarks

test-python: $(VENV)/.built
	$(BIN)/python -m pytest -q

test: test-rust lint test-python

fmt:
	cargo fmt
	$(BIN)/ruff check --fix crash_env tests training benchmarks

figures: $(VENV)/.built
	for p in seed-1v1-frictionless seed-1v1 seed-extra-cart seed-2v1 seed-2v2 default-2v2 realistic; do \
	  $(BIN)/python -m crash_env simulate $$p --duration 16 --plot docs/$$p.png > /dev/null || exit 1; done

train: $(VENV)/.built
	$(BIN)/python training/train.py --algo ppo --action-mode damping
	$(BIN)/python training/evaluate.py --run runs/ppo/latest
	$(BIN)/python training/train.py --algo ppo --action-mode damping --scenario single-1v1
	$(BIN)/python training/evaluate.py --run runs/ppo/latest

bench: $(VENV)/.built
	$(BIN)/python benchmarks/bench_envs.py

bench-quick: $(VENV)/.built
	$(BIN)/python benchmarks/bench_envs.py --quick

clean:
	rm -rf target $(VENV) build dist *.egg-info crash_env/*.so
