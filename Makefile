# sitcost: learn situation-dependent arc costs from robot execution logs.
# `make` sets everything up and runs the pipeline on the embedded default dataset;
# `make test` runs the tests; `make help` lists the targets.

SHELL := /bin/bash
.DEFAULT_GOAL := all
.DELETE_ON_ERROR:
# no implicit rules: with 100,000 raw files as prerequisites, make would otherwise look for a
# way to remake each one (a no-op `make` took 29 s at 10,000 traces, 0.2 s without)
MAKEFLAGS += --no-builtin-rules
.SUFFIXES:

PYTHON   ?= python3
VENV     ?= .venv
DATASET  ?= default
DATA     ?= data/$(DATASET)
# worker processes: taken from make's -jN (default 1)
JOBS     ?= $(or $(patsubst -j%,%,$(filter -j%,$(MAKEFLAGS))),1)
# a Dask cluster for the per-trace stages and the tree fits: local, local:N or tcp://host:8786
SCHEDULER ?=
ON        = $(if $(SCHEDULER),--scheduler $(SCHEDULER),--jobs $(JOBS))
PY       := $(VENV)/bin/python
SITCOST  := $(VENV)/bin/sitcost --data $(DATA)
INSTALLED := $(VENV)/.installed
RAW_DONE := $(DATA)/raw/.complete
PROCESSED := $(DATA)/.stamps/processed
TRAINED := $(DATA)/models/costs.parquet
REPORT := reports$(if $(filter default,$(DATASET)),,/$(DATASET))/index.html
ROUNDS ?= 3
PER_ROUND ?= 20
# The listing of raw files (name, size, mtime), rewritten only when it changes: a trace copied in
# with an old mtime still counts as new. raw/ is data: its file names are never expanded into a
# rule or a command (a name holding ';', a space or '$' would be parsed by make or the shell);
# make depends on this listing instead, and `sitcost process` finds the files itself.
RAW_LIST := $(DATA)/.stamps/raw.list
# (rosbag2 folders: their metadata.yaml and .mcap files)
_ := $(shell mkdir -p $(DATA)/.stamps && find $(DATA)/raw -maxdepth 2 \( -name '*.mcap' \
	-o -name metadata.yaml \) -printf '%P %s %T@\n' 2>/dev/null | sort > $(RAW_LIST).new; \
	cmp -s $(RAW_LIST).new $(RAW_LIST) && rm -f $(RAW_LIST).new || mv -f $(RAW_LIST).new $(RAW_LIST))

.PHONY: all help venv lock data process train eval learning learning-precise eval-report report nav2 loop noise-curve test fuzz lint imports typecheck docs check bench \
	paper noisy grid-eval grid-study grid-tune grid-test grid-ablations grid-offmap \
	clean distclean

all: venv ## set up, simulate the default dataset and run the whole pipeline
	@$(MAKE) --no-print-directory data
	@$(MAKE) --no-print-directory process
	@$(MAKE) --no-print-directory train
	@$(MAKE) --no-print-directory eval-report
	$(if $(filter depot,$(DATASET)),@$(MAKE) --no-print-directory nav2)

