# pfpa_blocks: the two commands a new user needs are `make demo` and `make test`.
# Both create their own virtual environment in .venv.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp

export MPLBACKEND := Agg
export NO_MKDOCS_2_WARNING := 1

.PHONY: demo test venv system-deps firmware docs clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev,docs,dask]'
	touch $(STAMP)

## demo: PID/SMC/PIDSMC on the paper's trajectories -> out/ (table, CSV, JSON, plots)
demo: venv
	$(BIN)/pfpa compare --out out

system-deps:
	bash scripts/install-system-deps.sh

## test: the whole suite (physics, controllers, firmware in simavr, notebooks, docs)
test: venv system-deps
	$(BIN)/python -m pytest

firmware:
	$(MAKE) -C firmware

docs: venv
	$(BIN)/mkdocs build --strict

clean:
	rm -rf $(VENV) out site firmware/build
