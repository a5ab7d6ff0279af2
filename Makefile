# depal developer entry points. `make test` and `make demo` work on a fresh machine:
# they create .venv, install depal with its test dependencies, and install the Debian
# package libusb-1.0-0 when Open3D cannot import without it.
VENV   ?= .venv
PYTHON ?= python3
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.depal-installed

.PHONY: setup test lint demo bench clean-venv

setup: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@$(PY) -c "import open3d" 2>/dev/null || { \
	  echo "Open3D cannot import: installing the Debian package libusb-1.0-0"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
	  $$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq libusb-1.0-0; }
	$(PY) -c "import open3d, rerun, cv2, framework, plugins"
	@touch $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check .

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/python -m pytest

demo: $(STAMP)
	$(VENV)/bin/depal demo

bench: $(STAMP)
	$(VENV)/bin/depal bench

clean-venv:
	rm -rf $(VENV)
