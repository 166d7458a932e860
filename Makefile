# crash_env: `make train` runs the main job, `make test` runs every test. Both set themselves up
# on a fresh machine (a .venv beside this file, reused when present).
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
NATIVE  := $(wildcard src/*.rs src/python/*.rs) Cargo.toml pyproject.toml

.PHONY: all install build train test test-rust test-python lint fmt bench bench-quick bench-rust bench-training benchmark-suite soak figures clean

all: test

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip

# Dependencies (torch with SB3 is the big one): installed once per venv.
$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install "maturin>=1.5,<2" "numpy>=1.24" "gymnasium>=1.0" "matplotlib>=3.7" "pyyaml>=6" \
	  "stable-baselines3>=2.3" tqdm rich tensorboard imageio cma "pytest>=7" "hypothesis>=6" "ruff>=0.5" \
	  "ray[rllib]==2.60.0"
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
	$(BIN)/ruff check crash_env crash_env_train tests benchmarks docs

test-python: $(VENV)/.built
	$(BIN)/python -m pytest -q

test: test-rust lint test-python

fmt:
	cargo fmt
	$(BIN)/ruff check --fix crash_env crash_env_train tests benchmarks docs

# The seed-reproduction figures of docs/scenarios.md (preset:duration in s, the --duration shown there).
FIGURES := seed-1v1-frictionless:3 seed-1v1:20 seed-extra-cart:3 seed-2v1:20 seed-2v2:20 default-2v2:3
figures: $(VENV)/.built
	for f in $(FIGURES); do p=$${f%%:*}; d=$${f##*:}; \
	  $(BIN)/python -m crash_env simulate $$p --duration $$d --plot docs/$$p.png > /dev/null || exit 1; done

train: $(VENV)/.built
	$(BIN)/python -m crash_env_train.train --algo ppo --action-mode damping
	$(BIN)/python -m crash_env_train.evaluate --run runs/ppo/latest
	$(BIN)/python -m crash_env_train.train --algo ppo --action-mode damping --scenario single-1v1
	$(BIN)/python -m crash_env_train.evaluate --run runs/ppo/latest

bench: $(VENV)/.built
	$(BIN)/python benchmarks/bench_envs.py

bench-quick: $(VENV)/.built
	$(BIN)/python benchmarks/bench_envs.py --quick

bench-rust:
	cargo bench --bench step

bench-training: $(VENV)/.built
	$(BIN)/python benchmarks/bench_training.py

# Every task's baselines over three seeds, evaluated against the reference scores: one
# leaderboard, runs/suite/leaderboard.md and .json (see docs/tasks.md).
benchmark-suite: $(VENV)/.built
	$(BIN)/python -m crash_env_train.suite --out runs/suite --jobs 2

soak: $(VENV)/.built
	$(BIN)/python benchmarks/soak.py

clean:
	rm -rf target $(VENV) build dist *.egg-info crash_env/*.so
