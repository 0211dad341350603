# Thin wrappers: every target calls the `mjx-chop` console script inside .venv.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test test-extended models render styles pose poses grip grip-all relocate plan planner-data planner-train bench bench-sim bench-ik bench-feasible bench-train bench-plan bench-robustness bench-distributed tracking-learns sweep results-status clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e .
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/mjx-chop demo

test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

test-extended: $(STAMP)
	$(BIN)/python -m pytest -q -m extended

models: $(STAMP)
	$(BIN)/mjx-chop models --export models

render: $(STAMP)
	$(BIN)/mjx-chop render

styles: $(STAMP)
	$(BIN)/mjx-chop styles

STYLE ?= standard
pose: $(STAMP)
	$(BIN)/mjx-chop pose $(STYLE)

poses: $(STAMP)
	$(BIN)/mjx-chop poses

BUDGET ?= cpu
SEED ?= 0
PROCESSES ?= 1
grip: $(STAMP)
	$(BIN)/mjx-chop grip $(STYLE) --budget $(BUDGET) --seed $(SEED)

GRIP_SEEDS ?= 0,1,2
grip-all: $(STAMP)
	$(BIN)/mjx-chop --processes $(PROCESSES) grip-all --budget $(BUDGET) --seeds $(GRIP_SEEDS) $(if $(STYLES),--styles '$(STYLES)') $(if $(EVALS),--evals $(EVALS)) $(if $(EPOCHS),--epochs $(EPOCHS))

PLAN_ARGS ?= --sequence 3 --gif
plan: $(STAMP)
	$(BIN)/mjx-chop plan $(PLAN_ARGS)

planner-data: $(STAMP)
	$(BIN)/mjx-chop planner-data --seed $(SEED)

planner-train: $(STAMP)
	$(BIN)/mjx-chop planner-train --seed $(SEED)

bench-plan: $(STAMP)
	$(BIN)/mjx-chop bench-plan

bench-train: $(STAMP)
	$(BIN)/mjx-chop bench-train

bench-ik: $(STAMP)
	$(BIN)/mjx-chop bench-ik

bench-feasible: $(STAMP)
	$(BIN)/mjx-chop bench-feasible

bench-robustness: $(STAMP)
	$(BIN)/mjx-chop bench-robustness

bench-distributed: $(STAMP)
	$(BIN)/mjx-chop bench-distributed

PARAM ?= solimp
VALUES ?=
TASK ?= grip
SEEDS ?= 0,1
sweep: $(STAMP)
	$(BIN)/mjx-chop sweep --param $(PARAM) $(if $(VALUES),--values '$(VALUES)') --task $(TASK) --seeds $(SEEDS) --budget $(BUDGET) $(if $(EPOCHS),--epochs $(EPOCHS)) --results experiments/results/sweeps/$(if $(filter relocate,$(TASK)),relocate/)$(PARAM)

relocate: $(STAMP)
	$(BIN)/mjx-chop --processes $(PROCESSES) relocate --style $(STYLE) --budget $(BUDGET) --seed $(SEED)

tracking-learns: $(STAMP)
	$(BIN)/mjx-chop tracking-learns --budget $(BUDGET) --seed $(SEED)

bench-sim: $(STAMP)
	$(BIN)/mjx-chop bench-sim

bench: bench-sim bench-ik bench-feasible bench-train bench-robustness bench-plan

results-status: $(STAMP)
	$(BIN)/python experiments/results_status.py

clean:
	rm -rf $(VENV) .pytest_cache
