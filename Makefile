# make run   - set up .venv and run the main job (a demo simulation that writes a figure)
# make test  - set up .venv and run the test suite (fast set; `make test-all` adds slow ones)
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= out

.PHONY: install run test test-all bench lint clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $@

install: $(VENV)/.installed

run: install
	$(VENV)/bin/ac2mpc simulate --controller open-loop --throttle 0.6 --start 0.5 \
		--terrain terrain-1 --duration 20 --out $(OUT)/demo

test: install
	$(PY) -m pytest -q

test-all: install
	$(PY) -m pytest -q -m "slow or not slow"

bench: install
	$(PY) benchmarks/plant_speed.py
	$(PY) benchmarks/chrono_comparison.py

lint: install
	$(VENV)/bin/ruff check src tests benchmarks

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
