# Two commands on a fresh machine: `make bench` (the bench on its default scenario, with report)
# and `make test` (the whole test suite). Both set up the virtual environment first if needed.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
OUT ?= out

.PHONY: venv bench test calibrate lint clean

venv: $(VENV)/.stamp

$(VENV)/.stamp: requirements.txt setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps -e .
	touch $@

bench: venv
	$(VENV)/bin/ceva-bench calibrate --json $(OUT)/calibration.json

test: venv
	$(PY) -m pytest -q test

lint: venv
	$(PY) -m pytest -q test/test_flake8.py test/test_pep257.py

clean:
	rm -rf build install log $(OUT) *.egg-info
