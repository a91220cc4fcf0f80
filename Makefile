# The two commands of the README. Both set up .venv/ first (pinned, idempotent).
SHELL := /bin/bash
VENV := .venv
# DDS stays on loopback for everything make starts (the entry points also enforce it).
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

SETUP_INPUTS := requirements.txt constraints.txt scripts/bootstrap.sh scripts/fix_rosidl_cmake_paths.py \
	$(wildcard src/*/setup.py src/*/package.xml src/regrasp_interfaces/CMakeLists.txt \
	src/regrasp_interfaces/msg/* src/regrasp_interfaces/srv/* src/regrasp_interfaces/action/*)

.PHONY: setup demo test bench clean
setup: $(VENV)/.setup-done

$(VENV)/.setup-done: $(SETUP_INPUTS)
	bash scripts/bootstrap.sh
	touch $@

demo: setup
	$(VENV)/bin/regrasp demo

test: setup
	$(VENV)/bin/python -m pytest

bench: setup
	for part in sim perception belief planner grasp; do \
		$(VENV)/bin/regrasp bench $$part --json out/bench/$$part.json || exit 1; done

clean:
	rm -rf $(VENV) build out
