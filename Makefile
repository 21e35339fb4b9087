# Quick start:  make demo   (set up .venv, run the main job)
#               make test   (set up .venv, run the whole test suite)
PYTHON ?= python3
VENV ?= .venv
# The CPU build; on a GPU machine install the torch you want first, e.g. TORCH=torch==2.13.0+cu126.
TORCH ?= torch==2.13.0
PLUGINS := $(sort $(dir $(wildcard plugins/robots/*/pyproject.toml plugins/costs/*/pyproject.toml plugins/planners/*/pyproject.toml)))
BIN := $(VENV)/bin
STAMP := $(VENV)/.rac-installed

export MUJOCO_GL ?= egl

.PHONY: setup demo test plugins-test dist clean

setup: $(STAMP)

$(STAMP): pyproject.toml $(addsuffix pyproject.toml,$(PLUGINS))
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -c "import torch" 2>/dev/null || $(BIN)/python -m pip install -q "$(TORCH)"
	$(BIN)/python -m pip install -q -e ".[test]" $(addprefix -e ,$(PLUGINS))
	touch $@

# SO-101 -> Franka zero-shot transfer end to end (25-40 min on 2 CPU cores); report in runs/<timestamp>/.
demo: setup
	$(BIN)/rac plugins
	$(BIN)/rac demo

test: setup
	$(BIN)/python -m pytest -q

plugins-test: setup
	@for p in $(PLUGINS); do echo "== $$p"; $(BIN)/python -m pytest -q $$p || exit 1; done

# Wheels of rac-core and every plugin: `pip install --find-links dist rac-robot-franka` pulls in rac-core.
dist: setup
	$(BIN)/python -m pip wheel -q --no-deps --no-build-isolation -w dist . $(PLUGINS)

clean:
	rm -rf $(VENV) .pytest_cache dist
