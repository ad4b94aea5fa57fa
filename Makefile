# Set-up and checks. `make run` and `make test` create the virtual environment when missing.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.drrl-installed
HOST ?= 127.0.0.1

.PHONY: venv run test lint format eval readme bench docs docs-serve

venv: $(STAMP)

# torch==2.13.0 first: a CPU build lies on this machine's disk, and the project's range accepts
# it, so pip never fetches a multi-gigabyte CUDA build.
$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[dev,ray,docs]"
	touch $(STAMP)

run: venv
	$(VENV)/bin/drrl serve --host $(HOST)

# The unit and integration tests spread over the cores (pytest-xdist); the browser tests
# after them, one at a time (each drives a real Chromium against one shared server).
test: venv
	$(PY) -m pytest -q -n auto --dist worksteal -m "not browser"
	$(PY) -m pytest -q -m browser

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: venv
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

# Every table of the README and the docs; `make readme` pastes them in. Each command spreads
# its runs over the cores (--workers) and skips runs already finished in its --out (OUT/.runs).
ALL := pd hold oracle oracle-ahead extrapolate pmdc drrl-nominal drrl
PAPER := --delay paper-low paper-high paper-var --seeds 0 1 2
# Out-of-family references (the estimator issue): the classical predictor, the agent's
# estimator and the network alone, with and without the residual, and the floor.
OOF := extrapolate drrl-nominal drrl-nominal-lstm drrl-nominal-ff drrl oracle-ahead oracle-ahead-ff
# Follower plants the agent's model does not know (the mismatch issue).
PLANTS := nominal payload:0.5 payload:1.0 mass:1.2 friction:2 torque-lag:5 sim2real
# Plants that no other table and no training range names (outside the training ranges, or a
# kind training never draws): the residual on what it has not seen.
HELDOUT := damping:3 payload:1.5 mass:0.85+payload:0.3 friction:3+torque-lag:8 torque-lag:12 \
  torque-lag:16 friction:0.4 damping:0.4+payload:0.8
# Plants no column of the adaptive cancel spans (the residual's room), beside the teacher.
ROOM := nominal tilt:3 links:0.2:1 joint-friction:0.5:1 gaz-friction ripple:0.3:32 pickup:1:20 \
  sim2real-hard
