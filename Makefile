# The two commands of the README. Each creates .venv at the repo root when it is missing and
# installs the package (editable) with everything it needs; nothing else is needed by hand.

PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.afep-installed

.PHONY: run test test-fast coverage mutate planted bench lint clean-venv

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

run: $(STAMP)
	$(BIN)/afep-sumo run scenarios/case1.toml

# the suite in TEST_JOBS worker processes (pytest-xdist; whole files to a worker, so each
# module's fixtures are built once); TEST_JOBS=0 runs it in this process
TEST_JOBS ?= 2
test: $(STAMP)
	$(BIN)/python -m pytest -n $(TEST_JOBS) --dist loadfile

# the suite without SUMO (seconds): the numerical core, configuration, pure report logic
test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not sumo"

# branch coverage of the suite, worker processes included: coverage's multiprocessing support
# (the local batch workers) and its subprocess patch (the CLI subprocesses, dask's workers);
# settings in pyproject.toml [tool.coverage.*]
coverage: $(STAMP)
	rm -f .coverage .coverage.*
	$(BIN)/python -m coverage run -m pytest
	$(BIN)/python -m coverage combine -q
	$(BIN)/python -m coverage report

# mutation testing of the safety-critical modules (long: not part of make test);
# MODULES=afep_sumo/core/safety.py narrows it, MAX=N samples at most N mutants per module
mutate: $(STAMP)
	$(BIN)/python tests/mutation.py mutants $(MODULES) $(if $(MAX),--max $(MAX)) --report mutation-report.md

# the planted changes of issue 12: each must be killed
planted: $(STAMP)
	$(BIN)/python tests/mutation.py planted

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

# ruff and mypy on everything (settings in pyproject.toml [tool.ruff], [tool.mypy])
lint: $(STAMP)
	$(BIN)/ruff check afep_sumo tests benchmarks
	$(BIN)/mypy afep_sumo

clean-venv:
	rm -rf $(VENV)
