# Two commands on a fresh clone: `make train` and `make test`.
# VENV may point outside the clone (CI keeps one under ~/.cache); every run still does the pip install step.
VENV ?= .venv
PY := $(VENV)/bin/python
ARGS ?=
# pytest-xdist processes for `make test` (auto: one per core)
TEST_WORKERS ?= auto

.PHONY: install train test lint bench clean-cache

$(PY):
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

install: $(PY)
	$(PY) -m pip install -q -e '.[dev]'

train: install
	$(PY) train.py $(ARGS)

test: install
	$(PY) -m pytest -q -n $(TEST_WORKERS) $(ARGS)

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports --no-cache

clean-cache:
	rm -rf .cache/features
