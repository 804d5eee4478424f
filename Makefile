# Two commands on a fresh machine: `make demo` and `make test`.
# Both create .venv when missing. The demo installs the runtime only (no torch);
# the tests add the training extra (torch 2.14.1 / torchvision 0.29.1, which pip
# takes from this machine's disk), Mitsuba 3 (the physically based renderer) and pytest.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: demo test test-slow install install-train clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(VENV)/.runtime: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e .
	touch $@

$(VENV)/.train: pyproject.toml $(VENV)/.runtime
	$(BIN)/pip install -q -e '.[train,test,pbr]'
	touch $@

install: $(VENV)/.runtime
install-train: $(VENV)/.train

demo: $(VENV)/.runtime
	$(BIN)/optigeo demo --out runs/demo

test: $(VENV)/.train
	$(BIN)/python -m pytest -q

test-slow: $(VENV)/.train
	$(BIN)/python -m pytest -q -m slow

clean:
	rm -rf $(VENV) runs .pytest_cache
