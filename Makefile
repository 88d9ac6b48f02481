# One command to set up and run the main job, one to set up and run the tests, one to build the docs.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test docs venv clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip

venv: $(BIN)/python
	$(BIN)/python -m pip install -e ".[test]"

demo: venv
	MPLBACKEND=Agg $(BIN)/python examples/spring_mass_damper.py --quick --out out

test: venv
	MPLBACKEND=Agg $(BIN)/python -m pytest -q

# the documentation site into docs/_build/html (warnings are errors; nothing is downloaded)
docs: $(BIN)/python
	$(BIN)/python -m pip install -e ".[docs]"
	MPLBACKEND=Agg $(BIN)/python -m sphinx -b html -W --keep-going docs docs/_build/html

clean:
	rm -rf $(VENV) out docs/_build docs/generated docs/auto_examples docs/sg_execution_times.rst
