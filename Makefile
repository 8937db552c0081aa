# BC-Z, the book. Two commands matter (see README.md):
#   make book   set up .venv, execute every chapter (default mode) into build/
#   make test   set up .venv, run the library tests and every chapter (quick mode)
# and `make lab` opens JupyterLab on book/ for reading.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.bcz-installed
CHAPTERS := $(sort $(wildcard book/[0-9][0-9]_*.py))
export MUJOCO_GL ?= egl

.PHONY: setup book test lab clean system-deps

setup: $(STAMP)

# The CPU wheel of torch first: a bare or newer `torch` pulls a multi-GB CUDA build.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet "torch==2.13.0"
	$(BIN)/python -m pip install --quiet -e ".[dev]"
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 --display-name "Python 3 (bcz)" >/dev/null
	touch $(STAMP)

# Debian packages the tests need (headless Chromium (and chromedriver) render the meshcat export and drive the episode browser tests).
system-deps:
	bash .ci/install_chromium.sh

book: setup
	@mkdir -p build
	@for ch in $(CHAPTERS); do \
	  name=$$(basename $$ch .py); echo "== $$name"; \
	  $(BIN)/jupytext --quiet --to ipynb --output build/$$name.ipynb $$ch || exit 1; \
	  ( cd build && ../$(BIN)/jupyter nbconvert --to notebook --execute --inplace \
	      --ExecutePreprocessor.timeout=1200 $$name.ipynb ) || exit 1; \
	  $(BIN)/jupyter nbconvert --to html --log-level WARN build/$$name.ipynb || exit 1; \
	done
	@echo "Executed chapters are in build/ (.ipynb and .html)."

test: setup system-deps
	$(BIN)/python -m pytest -q --durations=10

lab: setup
	$(BIN)/jupyter lab --notebook-dir=book

clean:
	rm -rf build .pytest_cache
