# Two commands do all set-up: `make repro` and `make test`.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: repro test install libusb clean-venv

$(PY):
	python3 -m venv $(VENV)

# open3d needs libusb at import time.
libusb:
	@ldconfig -p | grep -q libusb-1.0.so.0 || \
	  (apt-get update -qq && apt-get install -y -qq libusb-1.0-0)

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install -q --upgrade pip
	# The CPU build of torch lies on disk; any other request pulls a CUDA build.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

install: libusb $(STAMP)

repro: install
	PATH="$(CURDIR)/$(VENV)/bin:$$PATH" $(VENV)/bin/dvc repro

test: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/python -m pytest

clean-venv:
	rm -rf $(VENV)
