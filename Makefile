# imgep: the pipeline from simulated rollouts to tables. `make help` lists the targets.
SHELL := /bin/bash
.DELETE_ON_ERROR:

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
IMGEP := $(VENV)/bin/imgep
STAMP := $(VENV)/.installed

SEEDS := 0 1 2 3 4
ALGOS := rpe rge-efr mge-efr
CONTROLLERS := dmp rbf
EPISODES := 10000
RUNS := data/runs/issue2
RUN_DIRS := $(foreach c,$(CONTROLLERS),$(foreach a,$(ALGOS),$(foreach s,$(SEEDS),$(RUNS)/$(c)/$(a)/seed$(s))))

.PHONY: help setup test lint bench coverage-table clean-results
help:
	@echo "make setup           create $(VENV) from environment.lock and install imgep into it"
	@echo "make coverage-table  seeds 0-4 x {rpe, rge-efr, mge-efr} x {dmp, rbf}, 10,000 episodes: final coverage"
	@echo "make test            the test suite (what .ci/run runs)"
	@echo "make bench           speed benchmarks (episodes/s, observations/s, ratios to the authors' code)"
	@echo "make lint            ruff"
	@echo "make clean-results   delete generated runs and tables (never robot_logs/)"

setup: $(STAMP)
$(STAMP): environment.lock pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet -r environment.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

test: $(STAMP)
	$(PY) -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks

bench: $(STAMP)
	$(PY) benchmarks/bench.py

# One run per folder; a folder counts as built once its run.json exists (written last, atomically).
$(RUNS)/%/run.json: $(STAMP)
	$(eval parts := $(subst /, ,$*))
	$(IMGEP) explore --algo $(word 2,$(parts)) --controller $(word 1,$(parts)) --episodes $(EPISODES) \
	  --seed $(patsubst seed%,%,$(word 3,$(parts))) --out $(RUNS)/$* --overwrite --no-progress

data/tables/coverage_issue2.md: $(addsuffix /run.json,$(RUN_DIRS))
	@mkdir -p $(@D)
	$(PY) benchmarks/coverage_table.py $(RUNS) > $@.part && mv $@.part $@

coverage-table: data/tables/coverage_issue2.md
	@cat $<

clean-results:
	rm -rf data/runs data/tables figures/*
