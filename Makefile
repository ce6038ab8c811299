# BTC — Bidirectional Thrust Control. `make test` and `make demo` set everything up on a fresh clone.
SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
ROOT := $(CURDIR)
VENV := $(ROOT)/.venv
PY ?= python3
WS := $(ROOT)/ros2_ws
ENV := source $(ROOT)/tools/env.sh
VENV_STAMP := $(VENV)/.stamp-requirements
BUILD_STAMP := $(WS)/install/.stamp-build
SRC_FILES := $(shell find src -type f \( -name '*.py' -o -name '*.msg' -o -name '*.srv' -o -name '*.yaml' \
	-o -name 'package.xml' -o -name 'CMakeLists.txt' -o -name 'setup.cfg' -o -name '*.pt' \) 2>/dev/null) \
	$(wildcard ros2_ws/colcon/*)
PYTEST_ARGS ?=

.PHONY: setup venv build test test-unit lint demo bench soak results clean distclean help

help:
	@echo "make setup      create .venv (pinned wheels from requirements.txt) and colcon-build ros2_ws"
	@echo "make test       setup if needed, then ruff + every test in src/*/test and tests/ (real DDS, random ROS_DOMAIN_ID)"
	@echo "make test-unit  setup if needed, then ruff + the pure-core tests only (not integration, replay or slow: no DDS)"
	@echo "make demo       setup if needed, then run Exp 1, Exp 2 and Exp 3 through the node graph (bags + figures in out/)"
	@echo "make bench      run every benchmark in bench/ and print one table (and the real-time targets)"
	@echo "make soak       the 10-minute soak of the real-time graph at 2x CPU load (bench/bench_soak.py)"
	@echo "make results    regenerate the flip decision's data set, model, thresholds and sweep tables (hours)"
	@echo "make clean      remove the colcon build/install/log; make distclean also removes .venv"

setup: $(BUILD_STAMP)
venv: $(VENV_STAMP)

$(VENV_STAMP): requirements.txt
	@test -x $(VENV)/bin/python || $(PY) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade "pip==26.3" "setuptools==79.0.1"
	$(VENV)/bin/python -m pip install --quiet -r requirements.txt
	@touch $@

build: $(BUILD_STAMP)
$(BUILD_STAMP): $(VENV_STAMP) $(SRC_FILES)
	cd $(WS) && unset AMENT_PREFIX_PATH CMAKE_PREFIX_PATH COLCON_PREFIX_PATH && $(ENV) && flock $(WS)/.build.lock colcon build
	@touch $@

lint: $(VENV_STAMP)
	$(ENV) && ruff check .

test: $(BUILD_STAMP) lint
	$(ENV) && export ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$(( (RANDOM % 100) + 1 ))} \
	  && echo "ROS_DOMAIN_ID=$$ROS_DOMAIN_ID" && python -m pytest $(PYTEST_ARGS)

# The pure cores: no rclpy, no node processes (conftest.py fails an unmarked test that reaches for either).
test-unit: $(BUILD_STAMP) lint
	$(ENV) && python -m pytest -m "not integration and not replay and not slow" $(PYTEST_ARGS)

demo: $(BUILD_STAMP)
	$(ENV) && export ROS_DOMAIN_ID=$${ROS_DOMAIN_ID:-$$(( (RANDOM % 100) + 1 ))} && rm -rf out/demo && python -m btc_bringup.demo --out out/demo

bench: $(BUILD_STAMP)
	$(ENV) && python bench/run_all.py

soak: $(BUILD_STAMP)
	$(ENV) && python bench/bench_soak.py --minutes 10 --load 2 --json bench/out/bench_soak_10min.json

results: $(BUILD_STAMP)
	$(ENV) && bash tools/make_results.sh

clean:
	rm -rf $(WS)/build $(WS)/install $(WS)/log

distclean: clean
	rm -rf $(VENV)
