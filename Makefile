# Two commands on a fresh clone: `make train` and `make test`.
# VENV may point outside the clone (CI keeps one under ~/.cache); a new clone always runs the pip install
# step, so CI's clean clone installs every run and a missing dependency fails.
VENV ?= .venv
PY := $(VENV)/bin/python
ARGS ?=
# pytest-xdist processes for `make test` (auto: one per core; 0: the suite in this one process)
TEST_WORKERS ?= auto

# The clone's record that it installed itself into $(VENV): train, test and lint run pip only without
# it, or when pyproject.toml, the environment or its editable install (which another clone sharing VENV
# rewrites) is newer; `make install` always runs pip.
INSTALLED := .cache/installed/$(subst /,_,$(abspath $(VENV)))
EDITABLE_FINDER := $(wildcard $(VENV)/lib/python*/site-packages/__editable___mmnet_*_finder.py)
define pip_install
	$(PY) -m pip install -q -e '.[dev]'
	@mkdir -p $(dir $(INSTALLED)) && touch $(INSTALLED)
endef

.PHONY: install train test lint clean-cache

$(VENV)/pyvenv.cfg:
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip

$(INSTALLED): pyproject.toml $(VENV)/pyvenv.cfg $(EDITABLE_FINDER)
	$(pip_install)

install: $(VENV)/pyvenv.cfg
	$(pip_install)

train: $(INSTALLED)
	$(PY) train.py $(ARGS)

test: $(INSTALLED)
	$(PY) -m pytest -q -n $(TEST_WORKERS) $(ARGS)

lint: $(INSTALLED)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/lint-imports --no-cache

clean-cache:
	rm -rf .cache/features
