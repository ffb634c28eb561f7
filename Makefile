# Top Fuel clutch tuner. Only Python 3.11 and make are needed on a fresh machine.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
TEST_WORKERS ?= 2  # pytest-xdist processes (an idle one takes tests from the busy one)

.PHONY: demo test lint bench report clean

$(PY):
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found; install Python 3.11 or run make PYTHON=python3"; exit 2; }
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	$(PY) -m ipykernel install --sys-prefix --name python3 >/dev/null
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/tuner demo

test: $(STAMP)
	$(PY) -m ruff check .
	bash tests/services/run_with_services.sh $(PY) -m pytest tests -n $(TEST_WORKERS) --dist worksteal

lint: $(STAMP)
	$(PY) -m ruff check .

bench: $(STAMP)
	for b in benchmarks/*.py; do $(PY) $$b || exit 1; done

report: $(STAMP)  # every notebook executed, as HTML in reports/ (not committed)
	$(PY) -m tuner.notebooks --out reports

clean:
	rm -rf $(VENV) studies/out reports .pytest_cache
