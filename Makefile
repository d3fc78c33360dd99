# The two commands of the README:
#   make demo   set up a fresh machine, build, and run the main job on the built-in default
#   make test   the same set-up, then the whole test suite
# Both are idempotent; after the first run they only rebuild what changed.

SHELL := /bin/bash
export VIRTUAL_ENV := $(CURDIR)/.venv
export PATH := $(CURDIR)/.venv/bin:$(PATH)
export LIBTORCH_USE_PYTORCH := 1
export MUJOCO_GL ?= egl

BIN := target/release/plannable
DEMO_OUT ?= out/demo

.PHONY: setup build demo test lint bench bench-setup

setup:
	@scripts/setup.sh

build: setup
	cargo build --release --locked -p plannable-cli

demo: build
	$(BIN) run experiments/demo.toml --out $(DEMO_OUT)

test: build
	cd python && ../.venv/bin/python -m pytest -q tests
	cargo test --release --locked --workspace --lib --bins --tests

lint: setup
	cargo fmt --all -- --check
	cargo clippy --release --locked --all-targets -- -D warnings

bench-setup: setup
	.venv/bin/python -m pip install -q -r requirements-bench.txt

bench: build bench-setup
	$(BIN) bench sim
