# Two commands set up and run everything on a fresh machine:
#   make demo   install (if needed) and run the CI gate on a bundled example, with a report
#   make test   install (if needed), lint, and run the whole test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-slow lint bench browser mutants clean

$(STAMP): pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c requirements.lock -e ".[dev]"
	$(BIN)/qverify prepare
	touch $(STAMP)

# Debian's headless Chromium, for the report test (needs root, as on CI).
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; }

demo: $(STAMP)
	$(BIN)/qverify check examples/puma560_rmrc.yaml --report build/report-puma560_rmrc.html

lint: $(STAMP)
	$(BIN)/ruff check qverify systems proofs reports tests benchmarks

test: $(STAMP) browser lint
	$(BIN)/python -m pytest -q -n 2 --dist loadfile --durations=20 -m "not slow"

# The slow-marked tests (a minute or more each, of research code the gate does not run).
test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow --durations=10

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_forward_kinematics.py
	$(BIN)/python benchmarks/bench_closed_loop.py
	$(BIN)/python benchmarks/bench_proofs.py
	$(BIN)/python benchmarks/bench_check.py

# Mutation testing of the verdict's guards (minutes; not part of CI): benchmarks/mutants.py.
mutants: $(STAMP)
	$(BIN)/python benchmarks/mutants.py

clean:
	rm -rf $(VENV) build *.egg-info
