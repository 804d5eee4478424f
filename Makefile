# Two commands on a fresh machine: `make demo` and `make test`.
# Both create .venv when missing. The demo installs the runtime only (no torch);
# the tests add the training extra (torch 2.14.1 / torchvision 0.29.1, which pip
# takes from this machine's disk), Mitsuba 3 (the physically based renderer) and pytest.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: demo test test-slow install install-train llvm clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(VENV)/.runtime: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e .
	touch $@

$(VENV)/.train: pyproject.toml $(VENV)/.runtime
	$(BIN)/pip install -q -e '.[train,test,pbr,rl]'
	touch $@

# The slow tests include a study on a local Ray cluster (the optional ray extra).
$(VENV)/.ray: pyproject.toml $(VENV)/.train
	$(BIN)/pip install -q -e '.[ray]'
	touch $@

install: $(VENV)/.runtime
install-train: $(VENV)/.train

# Mitsuba's fast JIT variant (llvm_ad_rgb, which d435-pbr needs) wants libLLVM >= 19;
# Debian ships it as libllvm19. Installed when possible (root with apt-get); otherwise
# Mitsuba runs scalar_rgb and the d435-pbr tests skip, with a note here.
llvm:
	@ls /usr/lib/*/libLLVM-19.so* /usr/lib/*/libLLVM.so.19* >/dev/null 2>&1 || \
	  { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null && \
	    apt-get update -qq >/dev/null && apt-get install -y -qq libllvm19 >/dev/null; } || \
	  echo "note: libLLVM 19 not found and not installable; Mitsuba uses scalar_rgb, d435-pbr tests skip"

demo: $(VENV)/.runtime
	$(BIN)/optigeo demo --out runs/demo

test: $(VENV)/.train llvm
	$(BIN)/python -m pytest -q

test-slow: $(VENV)/.ray llvm
	$(BIN)/python -m pytest -q -m slow

clean:
	rm -rf $(VENV) runs .pytest_cache
