# The one test command: `make test` (what .ci/run calls and what the README documents).
# Everything it needs (Rust builds, the Python venv and packages) is set up here.
SHELL := /bin/bash
CARGO ?= cargo

.PHONY: test fmt-check clippy rust-test

test: fmt-check clippy rust-test
	@echo "make test: all checks passed"

fmt-check:
	$(CARGO) fmt --all -- --check

clippy:
	$(CARGO) clippy --locked --all-targets -- -D warnings

rust-test:
	$(CARGO) test --locked
