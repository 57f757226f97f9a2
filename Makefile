# make run   - set up .venv and run the main job: a quick reproduction of the paper
# make test  - set up .venv, check the import layers (import-linter, pyproject.toml) and run
#              the test suite (fast set; `make test-all` adds slow ones)
#              (the dev extra includes Ray, for the test of `--executor ray`)
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= out
EXTRAS ?= dev

.PHONY: install run reproduce test test-all bench lint clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[$(EXTRAS)]'
	touch $@

install: $(VENV)/.installed

run: install
	$(VENV)/bin/ac2mpc reproduce --quick --out $(OUT)/reproduce-quick
	@echo "report: $(OUT)/reproduce-quick/summary.md (figures in $(OUT)/reproduce-quick/figures)"

reproduce: install
	$(VENV)/bin/ac2mpc reproduce --out $(OUT)/reproduce

test: install
	$(VENV)/bin/lint-imports --no-cache
	$(PY) -m pytest -q

test-all: install
	$(PY) -m pytest -q -m "slow or not slow"

bench: install
	$(PY) benchmarks/plant_speed.py
	$(PY) benchmarks/chrono_comparison.py
	$(PY) benchmarks/mpc_speed.py
	$(PY) benchmarks/agent_speed.py

lint: install
	$(VENV)/bin/ruff check src tests benchmarks

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
