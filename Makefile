# Two entry points (see README):  `make demo`  and  `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: venv demo lint test test-fast bench mutate coverage clean

$(BIN)/.installed: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev,report]'
	touch $@

venv: $(BIN)/.installed

demo: venv
	$(BIN)/powerbot run --lockstep --trajectory seed000-circle-compact --controller linearizing --velocity-source enn --duration 60 --log out/demo.jsonl --force
	$(BIN)/powerbot report out/demo.jsonl --out out/report

# the gates: ruff (rule set in pyproject.toml) and mypy --strict on every package; a finding
# fails. `make test` runs them first, so CI (.ci/run = make test) does.
lint: venv
	$(BIN)/ruff check --no-fix .
	tools/typecheck

# the suite in parallel (pytest-xdist): one worker per core (nproc, at most 8; JOBS=0 runs
# it in this process); --dist loadgroup keeps an xdist_group on one worker (tests sharing a
# module fixture: the wheel's venv, ...), and tests/conftest.py hands out the long tests first
JOBS ?= $(shell n=$$(nproc 2>/dev/null || echo 2); [ $$n -gt 8 ] && n=8; echo $$n)
test: lint
	$(BIN)/pytest -q -n $(JOBS) --dist loadgroup --no-loadscope-reorder

# the fast subset: no real-time, subprocess or peer tests (README, Tests)
test-fast: venv
	$(BIN)/pytest -q -m "not slow"

# mutation testing (cosmic-ray) of the wire and safety modules; edits sources in place while
# it runs, so use a checkout you are not editing. Not part of `make test`. MODULES=... limits it.
mutate: venv
	$(BIN)/pip install -q -e '.[mutate]'
	$(BIN)/python tools/mutate.py $(MODULES)

# line coverage per package, subprocesses included (COVERAGE_PROCESS_START + a .pth in .venv)
COV_PTH = $(shell $(BIN)/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])' 2>/dev/null)/powerbot-coverage.pth
coverage: venv
	rm -rf out/coverage && mkdir -p out/coverage
	echo 'import coverage; coverage.process_startup()' > $(COV_PTH)
	COVERAGE_PROCESS_START=$(CURDIR)/pyproject.toml POWERBOT_COVERAGE_DIR=$(CURDIR)/out/coverage \
		$(BIN)/pytest -q $(PYTEST_ARGS); \
		rc=$$?; rm -f $(COV_PTH); \
		POWERBOT_COVERAGE_DIR=$(CURDIR)/out/coverage $(BIN)/python -m coverage combine -q; \
		POWERBOT_COVERAGE_DIR=$(CURDIR)/out/coverage $(BIN)/python tools/coverage_by_package.py; \
		exit $$rc

bench: venv
	$(BIN)/python -m benchmarks

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis .mypy_cache .ruff_cache
