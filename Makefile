# The one test command: `make test` (what .ci/run calls and what the README documents).
# Everything it needs (Rust builds, the Python venv and packages) is set up here.
SHELL := /bin/bash
CARGO ?= cargo
PYTHON ?= python3.11
VENV := .venv
VENV_PYTHON := $(VENV)/bin/python

.PHONY: test fmt-check clippy doc rust-test python-env python-lint python-test

test: fmt-check clippy doc rust-test python-lint python-test
	@echo "make test: all checks passed"

fmt-check:
	$(CARGO) fmt --all -- --check

# The default members, then the pyo3 extension (not a default member: it needs Python).
clippy:
	$(CARGO) clippy --locked --all-targets -- -D warnings
	$(CARGO) clippy --locked -p py-train --all-targets -- -D warnings

# The API documentation of every crate, the pyo3 extension included, with no warning (a broken
# or private intra-doc link fails).
doc:
	RUSTDOCFLAGS="-D warnings" $(CARGO) doc --locked --no-deps --workspace

rust-test:
	$(CARGO) test --locked

# The venv under .venv/ with the pinned tools; redone when requirements-dev.txt changes.
python-env: $(VENV)/.requirements-installed

$(VENV)/.requirements-installed: requirements-dev.txt
	test -x $(VENV_PYTHON) || $(PYTHON) -m venv $(VENV)
	$(VENV_PYTHON) -m pip install --quiet -r requirements-dev.txt
	touch $@

# Every Python file of the repository formatted and linted by ruff (settings: ruff.toml).
python-lint: python-env
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/ruff check .

# Builds and installs the `hmmarl` package (maturin, release) into the venv, then runs pytest
# over the directories listed in pytest.ini. The Rust artifacts of the package live in
# target/py-train so reinstalling after a change is incremental. Exit status 5 (no tests
# collected) is not a failure.
python-test: python-env
	CARGO_TARGET_DIR=$(CURDIR)/target/py-train $(VENV_PYTHON) -m pip install --quiet \
		--no-build-isolation --no-deps --force-reinstall ./crates/py-train
	OMP_NUM_THREADS=1 $(VENV_PYTHON) -m pytest; status=$$?; \
		if [ $$status -eq 5 ]; then echo "pytest: no Python tests collected"; exit 0; fi; \
		exit $$status
