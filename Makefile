# `make demo` and `make test` set up .venv (pinned dependencies, the package in editable mode) on
# first use, then run. The set-up is redone only when a requirements or packaging file changes.

PYTHON ?= python3
VENV := .venv
VENV_PYTHON := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PIP_VERSION := 26.3
PYTEST_ARGS ?= -q
BENCHES := $(wildcard bench/*.py)

.DEFAULT_GOAL := test
.PHONY: demo test bench report venv clean distclean

demo: $(STAMP)
	$(VENV)/bin/crowdnav demo

test: $(STAMP)
	$(VENV_PYTHON) -m pytest $(PYTEST_ARGS) test/

# The paper's evaluation: every shipped model on the 500 test cases of its experiments (only where
# results/ is missing or from another checkpoint), then Fig. 5/6/7, Table I, results/README.md.
report: $(STAMP)
	$(VENV)/bin/crowdnav report --evaluate --fig7-cases 0,1

# Each benchmark script runs on its own; the first failure stops the target.
bench: $(STAMP)
	@test -n "$(BENCHES)" || { echo "error: no bench/*.py scripts" >&2; exit 1; }
	@set -e; for script in $(BENCHES); do echo "== $$script"; $(VENV_PYTHON) $$script; done

venv: $(STAMP)

$(VENV_PYTHON):
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null || { \
		echo "error: '$(PYTHON)' must be Python >= 3.11 (found: $$($(PYTHON) --version 2>&1)); run e.g. 'make PYTHON=python3.11 $(MAKECMDGOALS)'" >&2; \
		exit 1; }
	$(PYTHON) -m venv $(VENV) && $(VENV_PYTHON) -m pip install --quiet pip==$(PIP_VERSION) \
		|| { rm -rf $(VENV); exit 1; }

# --no-build-isolation: build with the pinned setuptools of the venv, offline.
$(STAMP): requirements.txt requirements-dev.txt setup.py setup.cfg package.xml | $(VENV_PYTHON)
	$(VENV_PYTHON) -m pip install --quiet -r requirements-dev.txt
	$(VENV_PYTHON) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

# Build and test leftovers; distclean also removes the virtual environment.
clean:
	rm -rf build install log .pytest_cache *.egg-info
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