# the dataset recipes, as "default|depot|..." for help
RECIPES = $(subst $(eval) ,|,$(sort $(basename $(notdir $(wildcard datasets/recipes/*.yaml)))))

help: ## list the targets
	@grep -hE '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  %-12s %s\n", $$1, $$2}'
	@echo "  variables: DATASET=$(DATASET) ($(RECIPES)) DATA=$(DATA) JOBS=$(JOBS) (from -jN)"
	@echo "             SCHEDULER=$(SCHEDULER) (a Dask cluster: local, local:N or tcp://host:8786)"

venv: $(INSTALLED) ## create the virtual environment and install the package

# Installed with the versions pinned in constraints.txt: the cluster mode needs the same versions
# on every worker, and byte-identical outputs need the same libraries. `make lock` refreshes it.
$(INSTALLED): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -c constraints.txt -e '.[dev]'
	@touch $@

lock: ## re-resolve the newest versions pyproject.toml allows into constraints.txt (in a scratch venv)
	rm -rf .lock-venv && $(PYTHON) -m venv .lock-venv
	.lock-venv/bin/pip install --quiet --upgrade pip
	.lock-venv/bin/pip install --quiet -e '.[dev]'
	{ echo "# pinned versions of every dependency (make lock rewrites this file)"; \
	  .lock-venv/bin/pip freeze --exclude-editable | grep -v '^-e '; } > constraints.txt.tmp
	mv constraints.txt.tmp constraints.txt && rm -rf .lock-venv

data: $(RAW_DONE) ## simulate the dataset's traces into $(DATA)/raw (only the missing ones)

$(RAW_DONE): $(INSTALLED) datasets/recipes/$(DATASET).yaml $(wildcard datasets/worlds/*.yaml)
	$(SITCOST) simulate --recipe $(DATASET) --jobs $(JOBS)
	@touch $@

process: $(PROCESSED) ## ingest, Viterbi paths and traversal events for new or changed traces

# Runs when a raw file is new or changed; each stage of each trace then checks its own manifest,
# so only new or changed traces cost work, and an interrupted run resumes where it stopped.
# a dataset with a recipe, in its own folder, is simulated first; a DATA folder of its own (real
# logs) is never added to: its raw/ is all there is
RECIPE := $(if $(filter data/$(DATASET),$(DATA)),$(wildcard datasets/recipes/$(DATASET).yaml))
$(PROCESSED): $(INSTALLED) $(RAW_LIST) $(if $(RECIPE),$(RAW_DONE))
	@mkdir -p $(@D)
	$(SITCOST) process $(ON)
	@touch $@

train: $(TRAINED) ## fit the per-arc regression trees and export the cost lookup

# The lookup and the report are functions of their inputs and of the code that makes them: each
# step's code fingerprint (pipeline.wiring.fingerprint.step_code) is a stamp rewritten only when
# it changes, so new code reruns the step once, and unchanged code costs a Python start.
$(DATA)/.stamps/%.code: $(INSTALLED) FORCE
	@mkdir -p $(@D)
	@$(PY) -m pipeline.wiring.fingerprint $* > $@.new && \
	  { cmp -s $@.new $@ && rm -f $@.new || mv -f $@.new $@; }

FORCE:

$(TRAINED): $(PROCESSED) $(DATA)/.stamps/train.code
	$(SITCOST) train $(if $(SCHEDULER),--scheduler $(SCHEDULER))

# bag datasets also measure the Viterbi evidence alternatives (no sonar in a bag)
EVIDENCE_MODES := belief,hard,tempered,flat
eval: process ## recovery accuracy against ground truth -> reports/recovery.json[DATASET]
	$(SITCOST) eval --jobs $(JOBS) --out reports/recovery.json --key $(DATASET) \
		$(if $(filter depot,$(DATASET)),--evidence $(EVIDENCE_MODES))

# the study in `make` is the quick one; learning-precise is sized for a 95% interval under
# +-0.05 on the default dataset's simulated share (measured: +-0.043 at 8000 tasks, +-0.053 at
# 6000; README: what each costs)
LEARNING_QUICK ?= --tasks 1000 --curve-tasks 500
LEARNING_PRECISE ?= --tasks 8000 --model-tasks 6000 --curve-tasks 1000
learning: train ## what learned costs are worth (findings, held-out, planning) -> reports/learning.json[DATASET]
	$(SITCOST) learning --jobs $(JOBS) --out reports/learning.json --key $(DATASET) $(LEARNING_QUICK)

learning-precise: train ## the same study with 8x the simulated runs (interval under +-0.05) -> reports/learning.json[DATASET]
	$(SITCOST) learning --jobs $(JOBS) --out reports/learning.json --key $(DATASET) $(LEARNING_PRECISE)

# the measurements the report shows, once per trained lookup; then the report
EVALUATED := $(DATA)/.stamps/evaluated
eval-report: $(EVALUATED)
	@$(MAKE) --no-print-directory report

$(EVALUATED): $(TRAINED)
	@$(MAKE) --no-print-directory eval learning
	@touch $@

report: $(REPORT) ## self-contained HTML report -> reports/index.html (other datasets: reports/<DATASET>/)

$(REPORT): $(TRAINED) $(DATA)/.stamps/report.code \
	$(wildcard reports/recovery.json reports/learning.json reports/grid.json)
	$(SITCOST) report --out $(@D) --key $(DATASET) \
		--recovery reports/recovery.json --learning reports/learning.json --grid reports/grid.json

# a site imported from its nav2_route graph gets its learned costs back on that graph
NAV2_WHEN ?= 2024-04-01T06:15
NAV2_SPEED ?= 45
NAV2_GRAPH := reports/$(DATASET)/nav2_graph.geojson
nav2: train ## the learned costs at NAV2_WHEN as a Nav2 route graph -> reports/DATASET/nav2_graph.geojson
	@mkdir -p $(dir $(NAV2_GRAPH))
	$(SITCOST) nav2 --when $(NAV2_WHEN) --speed $(NAV2_SPEED) --out $(NAV2_GRAPH)

loop: train ## ROUNDS rounds of plan -> execute -> log -> learn with PER_ROUND new runs each
	$(SITCOST) loop --recipe $(DATASET) --rounds $(ROUNDS) --per-round $(PER_ROUND) --jobs $(JOBS)

noise-curve: venv ## recovery accuracy against noise (x1, x1.5, x2, x3) -> reports/recovery.json
	$(VENV)/bin/sitcost noise-curve --jobs $(JOBS) --out reports/recovery.json

paper: venv ## the paper-scale dataset (651 exposition tours): simulate, process, train
	@$(MAKE) --no-print-directory DATASET=paper data
	@$(MAKE) --no-print-directory DATASET=paper process
	@$(MAKE) --no-print-directory DATASET=paper train

noisy: venv ## the default dataset with doubled sensor and dead-reckoning noise
	@$(MAKE) --no-print-directory DATASET=noisy data
	@$(MAKE) --no-print-directory DATASET=noisy process
	@$(MAKE) --no-print-directory DATASET=noisy train

grid-eval: venv ## grid testbed: A* and SA* on the study's 28 test maps -> reports/grid.json
	$(VENV)/bin/sitcost grid eval --maps test --jobs $(JOBS) --report reports/grid.json

# The whole grid study (issue 17), resumable: every step skips what is already in its folder.
GRID_DATA  ?= data
GRID       := $(GRID_DATA)/grid/env2
GRID_SEEDS ?= 200
GRID_ABLATION_SEEDS ?= $(GRID_SEEDS)
GRID_MAIN  := astar,sastar,sastar-study,observant,observant-learned
GRID_ABLATIONS := sastar-costed,obs-risk,obs-wait,obs-hyst,obs-explore,obs-doubt,obs-doubt-run,observant-learned-risk
GRID_CLI   := nice -n 10 $(VENV)/bin/sitcost --data $(GRID_DATA) grid
GRID_TUNE  := nice -n 10 $(VENV)/bin/python -m pipeline.grid.tune --maps 20 --seeds 10 \
	--k 0,50,100,150,200 --jobs $(JOBS)
GRID_DOUBT := 'planner': 'sastar-costed', 'doubt_always': True, 'doubt_in_view': True

grid-study: venv ## grid testbed, all of issue 17: tune, test maps, ablations, off-map checks -> reports/grid.json
	@$(MAKE) --no-print-directory grid-tune grid-test grid-ablations grid-offmap
	$(GRID_CLI) report

grid-tune: $(GRID)/tune/t1.txt $(GRID)/tune/t2.txt $(GRID)/tune/t3.txt ## the parameter search, on training maps only

# round 1: waiting x doubting (doubt_n 8); round 2: doubt x doubt_n at wait 5; round 3: stop
# doubting walls seen blocked longer on end than an obstacle stays, at round 2's best
$(GRID)/tune/t1.txt:
	$(GRID_TUNE) --base "{$(GRID_DOUBT), 'doubt_n': 8}" \
		--grid "{'wait': [-1, 3, 5, 8], 'doubt': [2, 4, 6]}" --log $@
$(GRID)/tune/t2.txt: $(GRID)/tune/t1.txt
	$(GRID_TUNE) --base "{$(GRID_DOUBT), 'wait': 5}" \
		--grid "{'doubt': [1, 2, 3, 6], 'doubt_n': [2, 4, 8]}" --log $@
$(GRID)/tune/t3.txt: $(GRID)/tune/t2.txt
	$(GRID_TUNE) --base-from $< --grid "{'doubt_run': [0, 16, 24, 32]}" --log $@

grid-test: venv ## the headline planners on the 28 test maps (learning the priors first)
	$(GRID_CLI) eval --maps test --seeds $(GRID_SEEDS) --planners astar,sastar,sastar-study,observant \
		--out $(GRID)/eval/test --report '' --jobs $(JOBS)
	$(GRID_CLI) learn --maps test --jobs $(JOBS)
	$(GRID_CLI) eval --maps test --seeds $(GRID_SEEDS) --planners $(GRID_MAIN) \
		--out $(GRID)/eval/test --report '' --jobs $(JOBS)

grid-ablations: venv ## every ablation of ours on the 28 test maps
	$(GRID_CLI) eval --maps test --seeds $(GRID_ABLATION_SEEDS) --planners $(GRID_ABLATIONS) \
		--out $(GRID)/eval/ablations --report '' --jobs $(JOBS)

grid-offmap: venv ## SA* and observant off the test maps: training maps, procedural maps
	$(GRID_CLI) eval --maps train --seeds 10 --k 0,50,100,150,200 --planners sastar,observant \
		--out $(GRID)/eval/train --report '' --jobs $(JOBS)
	$(GRID_CLI) eval --maps random:64x64:0.3:30:5000 --seeds 10 --k 0,100,200 \
		--planners sastar,observant --out $(GRID)/eval/procedural --report '' --jobs $(JOBS)

# Foxglove's TypeScript libraries for the trace-reading test (tests/js; skipped without node)
JS_DEPS := tests/js/node_modules/.package-lock.json
$(JS_DEPS): tests/js/package.json tests/js/package-lock.json
	@if command -v npm >/dev/null 2>&1; then npm ci --prefix tests/js --no-audit --no-fund; \
	else echo "npm not found: the Foxglove reader test will be skipped"; fi

test: venv $(JS_DEPS) ## run the test suite
	$(VENV)/bin/pytest -q

FUZZ_EXAMPLES ?= 200
fuzz: venv ## fuzz the per-trace stages with FUZZ_EXAMPLES (200) new damaged traces per kind of damage, and the hostile bags
	SITCOST_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(VENV)/bin/pytest -q -s tests/wiring/test_fuzz.py tests/stages/test_hostile_bags.py

lint: venv ## ruff (lint and format) over the package, tests, benchmarks and dataset scripts
	$(VENV)/bin/ruff check pipeline tests bench datasets
	$(VENV)/bin/ruff format --check pipeline tests bench datasets

imports: venv ## the import contract: each layer of pipeline/ imports only the layers below it
	$(VENV)/bin/lint-imports

typecheck: venv ## mypy (strict) over the package, tests and benchmarks
	$(VENV)/bin/mypy

docs: venv ## build the docs site (docs/, API pages from the docstrings) -> site/, warnings fail
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet --site-dir site

check: lint imports typecheck docs test ## lint, import contract, typecheck, docs and test: what CI runs

bench: venv ## run every benchmark in bench/ (prints figures and the machine)
	@for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# Worlds imported from a site's files (README, "Bring your own robot: the site"): rerun by hand,
# never as a dependency, since the site files live outside the repository.
NAV2_DATA ?= ../shared/data/nav2
.PHONY: worlds
worlds: venv ## regenerate datasets/worlds/depot.yaml from the depot's nav2 graph and map
	$(VENV)/bin/sitcost world import $(NAV2_DATA)/depot_graph.geojson --map $(NAV2_DATA)/depot.yaml \
		--extra datasets/sites/depot.yaml --out datasets/worlds/depot.yaml

clean: ## remove generated data and reports (keeps the virtual environment)
	rm -rf data reports/*.html reports/*.json

distclean: clean ## also remove the virtual environment
	rm -rf $(VENV)
