# The two commands of the README:
#   make demo   set everything up, then run `teachbot demo`
#   make test   set everything up, then run the whole test suite
# Every step is idempotent and skips work that is already done.

SHELL := /bin/bash
VENV ?= .venv
PYTHON ?= python3
PY := $(VENV)/bin/python
STAMP := $(VENV)/.teachbot-installed
DEB_PACKAGES := libportaudio2 espeak-ng sox graphviz pulseaudio pulseaudio-utils libsndfile1 \
  chromium chromium-driver libegl1 libegl-mesa0

.PHONY: setup system python model demo test unit bench clean

setup: system python model

# Debian packages, installed with apt-get when we are root and one is missing.
system:
	@missing=$$(for p in $(DEB_PACKAGES); do dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "ok installed" || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing Debian packages:" $$missing; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else \
	    echo "warning: missing Debian packages (install them as root):" $$missing >&2; \
	  fi; \
	fi

# The virtual environment (Python 3.11 or newer); reinstalled only when pyproject.toml changes.
python: $(STAMP)
$(STAMP): pyproject.toml
	@test -x $(PY) || { $(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
	  { echo "error: teachbot needs Python 3.11 or newer; $(PYTHON) is $$($(PYTHON) --version 2>&1)." \
	    "Run make PYTHON=python3.11 (or newer)" >&2; exit 1; }; $(PYTHON) -m venv $(VENV); }
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test]"
	@touch $(STAMP)
	@echo "teachbot is installed as $(VENV)/bin/teachbot; to type just teachbot:" \
	  "export PATH=\"$$PWD/$(VENV)/bin:\$$PATH\" (or: source $(VENV)/bin/activate)"

# The English Vosk model, fetched once into the project cache.
model: $(STAMP)
	@$(PY) -m cli model fetch

demo: setup
	$(VENV)/bin/teachbot demo

test: setup
	$(VENV)/bin/python -m pytest

# The unit tests only (no sim, daemon, model or audio device).
unit: python
	$(VENV)/bin/python -m pytest -m "not integration"

bench: setup
	@for b in bench/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache .hypothesis
