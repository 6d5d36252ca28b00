# VIRDAS-ROS: every target sets up whatever is missing first (tools/setup.sh is idempotent).
VENV ?= .venv
PYTHON := $(VENV)/bin/python
PYTEST_ARGS ?=

.PHONY: setup test lint demo bench clean help

help:
	@echo "make demo   run the main job (sets up first)"
	@echo "make test   run the test suite (sets up first)"
	@echo "make lint   ruff and mypy as configured in pyproject.toml"
	@echo "make bench  run the benchmarks (bench/report.md, bench/lockstep_report.md)"
	@echo "make setup  create $(VENV), install pinned wheels, build virdas_msgs, install virdas_ros"
	@echo "make clean  remove build/ and out/ (keeps $(VENV))"

setup:
	@bash tools/setup.sh

test: setup
	$(PYTHON) -m pytest $(PYTEST_ARGS)

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

demo: setup
	$(VENV)/bin/virdas demo $(if $(OUT),--out $(OUT))

bench: setup
	$(PYTHON) bench/run_all.py
	$(PYTHON) bench/lockstep_replay.py

clean:
	rm -rf build out
