# avhead: `make demo` runs the whole pipeline, `make test` runs lint and the test suite.
# Both set up everything first: Debian packages (apt-get when root), a virtual environment in
# $(VENV) and the Python packages. Override e.g. `make test PYTHON=python3.12 VENV=/tmp/venv`.

PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.avhead-installed
PYTEST_ARGS ?=
DEMO_ARGS ?=
# The demo folder the command benchmark runs the real commands on (made by 'avhead demo').
BENCH_DEMO ?= .cache/bench-demo

# Qt (offscreen) + QtMultimedia, pyrender on EGL (Mesa), and what the wheels link against;
# the online experiment: npm (jsPsych from the npm registry), espeak-ng (the sound-check words),
# chromium + chromium-driver (its browser tests, through Selenium). Qt's xcb platform plugin
# (real windows): every library `ldd` lists for PySide6/Qt/plugins/platforms/libqxcb.so and
# libQt6XcbQpa.so; the real-window tests start their own Xvfb server and a private PulseAudio
# daemon (recorded with parec).
DEBIAN_PACKAGES := python3-venv libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri libgles2 \
	libxkbcommon0 libfontconfig1 libglib2.0-0 libdbus-1-3 libva-drm2 libpulse0 \
	libgssapi-krb5-2 libxrandr2 libxcb-cursor0 libsm6 libice6 \
	nodejs npm espeak-ng chromium chromium-driver \
	libxkbcommon-x11-0 libxcb1 libx11-6 libx11-xcb1 libxcb-icccm4 libxcb-util1 libxcb-image0 \
	libxcb-keysyms1 libxcb-randr0 libxcb-render0 libxcb-render-util0 libxcb-shm0 libxcb-sync1 \
	libxcb-xfixes0 libxcb-shape0 libxcb-xkb1 libglx0 libfreetype6 \
	xvfb pulseaudio pulseaudio-utils
# jsPsych 8 and its plugins, pinned by perceptual/web/package-lock.json (node_modules is not
# committed; `avhead experiment web` also runs npm ci itself when they are missing).
WEB_MODULES := perceptual/web/node_modules/.package-lock.json

# The reference data: $(AVHEAD_DATA) if set, else ../shared/data beside a checkout when present
# (else avhead falls back to its per-user cache and says what to set).
ifeq ($(strip $(AVHEAD_DATA)),)
ifneq ($(wildcard ../shared/data/candide3/candide3.wfm),)
export AVHEAD_DATA := $(abspath ../shared/data)
endif
endif

export QT_QPA_PLATFORM ?= offscreen
export PYOPENGL_PLATFORM ?= egl
export MPLBACKEND ?= Agg

.PHONY: all demo test check-model check-stimuli lint format deps venv node web-deps bench clean docs

all: test

deps:
	@bash scripts/ensure-debian-packages.sh $(DEBIAN_PACKAGES)

$(STAMP): pyproject.toml | deps
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || { \
	  echo "avhead: '$(PYTHON) -m venv' failed; on Debian: sudo apt-get install -y python3-venv" >&2; exit 1; }
	$(PY) -m pip install --quiet --upgrade pip
	@# The plain OpenCV builds share the cv2 package with the contrib build avhead uses: remove
	@# them first (an environment made by an earlier version has opencv-python-headless).
	$(PY) -m pip uninstall --quiet --yes opencv-python-headless opencv-python 2>/dev/null || true
	$(PY) -m pip install --quiet -e '.[test,docs]'
	@touch $@

venv: $(STAMP) $(WEB_MODULES)

$(WEB_MODULES): perceptual/web/package.json perceptual/web/package-lock.json | deps
	cd perceptual/web && npm ci --no-audit --no-fund --loglevel=error

web-deps: $(WEB_MODULES)

# three.js from the npm registry (package-lock.json) for the glTF viewer test: `npm ci` when
# node_modules is missing or older than the lock file.
NPM_STAMP := node_modules/.avhead-npm-installed
$(NPM_STAMP): package.json package-lock.json | deps
	@if command -v npm >/dev/null 2>&1; then \
	  npm ci --no-audit --no-fund && touch $@; \
	else \
	  echo "avhead: npm is missing (Debian: sudo apt-get install -y npm): the three.js test will be skipped" >&2; \
	fi

node: $(NPM_STAMP)

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: $(STAMP)
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

