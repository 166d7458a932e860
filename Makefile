# crash_env: `make train` runs the main job, `make test` runs every test. Both set themselves up
# on a fresh machine: .venv beside this file holds what `pip install 'crash_env[train,plot,test]'`
# gives a user; .venv-ray the same plus Ray (`crash_env[train,ray]`), kept apart because Ray pins
# an older gymnasium. Both are reused when present; uv installs them from its cache.
PY       ?= python3
VENV     ?= .venv
RAY_VENV ?= .venv-ray
BIN      := $(VENV)/bin
UV       := $(BIN)/uv
STAMP    := $(VENV)/.installed
RAY_STAMP := $(RAY_VENV)/.installed
NATIVE   := $(wildcard src/*.rs src/python/*.rs) Cargo.toml pyproject.toml
# uv trusts the system's certificates, as pip does here. Python caches the bytecode of what it
# imports, even where the environment says not to (PYTHONDONTWRITEBYTECODE): otherwise every
# process importing torch compiles it again, a few seconds per test subprocess and Ray worker.
export UV_SYSTEM_CERTS := 1
unexport PYTHONDONTWRITEBYTECODE
# Imported once when a venv is set up, so that their bytecode is compiled by one process rather
# than by every test worker and Ray worker that starts before the cache exists.
WARM     := stable_baselines3, matplotlib.pyplot, gymnasium, cma, hypothesis, xdist
RAY_WARM := ray.tune, ray.rllib.algorithms.ppo, $(WARM)

.PHONY: all install build train test test-rust test-python test-ray lint fmt bench bench-quick bench-rust bench-training benchmark-suite soak figures clean

all: test

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q "uv>=0.5"

# The dependencies, read from pyproject.toml (torch with SB3 is the big one): once per venv.
$(STAMP): $(BIN)/python pyproject.toml
	$(UV) pip install --python $(BIN)/python -r pyproject.toml --extra train --extra plot --extra test "maturin>=1.5,<2"
	$(BIN)/python -c "import $(WARM)"
	touch $@

# The extension: an editable install puts _core beside the sources, built with a cargo profile:
# `release` (fat LTO: the fast step) for training, benchmarks and figures; `ci` (release without
# fat LTO, sharing the Rust tests' build) for the tests. Building one profile forgets the other.
$(VENV)/.built-%: $(STAMP) $(NATIVE)
	VIRTUAL_ENV=$(abspath $(VENV)) PATH=$(abspath $(BIN)):$$PATH $(BIN)/maturin develop --profile $* --uv
	rm -f $(VENV)/.built-*
	touch $@

# The Ray venv runs the same sources and extension (a .pth file points at this checkout).
$(RAY_STAMP): $(BIN)/python pyproject.toml
	$(UV) venv --allow-existing --python $(BIN)/python $(RAY_VENV)
	$(UV) pip install --python $(RAY_VENV)/bin/python -r pyproject.toml --extra train --extra ray --extra test
	$(RAY_VENV)/bin/python -c "import site, pathlib; pathlib.Path(site.getsitepackages()[0], 'crash_env_checkout.pth').write_text('$(abspath .)\n')"
	$(RAY_VENV)/bin/python -c "import $(RAY_WARM)"
	touch $@

BUILT    := $(VENV)/.built-release
BUILT_CI := $(VENV)/.built-ci

install: $(BUILT)
build: $(BUILT)

# The Rust tests (unit and integration), linted while they build: clippy-driver wraps rustc for
# this crate's own targets, with the lint levels `cargo clippy -- -D warnings` passes it (in
# CLIPPY_ARGS), so the dependencies are compiled once, for the tests, not again for a separate
# check. They build pyo3 as maturin builds the extension (its features in pyproject.toml, the
# venv's interpreter and signature), so the two builds share every dependency. The criterion
# benchmark and the profiling example are linted where they are built, by `make bench-rust` (built
# here, criterion would change the features of dependencies the extension shares). Cargo runs
# outside any make job server, with every core.
CLIPPY_DRIVER = $(or $(shell command -v clippy-driver),$(error clippy-driver not found (rustup component add clippy)))
CLIPPY_ARGS   := -D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__
PY_SIGNATURE  := import sys; v = sys.version_info; print(f"{sys.implementation.name}-{v[0]}.{v[1]}-{64 if sys.maxsize > 2**32 else 32}bit")
test-rust: $(BIN)/python
	env -u MAKEFLAGS -u MFLAGS RUSTC_WORKSPACE_WRAPPER=$(CLIPPY_DRIVER) CLIPPY_ARGS=$(CLIPPY_ARGS) \
	  PYO3_PYTHON=$(abspath $(BIN)/python) PYO3_BUILD_EXTENSION_MODULE=1 \
	  PYO3_ENVIRONMENT_SIGNATURE=$$($(BIN)/python -c '$(PY_SIGNATURE)') \
	  cargo test --profile ci --tests --features python,pyo3/extension-module
	cargo fmt --check

lint: $(STAMP)
	$(BIN)/ruff check crash_env crash_env_train tests benchmarks docs

# Two pytest workers, each taking whole files (so module fixtures are built once).
test-python: $(BUILT_CI)
	$(BIN)/python -m pytest -q -m "not ray" -n 2 --dist loadfile

# RLlib and Ray Tune: two pytest workers, each with its own local Ray instance, one taking the
# RLlib file and the other the Tune one (most of their time is spent starting Ray's workers).
test-ray: $(BUILT_CI) $(RAY_STAMP)
	$(RAY_VENV)/bin/python -m pytest -q -m ray -n 2 --dist loadfile

# Everything: the Rust tests beside the two venvs' installs (the Rust build needs only the venv's
# interpreter; an install mostly waits on the disk or uses one core), then in turn ruff, the
# extension, the pytest suite and the Ray tests.
test:
	$(MAKE) -j3 test-rust $(STAMP) $(RAY_STAMP)
	$(MAKE) lint test-python test-ray

fmt:
	cargo fmt
	$(BIN)/ruff check --fix crash_env crash_env_train tests benchmarks docs

# The seed-reproduction figures of docs/scenarios.md (preset:duration in s, the --duration shown there).
FIGURES := seed-1v1-frictionless:3 seed-1v1:20 seed-extra-cart:3 seed-2v1:20 seed-2v2:20 default-2v2:3
figures: $(BUILT)
	for f in $(FIGURES); do p=$${f%%:*}; d=$${f##*:}; \
	  $(BIN)/python -m crash_env simulate $$p --duration $$d --plot docs/$$p.png > /dev/null || exit 1; done

# Tasks of the suite, each ending in its table against the oracle (ratio to the oracle first):
# PPO on the damping task (1 M of the suite's 2.4 M steps, the task's own hyperparameters), then
# the policy search (its settings in hyperparams/search.yml) on the combined braking + damping
# task and on the braking task.
train: $(BUILT)
	$(BIN)/python -m crash_env_train.train --task Damping2v2-v0 --n-timesteps 1000000 --eval-freq 100000
	$(BIN)/python -m crash_env_train.evaluate --run runs/ppo/latest
	$(BIN)/python -m crash_env_train.search --task Both2v2-v0
	$(BIN)/python -m crash_env_train.search --task Braking2v2-v0

bench: $(BUILT)
	$(BIN)/python benchmarks/bench_envs.py

bench-quick: $(BUILT)
	$(BIN)/python benchmarks/bench_envs.py --quick

bench-rust:
	cargo clippy --features bench --benches --examples -- -D warnings
	cargo bench --features bench --bench step

bench-training: $(BUILT)
	$(BIN)/python benchmarks/bench_training.py

# Every task's baselines over three seeds, evaluated against the reference scores: one
# leaderboard, runs/suite/leaderboard.md and .json (see docs/tasks.md).
benchmark-suite: $(BUILT)
	$(BIN)/python -m crash_env_train.suite --out runs/suite --jobs 2

soak: $(BUILT)
	$(BIN)/python benchmarks/soak.py

clean:
	rm -rf target $(VENV) $(RAY_VENV) build dist *.egg-info crash_env/*.so
