# Two entry points (see README):  `make demo`  and  `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: venv demo test bench clean

$(BIN)/.installed: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev,report]'
	touch $@

venv: $(BIN)/.installed

demo: venv
	$(BIN)/powerbot run --lockstep --trajectory seed000-circle-compact --controller linearizing --velocity-source enn --duration 60 --log out/demo.jsonl --force
	$(BIN)/powerbot report out/demo.jsonl --out out/report

test: venv
	$(BIN)/pytest -q

bench: venv
	$(BIN)/python -m benchmarks

clean:
	rm -rf $(VENV) out .pytest_cache .hypothesis
