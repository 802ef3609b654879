# Two entry points for a fresh machine: `make demo` and `make test` (each sets up .venv).
PYTHON ?= python3
VENV ?= .venv
# pytest-xdist workers: the suite is mostly single-threaded compilation, so 2 workers
# use both of CI's 2 cores (TEST_WORKERS=0 runs it in one process).
TEST_WORKERS ?= 2
PY := $(VENV)/bin/python

.PHONY: demo demo-check test setup clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test,video]'
	touch $@

setup: $(VENV)/.installed

demo: $(VENV)/.installed
	$(VENV)/bin/mjxnav demo --out runs/demo

# CI: the demo, and its table against the README's (docs/DEVELOPING.md).
demo-check: $(VENV)/.installed
	$(VENV)/bin/mjxnav demo --out runs/demo --check README.md

test: $(VENV)/.installed
	MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa $(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

clean:
	rm -rf $(VENV) .jax_cache .pytest_cache runs/demo
