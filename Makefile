# biofoot: the two commands of the README. Both create or reuse .venv and install what they need,
# at the versions in constraints.txt (the ones the tests passed with).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.biofoot-installed
# pytest-xdist workers for `make test` (one test module per worker at a time): auto = one per core
JOBS   ?= auto

.PHONY: test test-heavy demo lint format install clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

## make test: lint, format check and the whole test suite
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -n $(JOBS) --dist loadfile; rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "pytest collected no tests: failing" >&2; exit 1; fi; exit $$rc

## make test-heavy: the tests of minutes each (the 3 x 3 sweep on a LocalCluster)
test-heavy: $(STAMP)
	$(BIN)/python -m pytest -m heavy

## make demo: the whole pipeline on the embedded phantom, results in out/demo/
demo: $(STAMP)
	$(BIN)/biofoot run cases/demo.toml

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

clean:
	rm -rf out .pytest_cache .ruff_cache
