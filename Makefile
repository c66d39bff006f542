# The set-up commands of the README: `make demo`, `make test` (the whole suite, what CI runs) and
# `make test-quick` (the edit loop: the suite without the tests marked slow).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-quick bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[all]"
	touch $(STAMP)

# two test processes, one per core; the engine's entry points are compiled first, in three processes (tests/warm_cache.py)
JOBS ?= 2

demo: $(STAMP)
	$(BIN)/hsmc reproduce all --out out/reproduction --sensitivity --noise
	$(BIN)/hsmc example ur5_payload --out out/ur5_payload --baseline

test: $(STAMP)
	$(BIN)/python tests/warm_cache.py
	$(BIN)/python -m pytest -n $(JOBS)

test-quick: $(STAMP)
	$(BIN)/python tests/warm_cache.py
	$(BIN)/python -m pytest -n $(JOBS) -m "not slow"

bench: $(STAMP)
	$(BIN)/hsmc bench

clean:
	rm -rf $(VENV) out
