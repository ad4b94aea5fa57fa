# Set-up and checks. `make run` and `make test` create the virtual environment when missing.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.drrl-installed
HOST ?= 127.0.0.1

.PHONY: venv run test lint format eval bench

venv: $(STAMP)

# torch==2.13.0 first: a CPU build lies on this machine's disk, and the project's range accepts
# it, so pip never fetches a multi-gigabyte CUDA build.
$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[dev]"
	touch $(STAMP)

run: venv
	$(VENV)/bin/drrl serve --host $(HOST)

test: venv
	$(PY) -m pytest -q

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: venv
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

# The README's results table.
eval: venv
	$(VENV)/bin/drrl eval --controller pd oracle oracle-ahead extrapolate \
	  --delay paper-low paper-high paper-var --seeds 0 1 2 --out results

bench: venv
	$(VENV)/bin/drrl bench --controller pd --json results/bench_pd.json
