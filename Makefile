# imgep: the pipeline from simulated rollouts to tables. `make help` lists the targets.
SHELL := /bin/bash
.DELETE_ON_ERROR:

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
IMGEP := $(VENV)/bin/imgep
STAMP := $(VENV)/.installed

SEEDS := 0 1 2 3 4
ALGOS := rpe rge-efr mge-efr rge-vae rge-online rge-betavae mge-betavae
CONTROLLERS := dmp rbf
EPISODES := 10000
RUNS := data/runs/sim
DATASET := data/datasets/arm2balls_uniform.npz
RUN_RECORDS := $(foreach c,$(CONTROLLERS),$(foreach a,$(ALGOS),$(foreach s,$(SEEDS),$(RUNS)/$(c)/$(a)/seed$(s)/run.json)))

# the trained model each algorithm explores with (none for the engineered, random and online ones)
model_for = $(if $(filter rge-vae,$1),data/models/vae.npz,$(if $(filter %betavae,$1),data/models/betavae.npz))

.PHONY: help setup test lint bench coverage-table clean-results
help:
	@echo "make setup           create $(VENV) from environment.lock and install imgep into it"
	@echo "make coverage-table  dataset, VAE and beta-VAE, then seeds 0-4 x every algorithm x {dmp, rbf}: final coverage"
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

$(DATASET): $(STAMP)
	$(IMGEP) dataset --env arm2balls --n 10000 --seed 0 --out $@ --overwrite

data/models/%.npz: $(DATASET)
	$(IMGEP) train-vae --data $< --preset $* --seed 0 --out $@ --overwrite --no-progress

# One run per folder; a run counts as built once its run.json exists (written last, atomically).
define RUN_RULE
$(RUNS)/$(1)/$(2)/seed$(3)/run.json: $(STAMP) $(call model_for,$(2))
	$(IMGEP) explore --algo $(2) --controller $(1) --episodes $(EPISODES) --seed $(3) --out $$(@D) \
	  --overwrite --no-progress $(if $(call model_for,$(2)),--vae $(call model_for,$(2)))
endef
$(foreach c,$(CONTROLLERS),$(foreach a,$(ALGOS),$(foreach s,$(SEEDS),$(eval $(call RUN_RULE,$(c),$(a),$(s))))))

data/tables/coverage.md: $(RUN_RECORDS)
	@mkdir -p $(@D)
	$(PY) benchmarks/coverage_table.py $(RUNS) > $@.part && mv $@.part $@

coverage-table: data/tables/coverage.md
	@cat $<

clean-results:
	rm -rf data/runs data/tables data/datasets data/models figures/*
