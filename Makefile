# rvm1: every target sets up what it needs. `make run` reproduces the paper comparison,
# `make test` runs the test suite.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# `make run` installs what running needs (runtime + the report page's plotly); `make test`
# adds the test extras (Pinocchio, MuJoCo, selenium, Dask: about 1 GB more) and the live
# page's WebAssembly toolchain (web: ziglang, ~100 MB), whose page tests/test_live_page.py runs.
RUN_STAMP := $(VENV)/.installed-run
STAMP := $(VENV)/.installed
# setuptools' notice that an editable install imports from the checkout (it is the point
# of one) is a warning printed through pip's --quiet; the message alone is filtered
PIP := PYTHONWARNINGS="ignore:Editable installation" $(PY) -m pip --quiet --disable-pip-version-check

.PHONY: venv test fmu pyc run bench clean

venv: $(RUN_STAMP)

$(RUN_STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --upgrade pip
	$(PIP) install -e ".[report]"
	touch $(RUN_STAMP)

$(STAMP): $(RUN_STAMP)
	$(PIP) install -e ".[test,sweep,report,web]"
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q -n auto --dist loadfile

fmu: $(RUN_STAMP)
	$(PY) build/build_fmus.py

# The editable install imports the sources: compile them as pip compiles an installed
# package's. Where PYTHONDONTWRITEBYTECODE is set (CI images, this repo's sandbox) every
# start would otherwise compile each rvm1 module again, ~0.06 s of `rvm1 run`.
pyc: $(RUN_STAMP)
	$(PY) -m compileall -q fmu_src controllers scenarios

run: fmu pyc
	$(VENV)/bin/rvm1 run scenarios/paper.toml --out results/paper --overwrite

bench: fmu pyc
	$(PIP) install -e ".[bench]"
	$(PY) benchmarks/bench_model.py
	$(PY) benchmarks/bench_fmu.py
	$(PY) benchmarks/bench_native.py
	$(PY) benchmarks/bench_native_loop.py
	$(PY) benchmarks/bench_plant_from_elsewhere.py
	$(PY) benchmarks/bench_scenarios.py
	$(PY) benchmarks/bench_sweep.py
	$(PY) benchmarks/bench_peers.py

clean:
	rm -rf build/*.fmu build/work build/cache results .pytest_cache