eval: venv
	$(VENV)/bin/drrl eval --controller $(ALL) drrl-nominal-ff drrl-nominal-dob $(PAPER) \
	  --out results/resample
	$(VENV)/bin/drrl eval --controller $(ALL) $(PAPER) --receiver newest --out results/newest
	$(VENV)/bin/drrl eval --controller extrapolate drrl-nominal drrl-nominal-lstm drrl-nominal-now \
	  drrl-nominal-hold drrl-nominal-unblended $(PAPER) --out results/estimator
	$(VENV)/bin/drrl eval --controller oracle-ahead hold extrapolate pmdc drrl-nominal \
	  drrl-nominal-lstm drrl-nominal-unblended drrl $(PAPER) --trajectory jumps --duration 30 \
	  --out results/jumps
	$(VENV)/bin/drrl eval --controller $(OOF) --trajectory figure8 \
	  --delay paper-low paper-high paper-var --seeds 100 101 102 --duration 30 --out results/oof-figure8
	$(VENV)/bin/drrl eval --controller $(OOF) --trajectory circle:0.15:0.5 $(PAPER) --duration 30 \
	  --out results/oof-circle-fast
	$(VENV)/bin/drrl eval --controller $(OOF) --trajectory circle:0.1:0.2 $(PAPER) --duration 30 \
	  --out results/oof-circle-slow
	$(VENV)/bin/drrl eval --controller $(OOF) \
	  --trajectory csv:results/references/operator-drag.csv $(PAPER) --duration 30 --out results/oof-operator
	$(VENV)/bin/drrl eval --controller extrapolate drrl-nominal drrl-nominal-lstm drrl \
	  --delay constant:40 constant:120 --seeds 0 1 2 --duration 30 --out results/constant-delay
	$(VENV)/bin/drrl eval --controller extrapolate pmdc drrl-nominal drrl-nominal-ff \
	  drrl-nominal-dob drrl-nominal-adapt drrl drrl-bc-scale drrl-teacher --delay paper-var \
	  --seeds 0 1 2 --plant $(PLANTS) --out results/mismatch
	$(VENV)/bin/drrl eval --controller drrl-nominal drrl-nominal-ff drrl-nominal-dob \
	  drrl-nominal-adapt drrl drrl-bc-scale --delay paper-var --seeds 0 1 2 \
	  --plant $(HELDOUT) nominal --out results/mismatch-heldout
	$(VENV)/bin/drrl eval --controller drrl-nominal drrl-nominal-adapt drrl-teacher oracle-ahead-ff \
	  --delay paper-var --seeds 0 1 2 --plant $(ROOM) --out results/room
	$(VENV)/bin/drrl eval --controller drrl-nominal-adapt drrl-nominal-dob drrl-nominal-gated \
	  --delay paper-var --seeds 0 1 2 --plant $(ROOM) payload:1.0 friction:2 --out results/room-gated
	$(VENV)/bin/drrl eval --controller drrl-gate --delay paper-var --seeds 0 1 2 \
	  --plant $(ROOM) $(filter-out nominal,$(PLANTS)) $(HELDOUT) \
	  --out results/residual-gate
	$(VENV)/bin/drrl eval --controller drrl-nominal drrl-nominal-adapt drrl-nominal-gated \
	  drrl-gate drrl-teacher --delay paper-var --seeds 0 1 2 --plant tilt:2:60+links:0.1:7 \
	  tilt:1.5:200+joint-friction:0.3:5 links:0.15:4+gaz-friction --out results/room-combinations
	$(VENV)/bin/drrl eval --controller drrl-nominal drrl-paper drrl drrl-teacher --delay paper-var \
	  --seeds 0 1 2 --plant nominal payload:1.0 friction:2 tilt:3 --out results/paper-row
	$(VENV)/bin/drrl eval --controller drrl-nominal drrl-nominal-ff drrl-nominal-dob \
	  drrl-nominal-adapt drrl drrl-bc-scale drrl-teacher --delay uniform:90:290 \
	  --seeds 0 1 2 --plant nominal sim2real --out results/sim2real
	$(VENV)/bin/drrl eval --controller pmdc pmdc-fixed $(PAPER) --out results/pmdc
	$(VENV)/bin/drrl eval --controller oracle-ahead extrapolate drrl $(PAPER) \
	  --follower-predictor none --out results/ablation-no-predictor
	$(VENV)/bin/drrl eval --controller oracle-ahead drrl $(PAPER) --follower-predictor none \
	  --obs-delay 0 --out results/ablation-obs0
	$(VENV)/bin/drrl eval --controller oracle-ahead extrapolate $(PAPER) --natural-freq 50 \
	  --out results/ablation-w50
	$(VENV)/bin/drrl eval --controller $(ALL) drrl-nominal-now drrl-nominal-hold pmdc-fixed --delay paper-var \
	  --seeds 0 1 2 --duration 20 --fault outage:8:2 --fault spike:0.02:500 --out results/faults

# The generated tables of README.md and docs/*.md, pasted from results/ between their markers.
readme: venv
	$(VENV)/bin/python tools/readme_tables.py

# The documentation site (mkdocs.yml, docs/): built offline and strict into site/ (git-ignored).
# (NO_MKDOCS_2_WARNING: Material's banner about MkDocs 2, printed on every build, left out.)
docs: venv
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir site

docs-serve: venv
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs serve --dev-addr 127.0.0.1:8001

bench: venv
	mkdir -p results/bench/against
	for c in pd oracle-ahead extrapolate pmdc drrl-nominal drrl-nominal-ff drrl-nominal-adapt drrl; do \
	  $(VENV)/bin/drrl bench --controller $$c --json results/bench/$$c.json; done
	# Ratios of two steps, each pair stepped in turn in one run (the same load on both).
	$(VENV)/bin/drrl bench --controller drrl --against drrl-nominal \
	  --json results/bench/against/drrl_drrl-nominal.json
	$(VENV)/bin/drrl bench --controller drrl-nominal --against extrapolate \
	  --json results/bench/against/drrl-nominal_extrapolate.json
