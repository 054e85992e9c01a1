# Skytether: the fresh-machine contract. `make demo` and `make test` do all the set-up.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DEVSTAMP := $(VENV)/.installed-dev
CHROMIUM := /usr/bin/chromium

.PHONY: demo test lint typecheck pytest install install-dev schema bench clean browser k8s-configs

# uv resolves and installs in parallel: a fresh dev install takes about a third of pip's time.
UV     := $(PY) -m uv pip install --quiet --python $(PY)

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet uv

$(STAMP): pyproject.toml | $(PY)
	$(UV) -e .
	touch $@

$(DEVSTAMP): pyproject.toml | $(PY)
	$(UV) -e '.[dev]'
	touch $@ $(STAMP)

install: $(STAMP)
install-dev: $(DEVSTAMP)

demo: $(STAMP)
	$(VENV)/bin/skytether demo

lint: $(DEVSTAMP)
	$(PY) -m ruff check .

typecheck: $(DEVSTAMP)
	$(PY) -m mypy schemas planners simulator services

# The console's browser tests drive Debian's Chromium (Playwright never downloads a browser).
browser:
	@test -x $(CHROMIUM) || { apt-get update && DEBIAN_FRONTEND=noninteractive \
	  apt-get install -y --no-install-recommends chromium chromium-driver; }

# Four workers on two cores: the end-to-end tests wait on real-time flights more than they compute.
PYTEST_WORKERS ?= 4
pytest: $(DEVSTAMP) browser
	$(PY) -m pytest -q -n $(PYTEST_WORKERS) --dist worksteal --durations=10

test: lint typecheck pytest

# kustomize reads files only below deploy/k8s/base: it gets copies of deploy/zenoh/.
k8s-configs:
	cp deploy/zenoh/*.json5 deploy/zenoh/users.txt deploy/k8s/base/zenoh/

schema: $(STAMP)
	$(VENV)/bin/skytether schema --out schemas/json

bench: $(STAMP)
	$(PY) benchmarks/longitudinal.py
	$(PY) benchmarks/planner.py
	$(PY) benchmarks/console.py

clean:
	rm -rf $(VENV) out .skytether .pytest_cache .mypy_cache .ruff_cache
