# Two commands a newcomer needs: `make run` and `make test`. Both set up .venv from the
# repo's own files (torch==2.13.0 CPU comes from the machine's local wheel store).
VENV  ?= .venv
PY    := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
# headless Chromium for the ground-station view's browser test (npm, pinned by the lock file)
BROWSER       := tools/browser
BROWSER_STAMP := $(BROWSER)/node_modules/.installed-stamp
export SDL_VIDEODRIVER ?= dummy
export SDL_AUDIODRIVER ?= dummy
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export PYGAME_HIDE_SUPPORT_PROMPT := 1

.PHONY: setup run run-px4 run-rosflight test lint bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

# Never fails setup: without npm, or if the registry cannot be reached, the browser test
# skips (with its reason) and everything else runs.
$(BROWSER_STAMP): $(BROWSER)/package.json $(BROWSER)/package-lock.json
	@if ! command -v npm >/dev/null 2>&1; then \
	  echo "setup: npm not found; skipping the headless browser ($(BROWSER)); its test will skip"; \
	elif npm ci --prefix $(BROWSER) --no-audit --no-fund --loglevel=error; then \
	  touch $@; \
	else \
	  rm -rf $(BROWSER)/node_modules; \
	  echo "setup: npm ci in $(BROWSER) failed; the browser test will skip"; \
	fi

setup: $(STAMP) $(BROWSER_STAMP)

run: setup
	$(VENV)/bin/aerolearn run --config configs/sitl.toml

# The static-pad session on a real PX4 (SITL + SIH, ../shared/px4-sitl or $AEROLEARN_PX4_SITL):
# PX4 on a free instance 1-9 and free ports, the pad camera, configs/px4-sih.toml, PX4 stopped.
# `make run-px4 ARGS=--quick` for 2 demonstrations, 1 rollout, 1 intervention, few epochs.
run-px4: setup
	$(PY) tools/run_px4.py $(ARGS)

# the whole session on the real ROSflight firmware (../shared/rosflight-sil or $AEROLEARN_ROSFLIGHT_SIL)
run-rosflight: setup
	$(PY) -m sitl.endpoints.rf_sil_session --config configs/rosflight-sil.toml

test: setup
	$(PY) -m pytest -q

lint: setup
	$(VENV)/bin/ruff check aerolearn sitl tests tools
	$(VENV)/bin/mypy aerolearn sitl

bench: setup
	$(PY) tools/bench_sitl.py
	$(PY) tools/bench_inference.py

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache *.egg-info $(BROWSER)/node_modules
