# Every target installs what it needs into .venv first, so a fresh clone works as is.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
KERNELS := $(VENV)/.kernels

.PHONY: demo test test-fast bench fuzz lint format testdata screwdata clean

$(STAMP): pyproject.toml setup.py
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip 'setuptools>=77'
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# The compiled kernels (setup.py), rebuilt in place whenever a C source changes: an
# editable install builds them once, not after a pull. (setuptools >= 77 in the venv,
# above: pyproject's licence is an SPDX expression, which older ones refuse.)
$(KERNELS): $(STAMP) setup.py $(wildcard graspdb/*/*.c planner/*/*.c)
	$(BIN)/python setup.py --quiet build_ext --inplace
	touch $(KERNELS)

demo: $(KERNELS)
	$(BIN)/python -m assets.demo

test: $(KERNELS)
	$(BIN)/python -m pytest

# Everything but the slow tests (servers, Dask clusters, the browser, real builds and
# plans: `pytest.mark.slow`), for a quick check while working; make test runs them all.
test-fast: $(KERNELS)
	$(BIN)/python -m pytest -m "not slow"

bench: $(KERNELS)
	$(BIN)/python -m bench.run

# The fuzz tests' long run (make test runs a short derandomised one): many more random
# examples per API operation and input kind; failures are kept in .hypothesis/.
fuzz: $(KERNELS)
	GRASPDB_FUZZ=long $(BIN)/python -m pytest tests/test_fuzz_api.py tests/test_fuzz_inputs.py -s

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format . && $(BIN)/ruff check --fix .

# The small committed test database (tests/test_testdata.py checks this reproduces it).
testdata: $(KERNELS)
	$(BIN)/python -m assets.make_testdata tests/data/demo.sqlite

# The committed screw-joint test database: the demo one plus the threaded tasks (slow:
# 10-30 min; tests/test_screw_steps.py starts from it and rebuilds what is not current).
screwdata: $(KERNELS)
	$(BIN)/python -m assets.make_screwdata tests/data/screw.sqlite

clean:
	rm -rf $(VENV) .pytest_cache
