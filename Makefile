# Set-up and the two jobs of the README. Everything installs into .venv from PyPI.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
OUT    ?= out/reproduce

.PHONY: reproduce test bench lint clean

$(VENV)/.installed: pyproject.toml
	@echo "First run: creating $(VENV) and installing taskspace_fsmc with its dependencies from"
	@echo "PyPI, then compiling its C++ rollout kernel. This prints little and takes about 5"
	@echo "minutes (longer on a slow network or a busy machine); later runs start at once."
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade "pip>=24,<27"
	$(PY) -m pip install --quiet -e ".[test,bench]"
	touch $@

## reproduce: set up .venv and run the paper's three steps; writes $(OUT)/report.md
reproduce: $(VENV)/.installed
	$(VENV)/bin/taskspace-fsmc reproduce --out $(OUT) $(ARGS)

## test: set up .venv and run the test suite
test: $(VENV)/.installed
	$(PY) -m pytest -q

## bench: the optimizer benchmark against its peers (niapy: the bench extra; cma is a dependency)
bench: $(VENV)/.installed
	$(PY) -m benchmarks.optimizers

## lint: ruff, then mypy on the package (settings in pyproject.toml)
lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

clean:
	rm -rf $(VENV) out .pytest_cache
