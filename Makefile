# Everything installs into .venv inside the checkout; `make demo` and `make test`
# each work from a fresh clone.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast lint venv clean bench report docs

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,docs]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/vcs simulate scenarios/default.toml --out out/demo

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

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
	rm -rf $(VENV) out build *.egg-info docs/_build docs/api
