# glaam developer entry points. Works on a fresh Debian machine that has only
# python3.11 and make (CI: `bash .ci/run` as root, no stdin).
#
#   make test    system GL libraries + venv, then the whole test suite (what CI runs)
#   make test-fast   the same without the tests marked slow (whole-pipeline runs)
#   make demo    the end-to-end demo into demo-out/
#   make bench   warp timings
#   make gpu-check   GL tests and Table 1 on the machine's GL driver and on llvmpipe
#   make bench-peer  Table 1 with MediaPipe's FaceMesh timed beside it (own venv)
#   make clean   build/test litter (keeps .venv; `make distclean` drops it)

PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

# Mesa's EGL (llvmpipe) for the GL warp, and OSMesa as the fallback.
SYSDEPS := libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6
# Debian splits venv/ensurepip out of python3.X: python3.11 -> python3.11-venv.
VENV_PKG := $(notdir $(PYTHON))-venv

# sudo only when not root and sudo exists; env passes DEBIAN_FRONTEND through it.
SUDO := $(shell [ "$$(id -u)" = 0 ] || ! command -v sudo >/dev/null 2>&1 || echo sudo)
APT  := $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get

# $(call apt_ensure,packages): install those dpkg does not list as installed
# ("deinstall ... config-files" counts as missing), else do nothing.
define apt_ensure
	@if ! command -v dpkg >/dev/null 2>&1; then \
	  echo "not a Debian system: make sure these are installed: $(1)"; exit 0; fi; \
	missing=""; \
	for p in $(1); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q 'ok installed' || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian packages:$$missing"; \
	  $(APT) update && $(APT) install -y --no-install-recommends $$missing; \
	fi
endef

.PHONY: all venv sysdeps _venv_pkg test test-fast demo bench gpu-check bench-peer clean distclean

all: test

sysdeps:
	$(call apt_ensure,$(SYSDEPS))

# The package byte-compiled as a wheel's install does (only files changed since): an editable
# install leaves it to the first import, which under PYTHONDONTWRITEBYTECODE compiles every module
# again in each command (0.2 s of every glaam command).
venv: $(STAMP)
	@$(PY) -m compileall -q glaam

$(PY):
	@$(PYTHON) -c 'import ensurepip, venv' 2>/dev/null || $(MAKE) --no-print-directory _venv_pkg
	$(PYTHON) -m venv $(VENV) || { rm -rf $(VENV); exit 1; }

_venv_pkg:
	$(call apt_ensure,$(VENV_PKG))

# Reinstall only when the project metadata changed (or the venv is new).
$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --disable-pip-version-check -q -e '.[dev,demo,cluster,teacher,detector,fast]'
	touch $@

test: sysdeps venv
	LP_NUM_THREADS=0 $(PY) -m pytest -q

test-fast: sysdeps venv
	LP_NUM_THREADS=0 $(PY) -m pytest -q -m "not slow"

demo: sysdeps venv
	LP_NUM_THREADS=0 $(VENV)/bin/glaam demo --out demo-out

bench: sysdeps venv
	LP_NUM_THREADS=0 $(VENV)/bin/glaam bench warp

gpu-check: sysdeps venv
	PYTHON=$(PY) bash benchmarks/gpu_check.sh

# MediaPipe's legacy FaceMesh lives in 0.10.x (1.x dropped it and ships no
# models); it brings the contrib OpenCV, which would replace the headless one,
# so the peer gets a venv of its own with glaam installed beside it.
PEER_VENV := .venv-peer
bench-peer: sysdeps
	@$(PYTHON) -c 'import ensurepip, venv' 2>/dev/null || $(MAKE) --no-print-directory _venv_pkg
	@[ -x $(PEER_VENV)/bin/python ] || $(PYTHON) -m venv $(PEER_VENV)
	$(PEER_VENV)/bin/python -m pip install --disable-pip-version-check -q "mediapipe==0.10.14" "numpy>=1.26" \
	  "opencv-contrib-python>=4.8,<4.13" "moderngl>=5.10" "tqdm>=4.66" "threadpoolctl>=3.1" \
	  "scikit-image>=0.22" "matplotlib>=3.8" "numba>=0.59" "dlib-bin>=19.24"
	$(PEER_VENV)/bin/python -m pip install --disable-pip-version-check -q --no-deps -e .
	LP_NUM_THREADS=0 $(PEER_VENV)/bin/glaam bench --peer mediapipe

clean:
	rm -rf build dist *.egg-info .pytest_cache .hypothesis demo-out glaam-out
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV) $(PEER_VENV)
