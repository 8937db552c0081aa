# BC-Z, the book. Two commands matter (see README.md):
#   make book   set up .venv, execute every chapter (default mode) into build/
#   make test   set up .venv, run the library tests and every chapter (quick mode)
#               (and the LeRobot round trip in .venv-lerobot, Python 3.12)
# and `make lab` opens JupyterLab on book/ for reading; `make site` executes every chapter
# (default mode; BCZ_QUICK=1 for quick) into a static website, build/site/_build/html/.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.bcz-installed
CHAPTERS := $(sort $(wildcard book/[0-9][0-9]_*.py))
export MUJOCO_GL ?= egl

.PHONY: setup book site test lab clean system-deps test-lerobot lerobot-setup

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

# The chapters executed once each, then rendered by Jupyter Book 1 (bcz_lib/site.py).
site: setup
	$(BIN)/python -m bcz_lib.site build/site

test: setup system-deps lerobot-setup
	$(BIN)/python -m pytest -q --durations=10

# The LeRobot export's round trip (issue 23): lerobot >= 0.5 needs Python >= 3.12 and the book's .venv is 3.11, so
# it gets a venv of its own, from pyenv's 3.12 (or PYTHON312=...; without one it is skipped, and fails under CI).
# The CPU wheel of torch on this disk is for 3.11 only: on 3.12, torch 2.13.0 comes from PyPI, a CUDA build (~5 GB
# with its nvidia-* wheels) that runs on the CPU, named again beside the extra so that lerobot's range keeps it.
# `make test` builds this venv and tests/test_lerobot.py runs the round trip in it; `make test-lerobot` runs only that.
LEROBOT_VENV := .venv-lerobot
PYTHON312 ?= $(shell for c in "python3.12" "env PYENV_VERSION=3.12 python3.12"; do \
  $$c -c 'import sys; print(sys.executable)' 2>/dev/null && break; done)

lerobot-setup:
	@if [ -z "$(PYTHON312)" ]; then echo "no Python 3.12 found, so no $(LEROBOT_VENV) and no LeRobot round trip" \
	  "(lerobot >= 0.5 needs Python >= 3.12: pyenv install 3.12, or make PYTHON312=/path/to/python3.12)" >&2; \
	else $(MAKE) --no-print-directory $(LEROBOT_VENV)/.bcz-installed; fi

$(LEROBOT_VENV)/.bcz-installed: pyproject.toml
	$(PYTHON312) -m venv $(LEROBOT_VENV)
	$(LEROBOT_VENV)/bin/python -m pip install --quiet --no-cache-dir --upgrade pip
	$(LEROBOT_VENV)/bin/python -m pip install --quiet --no-cache-dir "torch==2.13.0"
	$(LEROBOT_VENV)/bin/python -m pip install --quiet --no-cache-dir "torch==2.13.0" -e ".[lerobot]" "pytest>=8.0"
	bash .ci/install_ffmpeg.sh || echo "no FFmpeg libraries for torchcodec: the round trip decodes with PyAV" >&2
	touch $@

test-lerobot: lerobot-setup
	@test -x $(LEROBOT_VENV)/bin/python || { echo "make test-lerobot: no $(LEROBOT_VENV) (see above)" >&2; exit 1; }
	HF_HUB_OFFLINE=1 $(LEROBOT_VENV)/bin/python -m pytest -q -rs --noconftest tests/test_lerobot.py

lab: setup
	$(BIN)/jupyter lab --notebook-dir=book

clean:
	rm -rf build .pytest_cache
