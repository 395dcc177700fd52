# Set-up, demo and tests. Every target installs what it needs into .venv first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip --disable-pip-version-check
SETUP_STAMP := $(VENV)/.stamp-runtime
TRAIN_STAMP := $(VENV)/.stamp-train
DEMO_OUT ?= out/demo

.PHONY: setup setup-train demo test bench eval clean

setup: $(SETUP_STAMP)

$(SETUP_STAMP): requirements/runtime.txt setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q -r requirements/runtime.txt
	$(PIP) install -q --no-deps -e .
	touch $@

setup-train: $(TRAIN_STAMP)

$(TRAIN_STAMP): $(SETUP_STAMP) requirements/train.txt requirements/test.txt
	$(PIP) install -q -r requirements/train.txt -r requirements/test.txt
	touch $@

demo: $(SETUP_STAMP)
	$(VENV)/bin/caustic-ros demo --output $(DEMO_OUT) --overwrite

test: $(TRAIN_STAMP)
	$(PY) -m pytest tests

bench: $(SETUP_STAMP)
	$(VENV)/bin/caustic-ros bench

eval: $(SETUP_STAMP)
	$(VENV)/bin/caustic-ros eval

clean:
	rm -rf out .pytest_cache build *.egg-info
