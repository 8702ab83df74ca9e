# The two set-up commands of the README: `make up` runs the demo, `make test` runs the whole suite.
# Both create .venv when it is missing and install the project into it first; the install ends by
# compiling the server's numba kernels into their cache, so no server or test compiles them again.
# `make up ARGS="--drones 8 --http-port 8001"` passes ARGS to `dumbdrone up` (DUMBDRONE_* variables
# work too); `make token` writes the operator API's token to .env once (docker compose reads it).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: up token test lint typecheck unit sanitize fuzz

$(STAMP): pyproject.toml setup.py $(wildcard protocol/*.[ch] app/*.h app/*/*.[ch])
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	$(BIN)/python -m app.engine.warmup
	touch $(STAMP)

up: $(STAMP)
	$(BIN)/dumbdrone up $(ARGS)

token:
	$(PYTHON) -m app.token_cli new --env .env

lint: $(STAMP)
	$(BIN)/ruff check protocol app sim web tests

typecheck: $(STAMP)
	$(BIN)/mypy protocol app sim

unit: $(STAMP)
	$(BIN)/pytest -q

sanitize: $(STAMP)
	PYTHON=$(BIN)/python .ci/sanitize

test: lint typecheck unit sanitize

# The C report parser against the Python reference, coverage-guided (atheris; docs/SECURITY.md).
# `make fuzz FUZZ_S=600` runs longer; new finds go to build/fuzz-corpus, the seeds stay as they are.
FUZZ_S ?= 60
fuzz: $(STAMP)
	mkdir -p build/fuzz-corpus
	$(BIN)/python -m protocol.fuzz build/fuzz-corpus tests/protocol/fuzz_corpus \
		-dict=tests/protocol/fuzz.dict -max_total_time=$(FUZZ_S)
