# Two commands set up everything on a fresh machine: `make run` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
THREADS ?= 2

.PHONY: run test test-slow lint validate bench docs clean venv

$(BIN)/activate:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

# Stamp files: reinstall when pyproject.toml changes.
$(VENV)/.installed: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install -q -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install -q -e '.[test]'
	touch $@ $(VENV)/.installed

# Lint needs ruff only (the lint extra), not the package's heavy test dependencies.
$(VENV)/.installed-lint: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install -q -e '.[lint]'
	touch $@ $(VENV)/.installed

# The validation suite plots with matplotlib: the post extra.
$(VENV)/.installed-post: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install -q -e '.[post]'
	touch $@ $(VENV)/.installed

# The documentation site: MkDocs (the docs extra).
$(VENV)/.installed-docs: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install -q -e '.[docs]'
	touch $@ $(VENV)/.installed

venv: $(VENV)/.installed

run: $(VENV)/.installed
	$(BIN)/sphcli run cases/dam_break_2d.toml --threads $(THREADS) --overwrite

# pytest's addopts deselect the slow tests; test-slow runs only them (-m overrides addopts).
# PYTEST_ARGS narrows either, e.g. make test-slow PYTEST_ARGS=tests/test_dam_break.py.
# pytest exits 5 when it selects no test: a failure for make test (the suite is never
# empty), but for test-slow it only means the selection holds no slow test.
# The suite runs in PYTEST_WORKERS processes (pytest-xdist), a test file to each at a time
# (--dist loadfile: a module's fixtures are built once): most tests wait on a one-thread
# sphcli subprocess, so two workers keep both cores busy (1466 tests: 23 min serial from a
# fresh clone, 8.5 min with two workers warm). PYTEST_WORKERS=0 runs them in this process.
PYTEST_ARGS ?=
PYTEST_WORKERS ?= 2
XDIST = -n $(PYTEST_WORKERS) --dist loadfile
test: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q $(XDIST) $(PYTEST_ARGS)

test-slow: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q -m slow $(XDIST) $(PYTEST_ARGS) || { rc=$$?; \
	  if [ $$rc -eq 5 ]; then echo "test-slow: no slow test in this selection"; \
	  else exit $$rc; fi; }

lint: $(VENV)/.installed-lint
	$(BIN)/ruff check .

# Writes docs/validation/report.md, metrics.json and the plots (runs in docs/validation/_work/,
# ignored by git and left out of the site): the documentation site shows the report.
validate: $(VENV)/.installed-post
	$(BIN)/sphcli validate --out docs/validation --overwrite

bench: $(VENV)/.installed
	$(BIN)/sphcli bench cases/dam_break_3d.toml --threads 1,2
	$(BIN)/sphcli bench cases/dam_break_2d.toml --threads 1,2 --set particles.dx=0.00447

# Builds the site into site/ (ignored by git); --strict turns every warning, a broken link or
# anchor among them, into a failure (CI runs it).
docs: $(VENV)/.installed-docs
	$(BIN)/mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) runs build site *.egg-info docs/validation/_work
