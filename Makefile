# hstrain: `make demo` and `make test` set themselves up from scratch.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= runs/demo

.PHONY: setup test demo bench lint clean reproduce screenshots

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

test: setup
	$(PY) -m pytest

demo: setup
	$(VENV)/bin/hstrain reproduce $(OUT) --quick

bench: setup
	$(PY) -m pip install --quiet -e '.[dev,bench]'
	$(PY) bench/run_all.py

lint: setup
	$(VENV)/bin/ruff check hstrain_cli tests bench tools
	$(VENV)/bin/ruff format --check hstrain_cli tests bench tools

reproduce: setup
	$(VENV)/bin/hstrain reproduce runs/reproduce $(REPRODUCE_ARGS)

# Developers only (not CI): needs Debian's chromium and xvfb (docs/recordings.md).
screenshots: setup
	$(PY) tools/screenshots.py

clean:
	rm -rf $(VENV) runs .pytest_cache build *.egg-info
	rm -rf "$${XDG_CACHE_HOME:-$$HOME/.cache}/hstrain"  # numba's compiled kernels (docs/performance.md)
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
