# imgep: the DAG from simulated rollouts to figures, statistics and the reproduction report. `make help` lists it.
#
#   dataset -> VAE and beta-VAE -> campaigns (runs) -> aggregation -> notebooks (figures, statistics) -> report
#   robot_logs/ (archived robot logs, read as they are) -> notebooks 06, 07 (Figures 6, 7, robot tests) -> report
#
# `make robot-logs` regenerates the archived simulated robot logs (never run by `make figures`):
#   robot dataset -> robot VAE -> robot runs (imgep capture --robot sim) -> imgep robot-archive -> robot_logs/
#
# Each step is a file target written atomically, so an interrupted build resumes where it stopped and `make -j2`
# runs independent steps side by side. PROFILE picks the scale: paper (default), quick, tiny (campaigns/PROFILE/).
SHELL := /bin/bash
.DELETE_ON_ERROR:
.SECONDARY:

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
IMGEP := $(VENV)/bin/imgep
STAMP := $(VENV)/.installed

PROFILE ?= paper
PROFILE_FILE := campaigns/$(PROFILE)/profile.mk
ifeq ($(wildcard $(PROFILE_FILE)),)
$(error PROFILE=$(PROFILE): no $(PROFILE_FILE); profiles: $(notdir $(wildcard campaigns/*)))
endif
include $(PROFILE_FILE)

JOBS ?= 2
WORKERS ?= 2
DATA ?= data
D := $(DATA)/$(PROFILE)
FIGURES ?= $(if $(filter paper,$(PROFILE)),figures,figures/$(PROFILE))
REPORT ?= $(if $(filter paper,$(PROFILE)),paper/REPRODUCTION.md,paper/REPRODUCTION-$(PROFILE).md)
CLAIMS := paper/claims.toml

DATASET := $(D)/datasets/uniform.npz
MODELS := $(D)/models/betavae.npz $(D)/models/vae.npz
RESULTS := $(foreach c,$(CAMPAIGNS),$(D)/$(c)/results.json)
# BEYOND: the campaign of the conditions beyond the paper (the report's "Beyond the paper"), or empty; each
# profile sets its default (the paper profile leaves it out of its time budget: `make figures BEYOND=beyond`)
BEYOND ?= $(BEYOND_DEFAULT)
BEYOND_RESULTS := $(foreach c,$(BEYOND),$(D)/$(c)/results.json)
FIGS := $(FIGURES)/fig1_environment.json $(FIGURES)/fig2_goal_space.json \
  $(foreach c,$(CAMPAIGNS),$(FIGURES)/fig5_coverage_$(c).json $(FIGURES)/fig7_sim_scatter_$(c).json) \
  $(foreach c,$(CAMPAIGNS),$(FIGURES)/stats/welch_$(c).csv) \
  $(foreach c,$(BEYOND),$(FIGURES)/fig5_coverage_$(c).json $(FIGURES)/stats/welch_$(c).csv \
    $(FIGURES)/fig9_beyond_$(c).json)
# run a recipe's command timed into the build's log ($(D)/build-times.jsonl), for the critical path
TIMED = $(PY) -m imgep.buildtimes record $(D)/build-times.jsonl $@ $^ $| --
# run a notebook headlessly: $(call notebook,NOTEBOOK,EXECUTED-COPY-NAME,EXTRA-PARAMS). On one torch thread:
# notebooks run beside a campaign's workers, and torch's threads spin while they wait for a core (notebook 02 took
# 94 s there with the default two, 16 s alone); one thread also makes its floats independent of the core count
notebook = OMP_NUM_THREADS=1 $(TIMED) $(IMGEP) notebook $(1) --param profile=$(PROFILE) --param data=$(D) --param figures=$(FIGURES) $(3) \
  --out $(FIGURES)/notebooks/$(2).ipynb

.PHONY: FORCE help setup lock figures build-figures test lint bench clean-results
help:
	@echo "make figures [PROFILE=paper|quick|tiny]  everything: dataset, VAEs, campaigns, figures, statistics, report"
	@echo "make test                                 the test suite (what .ci/run runs)"
	@echo "make setup                                only create $(VENV) from environment.lock (hash-checked)"
	@echo "make lock                                 rewrite environment.lock's sha256 hashes from its pins (tools/lock.py)"
	@echo "make bench                                speed benchmarks (ratios to the authors' code, wall times, BLAS check)"
	@echo "make lint                                 ruff"
	@echo "make robot-logs                           regenerate the archived simulated robot logs in robot_logs/"
	@echo "make clean-results [PROFILE=...]          delete that profile's generated data and figures (never robot_logs/)"

# every file is checked against the lock's sha256 (a file republished under the same version is refused); the lock is
# complete, hence --no-deps, and all wheels, so nothing is built. imgep itself is installed apart: hash mode refuses -e.
setup: $(STAMP)
$(STAMP): environment.lock pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --require-hashes --no-deps --only-binary :all: -r environment.lock
	$(PY) -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $@

# re-resolve environment.lock's pins with pip and rewrite it with each file's sha256 (`tools/lock.py --help`)
lock:
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) tools/lock.py

# the main job: sets up the environment first, then builds with JOBS parallel steps, the trainings (the longest
# chain) first. make -j fills a free job slot with the next target down its list whose prerequisites are ready and
# passes over one still waiting for them until the end of the list, so a first step builds what the trainings wait
# for: their dataset, or (without MODEL_FREE_FIRST) the trainings themselves, so that each campaign, which waits
# for both models, is not passed over for every notebook. The paper profile needs no more: its model-free runs
# start when the VAE ends, and a step ending with the trainings would leave a core idle behind its last one.
figures: $(STAMP)
	@$(PY) -m imgep.buildtimes start $(D)/build-times.jsonl
	@$(MAKE) --no-print-directory -j$(JOBS) $(if $(MODEL_FREE_FIRST),$(DATASET),$(MODELS))
	@$(MAKE) --no-print-directory -j$(JOBS) build-figures
	@$(PY) -m imgep.buildtimes critical-path $(D)/build-times.jsonl
build-figures: $(REPORT)
	@echo "report: $(REPORT); figures: $(FIGURES)/"

$(DATASET): $(PROFILE_FILE) | $(STAMP)
	$(TIMED) $(IMGEP) dataset --env arm2balls --n $(DATASET_N) --seed 0 --out $@ --overwrite

# One torch thread per training, whatever -j says: the weights depend on the thread count. The dataset's last
# VALIDATION_N images are never trained on: each epoch records the held-out loss on them, and the VAE keeps, of
# VAE_CANDIDATES trainings (seeds 0, 1, ...), the one with the lowest held-out loss after VAE_SELECT_EPOCH epochs
# (default: all of them), and finishes only that one (images only, never positions). An interrupted training goes
# on from the state it keeps in MODEL.training/ every epoch (the same model as an uninterrupted one).
resume_training = $(if $(wildcard $@.training),--resume)
$(D)/models/vae.npz: $(DATASET) $(PROFILE_FILE)
	$(TIMED) $(IMGEP) train-vae --data $< --preset vae --epochs $(VAE_EPOCHS) --threads 1 --seed 0 \
	  --validation $(VALIDATION_N) --candidates $(VAE_CANDIDATES) $(if $(VAE_SELECT_EPOCH),--select-epoch $(VAE_SELECT_EPOCH)) \
	  --out $@ --overwrite $(resume_training) --no-progress
$(D)/models/betavae.npz: $(DATASET) $(PROFILE_FILE)
	$(TIMED) $(IMGEP) train-vae --data $< --preset betavae --epochs $(BETAVAE_EPOCHS) --threads 1 --seed 0 \
	  --validation $(VALIDATION_N) --out $@ --overwrite $(resume_training) --no-progress

# A campaign checks every run on each build (FORCE) and re-runs the missing, corrupt or stale ones; campaign.json
# is rewritten only when what it lists changes, so a re-run that restores identical data rebuilds nothing after it.
# With MODEL_FREE_FIRST (the default), the runs that need no trained model (RPE, EFR, Online) start once the VAE
# is trained, beside the longer beta-VAE training: the two trainings first, since the beta-VAE's chain is the
# build's longest, and one worker, so that the beta-VAE keeps a core of its own. A profile whose two trainings end
# together leaves it empty: each campaign then runs all its runs at once, on every worker, beside the notebooks.
MODEL_FREE_FIRST ?= yes
$(D)/%/model-free.done: campaigns/$(PROFILE)/%.toml | $(STAMP) $(D)/models/vae.npz
	$(TIMED) $(IMGEP) campaign $< --root $(@D) --workers $(MODEL_FREE_WORKERS) --model-free-only
	touch $@
MODEL_FREE_WORKERS := 1
# the beyond campaign's model-free runs (Online and Continual, hours of them) are its own critical path: all workers
$(D)/beyond/model-free.done: MODEL_FREE_WORKERS := $(WORKERS)
$(D)/%/campaign.json: campaigns/$(PROFILE)/%.toml $(MODELS) $(if $(MODEL_FREE_FIRST),$(D)/%/model-free.done) FORCE
	$(TIMED) $(IMGEP) campaign $< --root $(@D) --workers $(WORKERS)
FORCE:
$(D)/%/results.json: $(D)/%/campaign.json
	$(TIMED) $(IMGEP) aggregate $< --out $@

$(FIGURES)/fig1_environment.json: notebooks/01_environment_and_primitives.ipynb | $(STAMP)
	$(call notebook,$<,01_environment_and_primitives)
# the published weights, where a user imported them (README, "A reference condition from published weights")
IMPORTED := $(wildcard $(D)/models/authors-vae.npz $(D)/models/authors-betavae.npz)
$(FIGURES)/fig2_goal_space.json: notebooks/02_goal_space_learning.ipynb $(MODELS) $(IMPORTED)
	$(call notebook,$<,02_goal_space_learning)
$(FIGURES)/fig5_coverage_%.json: notebooks/03_figure5_coverage.ipynb $(D)/%/results.json
	$(call notebook,$<,03_figure5_coverage-$*,--param campaign=$*)
$(FIGURES)/fig7_sim_scatter_%.json: notebooks/04_figure7_sim_scatter.ipynb $(D)/%/results.json
	$(call notebook,$<,04_figure7_sim_scatter-$*,--param campaign=$*)
$(FIGURES)/stats/welch_%.csv: notebooks/05_statistics.ipynb $(D)/%/results.json $(CLAIMS)
	$(call notebook,$<,05_statistics-$*,--param campaign=$* --param claims=$(CLAIMS))
$(FIGURES)/fig9_beyond_%.json: notebooks/09_beyond_the_paper.ipynb $(D)/%/results.json
	$(call notebook,$<,09_beyond_the_paper-$*,--param campaign=$*)

# the robot figures read whatever logs ROBOT_LOGS holds (the archive, or real hardware's): never regenerated here
ROBOT_LOGS ?= robot_logs
ROBOT_LOG_FILES := $(wildcard $(ROBOT_LOGS)/*/manifest.json $(ROBOT_LOGS)/*/episodes.jsonl*)
ROBOT_MODEL := $(wildcard $(ROBOT_LOGS)/models/robot-vae.npz)
ROBOT_FIGS := $(if $(ROBOT_LOG_FILES),$(FIGURES)/fig6_robot_coverage.json $(FIGURES)/fig7_robot_scatter.json) \
  $(if $(ROBOT_MODEL),$(FIGURES)/fig8_robot_goal_space.json)
$(FIGURES)/fig6_robot_coverage.json: notebooks/06_figure6_robot_coverage.ipynb $(ROBOT_LOG_FILES) $(CLAIMS) | $(STAMP)
	$(call notebook,$<,06_figure6_robot_coverage,--param robot_logs=$(ROBOT_LOGS) --param claims=$(CLAIMS))
$(FIGURES)/fig7_robot_scatter.json: notebooks/07_figure7_robot_scatter.ipynb $(ROBOT_LOG_FILES) | $(STAMP)
	$(call notebook,$<,07_figure7_robot_scatter,--param robot_logs=$(ROBOT_LOGS))

$(FIGURES)/fig8_robot_goal_space.json: notebooks/08_robot_goal_space.ipynb $(ROBOT_MODEL) $(ROBOT_LOG_FILES) | $(STAMP)
	$(call notebook,$<,08_robot_goal_space,--param robot_logs=$(ROBOT_LOGS))

$(REPORT): $(CLAIMS) $(MODELS) $(RESULTS) $(BEYOND_RESULTS) $(FIGS) $(ROBOT_FIGS)
	$(TIMED) $(IMGEP) report --claims $(CLAIMS) $(foreach c,$(CAMPAIGNS),--campaign $(D)/$(c)/results.json \
	  $(FIGURES)/stats/welch_$(c).csv) $(foreach c,$(BEYOND),--beyond $(D)/$(c)/results.json \
	  $(FIGURES)/stats/welch_$(c).csv) --figures $(FIGURES) --out $@

# --- the archived simulated robot logs: 4 algorithms x ROBOT_SEEDS trials x ROBOT_EPISODES episodes ---------------
R := $(DATA)/robot
ROBOT_SEEDS ?= 0 1 2 3 4 5 6 7
ROBOT_EPISODES ?= 5000
ROBOT_DATASET_N ?= 10000
# 3,130 steps of 32: the robot VAE redraws the ball after about 1,500 (the robot's images are simpler than Arm-2-Balls').
# It keeps the recipe the archive was made with (today's initialisation, no KL warm-up: imgep.algorithms.ONLINE_RECIPE)
ROBOT_VAE_EPOCHS ?= 10
# the longest runs first (Online and Continual train their own VAE), the shortest last, so that the two job slots end
# together. Beyond the paper, RGE-Continual (retrained every ROBOT_RETRAIN_EVERY episodes) is archived compactly
# (no full trial: the archive stays within 50 MB); the rarity-biased conditions run by hand (`imgep capture`).
ROBOT_ALGOS := rge-continual rge-online rge-vae rge-efr rpe
ROBOT_RETRAIN_EVERY ?= 1000
ROBOT_RUNS := $(foreach a,$(ROBOT_ALGOS),$(foreach s,$(ROBOT_SEEDS),$(R)/runs/$(a)-s$(s)/done))
ROBOT_TIMED = $(PY) -m imgep.buildtimes record $(R)/build-times.jsonl $@ $^ $| --
# a run interrupted part-way resumes from its log
capture = $(ROBOT_TIMED) $(IMGEP) capture --robot sim --algo $(1) --episodes $(ROBOT_EPISODES) --seed $* --out $(@D) \
  $(2) --no-progress $(if $(wildcard $(@D)/manifest.json),--resume) && touch $@

.PHONY: robot-logs
robot-logs: $(STAMP)
	@$(PY) -m imgep.buildtimes start $(R)/build-times.jsonl
	@$(MAKE) --no-print-directory $(R)/datasets/arena.npz
	@$(MAKE) --no-print-directory -j$(JOBS) $(R)/archived.done
	@$(PY) -m imgep.buildtimes critical-path $(R)/build-times.jsonl
	@du -sh $(ROBOT_LOGS)
# The robot VAE's training is listed first so that it starts at once beside the first run: make -j takes up a
# prerequisite whose own prerequisites were still running only once the rest of the list is under way (so the
# dataset is built before, on its own). Each run is archived by a step of its own (two at a time); the archive also keeps the VAE
# (2 MB), for audits of RGE-VAE's goal space.
$(R)/archived.done: $(R)/models/robot-vae.npz $(ROBOT_RUNS:done=archived)
	mkdir -p $(ROBOT_LOGS)/models && cp $(R)/models/robot-vae.npz $(ROBOT_LOGS)/models/robot-vae.npz
	touch $@
$(R)/runs/%/archived: $(R)/runs/%/done
	$(ROBOT_TIMED) $(IMGEP) robot-archive $(@D) --out $(ROBOT_LOGS)
	touch $@
$(R)/runs/rge-continual-s%/archived: $(R)/runs/rge-continual-s%/done
	$(ROBOT_TIMED) $(IMGEP) robot-archive $(@D) --out $(ROBOT_LOGS) --full-trials 0
	touch $@
$(R)/datasets/arena.npz: | $(STAMP)
	$(ROBOT_TIMED) $(IMGEP) dataset --env ergojr-sim --n $(ROBOT_DATASET_N) --seed 0 --out $@ --overwrite
$(R)/models/robot-vae.npz: $(R)/datasets/arena.npz
	$(ROBOT_TIMED) $(IMGEP) train-vae --data $< --preset vae --architecture darlacnn --epochs $(ROBOT_VAE_EPOCHS) \
	  --init pytorch --anneal-steps 1 --threads 1 --seed 0 --out $@ --overwrite $(resume_training) --no-progress
$(R)/runs/rpe-s%/done: | $(STAMP)
	$(call capture,rpe)
$(R)/runs/rge-efr-s%/done: | $(STAMP)
	$(call capture,rge-efr)
$(R)/runs/rge-online-s%/done: | $(STAMP)
	$(call capture,rge-online)
$(R)/runs/rge-continual-s%/done: | $(STAMP)
	$(call capture,rge-continual,--retrain-every $(ROBOT_RETRAIN_EVERY))
$(R)/runs/rge-vae-s%/done: $(R)/models/robot-vae.npz
	$(call capture,rge-vae,--vae $<)

test: $(STAMP)
	$(PY) -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks tools
	$(VENV)/bin/ruff format --check src tests benchmarks tools

bench: $(STAMP)
	$(PY) benchmarks/bench.py $(wildcard $(DATA)/paper/models/vae.npz $(DATA)/paper/models/betavae.npz)
	$(PY) benchmarks/robot.py
	$(PY) benchmarks/dxl.py
	$(PY) benchmarks/pipeline.py
	$(PY) benchmarks/blas_check.py

# generated results of this profile only; robot_logs/ (raw archived data) is never touched by any target
clean-results:
	rm -rf $(D) $(if $(filter paper,$(PROFILE)),$(FIGURES)/*.png $(FIGURES)/*.pdf $(FIGURES)/*.json $(FIGURES)/stats $(FIGURES)/notebooks,$(FIGURES)) $(REPORT)
