# Two commands do everything on a fresh machine: `make run` (the main job) and `make test` (the
# fast tier; `make test-all` adds the slow one: subprocess, compile, launcher, dashboard, kill,
# wheel and training tests, `@pytest.mark.slow`).
PY      ?= python3
VENV    ?= .venv
PYTHON  := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
TORCH   ?= torch==2.13.0
export WANDB_MODE ?= offline
export OMP_NUM_THREADS ?= 1

# `make dashboard [PORT=6006] [LOGDIRS="outputs multirun results"]`: TensorBoard on 127.0.0.1
# over the TensorBoard event files found under LOGDIRS (`make run`'s results/dashboard/, and
# runs with logger=tensorboard).
PORT    ?= 6006
LOGDIRS ?= outputs multirun results
comma   := ,
space   := $(subst ,, )
LOGDIR_SPEC = $(subst $(space),$(comma),$(strip $(foreach d,$(LOGDIRS),$(notdir $(patsubst %/,%,$(d))):$(d))))

# pytest in parallel (pytest-xdist, one worker per core), each test file on one worker (its
# module fixtures built once)
PYTEST   = $(PYTHON) -m pytest -n auto --dist loadfile
DOCTESTS = --doctest-modules cascade_rl

.PHONY: venv run test test-slow test-all lint bench demo clean dashboard

venv: $(STAMP)

$(STAMP): pyproject.toml setup.py
	test -x $(PYTHON) || $(PY) -m venv $(VENV)
	$(PYTHON) -m pip install -q --upgrade pip
	$(PYTHON) -m pip install -q $(TORCH)
	$(PYTHON) -m pip install -q -e ".[dev]"
	touch $(STAMP)

run: $(STAMP)
	$(PYTHON) -m cascade_rl.main

test: $(STAMP)
	$(PYTEST) -m "not slow" tests $(DOCTESTS)

# exit 5 (no test collected) is no failure here: a suite may have no slow test
test-slow: $(STAMP)
	$(PYTEST) -m slow tests || test $$? -eq 5

test-all: test test-slow

lint: $(STAMP)
	$(PYTHON) -m ruff check cascade_rl tests benchmarks examples docs/figures setup.py

dashboard: $(STAMP)
	$(VENV)/bin/tensorboard --logdir_spec "$(LOGDIR_SPEC)" --host 127.0.0.1 --port $(PORT)

bench: $(STAMP)
	$(PYTHON) benchmarks/env_throughput.py

clean:
	rm -rf $(VENV) outputs multirun results build dist
