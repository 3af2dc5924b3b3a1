# afismc: every target that runs code goes through .venv, created on demand.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
NAME   ?= ramp
export MPLBACKEND := Agg

.PHONY: test test-slow test-long experiment report bench screenshot web-screenshot vulkan chromium clean distclean venv

venv: $(STAMP)

# Re-install whenever pyproject.toml changes.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

# the longer suites CI runs after make test: the full study, the bench's plumbing, the long fuzz campaign
test-long: $(STAMP)
	$(BIN)/python -m pytest -q -m "slow or fuzz"

experiment: $(STAMP)
	$(BIN)/afismc run experiments/$(NAME).toml

report: $(STAMP)
	$(BIN)/afismc report

# Mesa's software Vulkan driver (Debian mesa-vulkan-drivers), for the headless Rerun viewer.
VULKAN_ICD := /usr/share/vulkan/icd.d/lvp_icd.x86_64.json
vulkan:
	@test -e $(VULKAN_ICD) || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers; }

# Debian's Chromium, for the browser test of `afismc view --web` (tests/test_web.py).
chromium:
	@command -v chromium >/dev/null || test -x /usr/lib/chromium/chromium || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium; }

# The ramp run in Rerun's web viewer, as headless Chromium shows it (the browser test keeps its shot).
web-screenshot: $(STAMP) chromium
	AFISMC_SCREENSHOT_DIR=reports $(BIN)/python -m pytest -q tests/test_web.py

# A picture of the ramp experiment's AFISMC case, as the headless Rerun viewer draws it.
screenshot: $(STAMP) vulkan
	test -e runs/ramp/AFISMC.rrd || $(BIN)/afismc run experiments/ramp.toml
	$(BIN)/afismc screenshot runs/ramp/AFISMC.rrd reports/ramp_afismc_rerun.png --time 6

# AGAINST=<commit> also measures that commit's step and Monte Carlo beside this tree's
AGAINST ?=
bench: $(STAMP)
	$(BIN)/afismc bench $(if $(AGAINST),--against $(AGAINST))

# runs/ and caches only: reports/ and bench/ hold committed results (make report / make bench redo them)
clean:
	rm -rf runs .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV) *.egg-info
