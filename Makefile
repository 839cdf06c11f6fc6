# Two commands for a fresh machine:  `make demo`  and  `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
PIP     = $(VENV)/bin/pip
STAMP   = $(VENV)/.installed
BUILD  ?= build

.PHONY: venv install system-packages fmus demo test test-fast lint typecheck check bench report clean

venv: $(STAMP)

# Debian packages beside Python (gcc, libtbb12): installed as root, else named in a warning.
system-packages:
	@sh scripts/system-packages.sh

# The one dependency list is pyproject.toml (extra `all` = fmu + cosim + interop + dev).
$(STAMP): pyproject.toml | system-packages
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip
	@# setuptools says "Editable installation" on every editable install of a two-root layout
	PYTHONWARNINGS="ignore:Editable installation" $(PIP) install --quiet -e ".[all]"
	touch $(STAMP)

install: $(STAMP)

# The FMUs and the SSP are rebuilt whenever a model, an adapter or the builder changes.
FMU_SOURCES = build_fmus.py $(wildcard fmus/*.py fmus/builder/*.py fmus/shim/*.c) \
              $(shell find src/gyrostab -name '*.py' -o -name '*.toml')
$(BUILD)/GyroStabilizer.ssp: $(STAMP) $(FMU_SOURCES)
	$(PY) build_fmus.py --out $(BUILD)

fmus: $(BUILD)/GyroStabilizer.ssp

demo: fmus
	$(PY) -m cosim run $(BUILD)/GyroStabilizer.ssp --out results/demo

test: fmus
	$(PY) -m pytest -q

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow and not fmu and not interop"

lint: $(STAMP)
	$(VENV)/bin/ruff check .

typecheck: $(STAMP)
	$(VENV)/bin/mypy

check: lint typecheck

bench: fmus
	$(PY) bench/run_all.py

report: fmus
	$(PY) -m cosim report --out results/report

clean:
	rm -rf $(BUILD) results .pytest_cache
