# pfpa_blocks: the commands a new user needs are `make demo`, `make test` and `make labs`.
# Each creates its own virtual environment in .venv.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
LABS_STAMP := $(VENV)/.labs-stamp

export MPLBACKEND := Agg
export NO_MKDOCS_2_WARNING := 1

.PHONY: demo test check labs labs-instructor venv system-deps firmware docs docs-serve clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev,docs,dask]'
	$(BIN)/python scripts/warm_kernels.py   # numba's disk cache, once: no cold first cell
	touch $(STAMP)

## demo: PID/SMC/PIDSMC on the paper's trajectories -> out/ (table, CSV, JSON, plots)
demo: venv
	$(BIN)/pfpa compare --out out

system-deps:
	bash scripts/install-system-deps.sh

## test: every unit, contract, parity and emulated-rig test (and the firmware in simavr),
## on one pytest-xdist worker per core (TEST_WORKERS=0: in this process); the slow
## acceptance runs are `make check` (tests/conftest.py). PYTEST_ARGS: more pytest options.
TEST_WORKERS ?= auto
PYTEST_ARGS ?=
PYTEST := $(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup --durations=20
test: venv system-deps
	$(PYTEST) -m "not acceptance" $(PYTEST_ARGS)

## check: the slow acceptance runs: the notebooks executed once, the docs build on those
## executed notebooks, the site in Chromium, the firmware-in-the-loop runs, the
## identification runs
check: venv system-deps
	$(PYTEST) -m acceptance $(PYTEST_ARGS)

## labs: install the labs extra (JupyterLab) and start it on labs/ for students: the file
## browser does not list labs/solutions/, and notebooks are saved without outputs, so a
## lab session leaves `git status` clean (jupyter/jupyter_server_config.py).
## labs-instructor: the same with labs/solutions/ listed.
JUPYTER_LAB = JUPYTER_CONFIG_PATH=$(CURDIR)/jupyter $(BIN)/jupyter lab --notebook-dir=labs \
	$(if $(filter 0,$(shell id -u)),--allow-root)
labs: $(LABS_STAMP)
	PFPA_LABS_ROLE=student $(JUPYTER_LAB)

labs-instructor: $(LABS_STAMP)
	PFPA_LABS_ROLE=instructor $(JUPYTER_LAB)

$(LABS_STAMP): $(STAMP)
	$(BIN)/pip install -q -e '.[labs]'
	touch $(LABS_STAMP)

firmware:
	$(MAKE) -C firmware

## docs: the site in site/ (executes the labs); PFPA_RECORD_MEASUREMENTS=1 also keeps its
## build time in benchmarks/data/docs_build.json (the docs quote it)
docs: venv
	JUPYTER_CONFIG_PATH=$(CURDIR)/jupyter \
	$(if $(filter 1,$(PFPA_RECORD_MEASUREMENTS)),$(BIN)/python benchmarks/record.py docs_build --wall-only --) $(BIN)/mkdocs build --strict

## docs-serve: the site on http://127.0.0.1:8000 (search needs http; pages work from file://)
docs-serve: venv
	$(BIN)/mkdocs serve --dev-addr 127.0.0.1:8000

clean:
	rm -rf $(VENV) out site firmware/build
