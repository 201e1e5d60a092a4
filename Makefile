# Two commands set up and run everything on a fresh machine:
#   make demo   install (if needed) and run the main job on a bundled example
#   make test   install (if needed), lint, and run the whole test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint bench clean

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c requirements.lock -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/qverify arm puma560

lint: $(STAMP)
	$(BIN)/ruff check qverify systems proofs reports tests benchmarks

test: $(STAMP) lint
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_forward_kinematics.py

clean:
	rm -rf $(VENV) build *.egg-info
