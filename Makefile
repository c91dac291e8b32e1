# rvm1: every target sets up what it needs. `make run` reproduces the paper comparison,
# `make test` runs the test suite.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv test fmu pyc run bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test,sweep,report]"
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

fmu: $(STAMP)
	$(PY) build/build_fmus.py

# The editable install imports the sources: compile them as pip compiles an installed
# package's. Where PYTHONDONTWRITEBYTECODE is set (CI images, this repo's sandbox) every
# start would otherwise compile each rvm1 module again, ~0.06 s of `rvm1 run`.
pyc: $(STAMP)
	$(PY) -m compileall -q fmu_src controllers scenarios

run: fmu pyc
	$(VENV)/bin/rvm1 run scenarios/paper.toml --out results/paper --overwrite

bench: fmu pyc
	$(PY) -m pip install --quiet -e ".[bench]"
	$(PY) benchmarks/bench_model.py
	$(PY) benchmarks/bench_fmu.py
	$(PY) benchmarks/bench_native.py
	$(PY) benchmarks/bench_native_loop.py
	$(PY) benchmarks/bench_plant_from_elsewhere.py
	$(PY) benchmarks/bench_scenarios.py
	$(PY) benchmarks/bench_sweep.py
	$(PY) benchmarks/bench_peers.py

clean:
	rm -rf build/*.fmu build/work results .pytest_cache
