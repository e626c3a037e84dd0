# Two commands do all set-up: `make repro` and `make test`.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
THREE := node_modules/three/build/three.min.js

.PHONY: repro test install libusb chromium clean-venv gpu-wheels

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

# The HTML report's 3D view: three.js from the npm registry, as package-lock.json pins it.
$(THREE): package-lock.json
	npm ci --no-audit --no-fund --silent
	touch $@

# The HTML report's browser test drives the Debian chromium package.
chromium:
	@command -v chromium >/dev/null || \
	  (apt-get update -qq && apt-get install -y -qq chromium)

# The project's own bytecode, written once: pip compiles the packages it installs, but not
# an editable project, and where PYTHONDONTWRITEBYTECODE is set (as on this machine kind)
# every process (each DVC stage, Dask worker and test subprocess) compiled them again.
# Only changed files are rewritten.
install: libusb $(STAMP) $(THREE)
	$(PY) -m compileall -q -j 0 animehair pipeline stages schemas model benchmarks >/dev/null

repro: install
	PATH="$(CURDIR)/$(VENV)/bin:$$PATH" $(VENV)/bin/dvc repro

test: install chromium
	$(VENV)/bin/ruff check .
	$(VENV)/bin/python -m pytest

clean-venv:
	rm -rf $(VENV)

# Wheels the GPU machine's image lacks (Python 3.12), for benchmarks/gpu_run.sh: carry .whl.
GPU_WHEELS := trimesh==5.2.5 dask==2026.11.0 distributed==2026.11.0 partd==1.4.2 \
  locket==1.0.0 tblib==3.2.2 zict==3.0.0 tornado==6.6.2 x-transformers==2.7.6 \
  gateloop-transformer==0.2.5 einx==0.4.3 frozendict==2.5.1 loguru==0.8.0 \
  rotary-embedding-torch==0.9.2
gpu-wheels: | $(PY)
	grep -qx '/.whl/' .git/info/exclude || echo '/.whl/' >> .git/info/exclude
	$(PY) -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
	  --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 \
	  --platform manylinux2014_x86_64 --platform any -d .whl $(GPU_WHEELS)
