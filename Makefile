# The two commands a newcomer needs: `make demo` and `make test`.
# Both create (or reuse) .venv/ at the repository root and install the project into it.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PIP_INSTALL := $(BIN)/python -m pip install --disable-pip-version-check -q -c constraints.txt

.PHONY: demo test bench lint venv clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP_INSTALL) -e '.[test]'
	# MAVProxy for the integration tests, without its declared GUI dependencies: they pull
	# opencv-python (clashing with opencv-python-headless) and VTK, which its console mode
	# never imports.
	$(PIP_INSTALL) --no-deps MAVProxy==1.8.75 pyserial==3.5
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/flightstack survey --out demo_out

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy flightstack sitl mission
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy flightstack sitl mission

bench: $(STAMP)
	$(PIP_INSTALL) -e '.[test,bench]'
	$(BIN)/python tools/bench_sitl.py

clean:
	rm -rf $(VENV) demo_out .pytest_cache
