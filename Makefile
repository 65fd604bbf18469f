# Everything installs into .venv inside the checkout; `make demo` and `make test`
# each work from a fresh clone.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# The native libraries (vcs_fmu/_native) are built by the install; a change of a C
# source, or of the build, installs again (rebuilding them). `make native` only
# rebuilds them in place.
C_SOURCES := $(wildcard vcs_fmu/csrc/*.[ch] drake_plant/plant/csrc/*.[ch] fmu_build/csrc/*.[ch])

.PHONY: demo test test-fast lint venv native clean bench report docs

venv: $(STAMP)

$(STAMP): pyproject.toml setup.py vcs_fmu/native.py fmu_build/native_binary.py \
		drake_plant/plant/native_library.py $(C_SOURCES)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,docs]'
	touch $(STAMP)

native: $(STAMP)
	$(PY) -m vcs_fmu.native
	$(PY) -m drake_plant.plant.native_library
	$(PY) -m fmu_build.native_binary

demo: $(STAMP)
	$(VENV)/bin/vcs simulate scenarios/default.toml --out out/demo

# The suite runs over every core (pytest-xdist), one test file per worker at a time:
# a file's module fixtures (a built testbed, the site) are made once.
test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q -n auto --dist loadfile

test-fast: $(STAMP)
	$(PY) -m pytest -q -n auto --dist loadfile -m "not slow"

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) benchmarks/sensor_speed.py
	$(PY) benchmarks/fmu_speed.py
	$(PY) benchmarks/replay_speed.py
	$(PY) benchmarks/sim_speed.py

# The documentation site (docs/): warnings are errors.
docs: $(STAMP)
	$(PY) -m sphinx -W --keep-going -q -b html docs out/docs/html
	@echo "out/docs/html/index.html"

report: $(STAMP)
	$(VENV)/bin/vcs evaluate scenarios/paper --out out/report

clean:
	rm -rf $(VENV) out build *.egg-info docs/_build docs/api vcs_fmu/_native
