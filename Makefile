# The two set-up commands of the README: `make up` runs the demo, `make test` runs the whole suite.
# Both create .venv when it is missing and install the project into it first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: up test lint typecheck unit

$(STAMP): pyproject.toml setup.py protocol/_speedups.c protocol/_motors.c app/control/_replay.c app/control/_pidstep.c app/control/_inbox.c app/control/_fold.c app/control/_cascade.c app/control/npmath.h app/control/pidcore.h app/control/cascade.h app/control/mixcore.h app/control/slots.h app/control/replaycore.h app/net/_sendmany.c app/net/_recvmany.c app/view/_gather.c app/fleet/_outbound.c app/engine/_ingest.c app/engine/ingest_commit.c app/engine/ingest.h app/engine/_stepinputs.c app/slotattr.h
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

up: $(STAMP)
	$(BIN)/dumbdrone up

lint: $(STAMP)
	$(BIN)/ruff check protocol app sim web tests

typecheck: $(STAMP)
	$(BIN)/mypy protocol app sim

unit: $(STAMP)
	$(BIN)/pytest -q

test: lint typecheck unit
