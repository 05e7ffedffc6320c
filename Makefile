# Two commands matter: `make demo` (set up, then run the main job) and `make test`
# (set up, then run the tests). Both bootstrap everything on a fresh Debian machine.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
PY := $(VENV)/bin/python
PYTEST_ARGS ?=

.PHONY: demo test test-slow perf system system-chromium clean

demo: $(STAMP)
	$(VENV)/bin/gmapd demo

test: $(STAMP) system-chromium
	$(PY) -m pytest -m "not slow" $(PYTEST_ARGS)

test-slow: $(STAMP) system-chromium
	$(PY) -m pytest -m slow $(PYTEST_ARGS)

perf: $(STAMP)
	$(VENV)/bin/gmapd perf

# Debian packages: libLLVM >= 16 for Dr.Jit's LLVM backend (bookworm's default 14/15 fail).
system:
	@if ls /usr/lib/*/libLLVM-1[6-9]*.so* /usr/lib/*/libLLVM-[2-9][0-9]*.so* /usr/lib/*/libLLVM.so.1[6-9]* /usr/lib/*/libLLVM.so.[2-9][0-9]* >/dev/null 2>&1; then \
	  echo "setup: libLLVM >= 16 present"; \
	else \
	  echo "setup: installing Debian libllvm19 for Dr.Jit"; \
	  apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q libllvm19; \
	fi

# Headless Chromium renders the HTML report in the browser test.
system-chromium:
	@command -v chromium >/dev/null 2>&1 || { echo "setup: installing Debian chromium"; \
	  apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium; }

$(STAMP): pyproject.toml | system
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

clean:
	rm -rf $(VENV) gmapd-out .pytest_cache
