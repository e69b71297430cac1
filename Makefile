# Two commands on a fresh machine: `make bench` (the bench on its default scenario, with report)
# and `make test` (the whole test suite). Both set up the virtual environment first if needed.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
OUT ?= out

.PHONY: venv bench test calibrate experiments lint clean

# The venv: the pinned requirements, the package (editable), then the plant's numba kernels
# compiled into their cache (python -m ceva_ros.core.warmup) so that no run starts by compiling.
venv: $(VENV)/.stamp

$(VENV)/.stamp: requirements.txt setup.py ceva_ros/nodes/registry.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps -e .
	$(PY) -m ceva_ros.core.warmup
	touch $@

# The main job: the node graph in the paper's wiring (the emulated hardware and the
# MicroAutoBox side as two processes, lockstep) on a cold start from -3 degC warming to
# 40 degC, with the paper's sensorless controller; records a bag, writes the JSON report and
# the Figure 13/14 view of the recording.
bench: venv
	mkdir -p $(OUT) && rm -rf $(OUT)/bag
	$(VENV)/bin/ceva-bench run --oil-temp -3 --ramp-to 40 --ramp-s 3 --cycles 30 \
	    --controller paper-sensorless --mode lockstep --groups bench --record $(OUT)/bag \
	    --report $(OUT)/report.json
	$(VENV)/bin/ceva-bench plot $(OUT)/bag --out $(OUT)/report.png

calibrate: venv
	$(VENV)/bin/ceva-bench calibrate --json $(OUT)/calibration.json

experiments: venv
	$(VENV)/bin/ceva-bench experiment all --out $(OUT)/experiments

test: venv
	$(PY) -m pytest -q test

lint: venv
	$(PY) -m pytest -q test/test_flake8.py test/test_pep257.py

clean:
	rm -rf build install log $(OUT) *.egg-info
