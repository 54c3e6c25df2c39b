# dmg: two commands for a newcomer. `make demo` sets up (the first time) and runs the main job;
# `make test` sets up if needed and runs the linter and the whole test suite.
# Set-up is incremental: each step leaves a stamp in .venv/.stamps and reruns only when its inputs change.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMPS := $(VENV)/.stamps
MSGS_SRC := $(wildcard ros2_ws/src/dmg_msgs/msg/*.msg ros2_ws/src/dmg_msgs/srv/*.srv ros2_ws/src/dmg_msgs/action/*.action) \
            ros2_ws/src/dmg_msgs/CMakeLists.txt ros2_ws/src/dmg_msgs/package.xml
PY_PKGS := ros2_ws/src/dmg_perception ros2_ws/src/dmg_planner ros2_ws/src/dmg_executor robots/yumi
PY_PKG_META := $(foreach p,$(PY_PKGS),$(p)/setup.py $(p)/setup.cfg $(p)/package.xml)

.PHONY: setup demo test lint clean

setup: $(STAMPS)/editable

$(STAMPS)/apt: scripts/setup_apt.sh
	bash scripts/setup_apt.sh
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/venv:
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip==26.3
	@mkdir -p $(STAMPS) && touch $@

$(STAMPS)/pip: requirements.txt constraints.txt $(STAMPS)/venv $(STAMPS)/apt
	$(PY) -m pip install --quiet -r requirements.txt -c constraints.txt
	@touch $@

$(STAMPS)/msgs: $(MSGS_SRC) scripts/build_msgs.sh $(STAMPS)/pip
	bash scripts/build_msgs.sh
	@touch $@

$(STAMPS)/editable: $(PY_PKG_META) $(STAMPS)/msgs
	$(PY) -m pip install --quiet --no-deps --no-build-isolation $(foreach p,$(PY_PKGS),-e $(p))
	bash scripts/register_ament.sh $(PY_PKGS)
	@touch $@

demo: setup
	$(PY) scripts/demo.py

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

test: lint
	$(VENV)/bin/python -m pytest

clean:
	rm -rf $(VENV) ros2_ws/build
