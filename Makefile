# Set-up, demo and tests. Every target installs what it needs into .venv first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip --disable-pip-version-check
SETUP_STAMP := $(VENV)/.stamp-runtime
TRAIN_STAMP := $(VENV)/.stamp-train
EVAL_STAMP := $(VENV)/.stamp-eval
DEMO_OUT ?= out/demo

.PHONY: setup setup-train demo test test-compat bench eval clean

setup: $(SETUP_STAMP)

$(SETUP_STAMP): requirements/runtime.txt setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q -r requirements/runtime.txt
	$(PIP) install -q --no-deps -e .
	touch $@

setup-train: $(TRAIN_STAMP)

$(TRAIN_STAMP): $(SETUP_STAMP) requirements/train.txt requirements/test.txt requirements/eval.txt
	$(PIP) install -q -r requirements/train.txt -r requirements/test.txt
	touch $@

$(EVAL_STAMP): $(SETUP_STAMP) requirements/eval.txt
	$(PIP) install -q -r requirements/eval.txt
	touch $@

demo: $(SETUP_STAMP)
	$(VENV)/bin/caustic-ros demo --output $(DEMO_OUT) --overwrite

test: $(TRAIN_STAMP)
	$(PY) -m pytest tests

# The tests again under what an apt-installed ROS 2 Jazzy (Ubuntu 24.04) runs the package with:
# Python 3.12 where one is found, numpy 1.26.4 and OpenCV 4.6 (requirements/compat.txt), in
# .venv-compat. Training needs torch, which is not installed there: tests/train and the two
# eval --cross-family tests (they train) are left out.
COMPAT_VENV := .venv-compat
COMPAT_PY := $(COMPAT_VENV)/bin/python
COMPAT_STAMP := $(COMPAT_VENV)/.stamp-compat
COMPAT_PYTHON ?= $(firstword $(foreach p,python3.12 $(wildcard $(HOME)/.pyenv/versions/3.12*/bin/python3.12),\
	$(if $(shell $(p) -c "" 2>/dev/null && echo ok),$(p))) $(PYTHON))

$(COMPAT_STAMP): requirements/compat.txt setup.py
	test -x $(COMPAT_PY) || $(COMPAT_PYTHON) -m venv $(COMPAT_VENV)
	$(COMPAT_PY) -m pip --disable-pip-version-check install -q -r requirements/compat.txt
	$(COMPAT_PY) -m pip --disable-pip-version-check install -q --no-deps -e .
	touch $@

test-compat: $(COMPAT_STAMP)
	@$(COMPAT_PY) -c "import sys, numpy, cv2; print('test-compat: Python', sys.version.split()[0], \
		'numpy', numpy.__version__, 'OpenCV', cv2.__version__)"
	$(COMPAT_PY) -m pytest tests --ignore=tests/train -k "not cross_family"

bench: $(EVAL_STAMP)
	$(VENV)/bin/caustic-ros bench

eval: $(EVAL_STAMP)
	$(VENV)/bin/caustic-ros eval

clean:
	rm -rf out .pytest_cache build *.egg-info