# Two test processes on two cores, one BLAS thread each (more only adds OpenBLAS hand-off stalls).
test: lint node $(WEB_MODULES)
	OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 $(PY) -m pytest -n 2 --dist loadgroup $(PYTEST_ARGS)
	@$(MAKE) --no-print-directory docs
	@$(MAKE) --no-print-directory check-model
	@$(MAKE) --no-print-directory check-stimuli

# The model-quality regression check on GRID s1 (needs the reference data): build the corpus
# (face tracking), train the README's model (N=28, M=5, t_c=3) and compare its held-out AMSE/ACC
# with the committed baseline; fails on a regression beyond the tolerance (avhead check).
CHECK_DIR ?= .cache/model-check
BASELINE ?= benchmarks/results/s1_baseline.json
check-model: $(STAMP)
	@if [ -z "$$AVHEAD_DATA" ]; then \
	  echo "model regression check skipped: AVHEAD_DATA is not set (the GRID s1 data is needed)"; \
	  exit 0; fi; \
	set -e; \
	echo "model regression check: GRID s1 corpus, N=28 M=5 t_c=3 model, against $(BASELINE)"; \
	$(PY) -m avhead -q corpus build grid --speaker s1 -o $(CHECK_DIR)/corpus; \
	$(PY) -m avhead -q train --corpus $(CHECK_DIR)/corpus -o $(CHECK_DIR)/model.avhmm; \
	$(PY) -m avhead check --model $(CHECK_DIR)/model.avhmm --corpus $(CHECK_DIR)/corpus \
	  --baseline $(BASELINE)

# The perceptual regression check (needs check-model's model): a small grid-letters set built
# with that model and head, scored by the model observer, compared with the committed baseline
# (visual-only bilabial accuracy of the speech-driven head, objective C_V); then the same check
# on a deliberately broken synthesis (the head frozen at rest), which must fail with exit 1.
STIMULUS_BASELINE ?= benchmarks/results/stimulus_baseline.json
check-stimuli: $(STAMP)
	@if [ -z "$$AVHEAD_DATA" ]; then \
	  echo "stimulus regression check skipped: AVHEAD_DATA is not set (the GRID s1 data is needed)"; \
	  exit 0; fi; \
	set -e; \
	echo "stimulus regression check (MODEL OBSERVER): protocols/grid-letters-check.toml, against $(STIMULUS_BASELINE)"; \
	$(PY) -m avhead -q check --stimuli protocols/grid-letters-check.toml \
	  --model $(CHECK_DIR)/model.avhmm --baseline $(STIMULUS_BASELINE) --work $(CHECK_DIR)/stimuli; \
	echo "the same check on a deliberately broken synthesis (head frozen at rest) must fail:"; \
	code=0; $(PY) -m avhead -q check --stimuli protocols/grid-letters-check.toml \
	  --model $(CHECK_DIR)/model.avhmm --baseline $(STIMULUS_BASELINE) --work $(CHECK_DIR)/stimuli \
	  --degrade frozen || code=$$?; \
	if [ "$$code" != 1 ]; then \
	  echo "FAIL: the stimulus check did not catch a frozen head (exit $$code, expected 1)"; exit 1; fi; \
	echo "OK: the broken synthesis was caught"

# The API reference (Sphinx + numpydoc), built with warnings as errors: build/docs/index.html.
docs: $(STAMP)
	rm -rf docs/api/generated
	$(PY) -m sphinx -q -W --keep-going -b html docs/api build/docs
	@echo "API reference: build/docs/index.html"

demo: $(STAMP)
	$(PY) -m avhead demo $(DEMO_ARGS)

# The speed benchmarks (each prints a table and writes benchmarks/results/*.json). They compare
# against their peers in the same run; run them on a quiet machine.
bench: $(STAMP)
	$(PY) benchmarks/bench_features.py
	$(PY) benchmarks/bench_hmm.py
	$(PY) benchmarks/bench_tracking.py
	$(PY) benchmarks/bench_render.py
	rm -rf .cache/bench-corpus && $(PY) benchmarks/bench_corpus_build.py --output .cache/bench-corpus
	$(PY) benchmarks/report_speed.py
	$(PY) -m avhead demo -o $(BENCH_DEMO) && $(PY) benchmarks/bench_commands.py --demo $(BENCH_DEMO)

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache build *.egg-info
