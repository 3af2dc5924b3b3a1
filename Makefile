# afismc: every target that runs code goes through .venv, created on demand.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
NAME   ?= ramp
export MPLBACKEND := Agg

.PHONY: test test-quick test-report test-slow test-long experiment report report-check docs wheel-check bench screenshot web-screenshot vulkan chromium clean distclean venv

venv: $(STAMP)

# Re-install whenever pyproject.toml changes, through uv (from PyPI, into the venv): it resolves the
# same releases as pip but downloads and unpacks in parallel, and byte-compiles every file on both
# cores (measured on a fresh venv: 28-40 s against pip's 95 s).  The bytecode is written at install
# because on a machine with PYTHONDONTWRITEBYTECODE set (as the CI machine) Python would never cache
# it, and every test process would compile its imports again (make test measured 87 s slower so).
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check 'uv>=0.5,<1'
	$(BIN)/python -m uv pip install --quiet --python $(BIN)/python --compile-bytecode -e '.[test]'
	touch $(STAMP)

# ruff, then mypy beside the suite on both cores (pytest-xdist; mypy's ~12 s of one core overlaps the
# workers' start-up and collection); either failing fails the target; the slow oracles are behind
# markers (test-long)
test: $(STAMP)
	$(BIN)/ruff check .
	log=$$(mktemp); $(BIN)/mypy > $$log 2>&1 & mypy=$$!; \
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup; rc=$$?; \
	wait $$mypy; mrc=$$?; cat $$log; rm -f $$log; \
	test $$mrc -eq 0 && exit $$rc || exit $$mrc

# the fast, wide part: configs, the controllers' oracles, one run per robot, the CLI's refusals (< 1 min)
test-quick: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup -m quick

# the Sphinx site, warnings as errors
docs: $(STAMP)
	$(BIN)/sphinx-build -q -W --keep-going -b html docs docs/_build/html

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

# the longer suites CI runs after make test: the full study, the bench's plumbing, the long fuzz campaign
test-long: $(STAMP)
	$(BIN)/python -m pytest -q -m "slow or fuzz"

# every section of make report on small inputs (half an hour on 2 cores)
test-report: $(STAMP)
	$(BIN)/python -m pytest -q -m report_sections tests/test_report.py

experiment: $(STAMP)
	$(BIN)/afismc run experiments/$(NAME).toml

report: $(STAMP)
	$(BIN)/afismc report

# the wheel as a user installs it: built, installed with its dependencies from the registry into a
# bare venv, then run from a folder outside the checkout (a shipped experiment by name, the listing)
WHEEL_TMP ?= /tmp/afismc-wheel-check
wheel-check: $(STAMP)
	rm -rf $(WHEEL_TMP) && mkdir -p $(WHEEL_TMP)/src $(WHEEL_TMP)/user
	git ls-files -co --exclude-standard afismc models experiments pyproject.toml README.md | \
		xargs -I{} cp --parents {} $(WHEEL_TMP)/src
	$(BIN)/python -m pip wheel --no-deps -q -w $(WHEEL_TMP)/dist $(WHEEL_TMP)/src
	$(PYTHON) -m venv $(WHEEL_TMP)/venv
	$(WHEEL_TMP)/venv/bin/python -m pip install -q $(WHEEL_TMP)/dist/afismc-*.whl
	cd $(WHEEL_TMP)/user && $(WHEEL_TMP)/venv/bin/afismc list
	cd $(WHEEL_TMP)/user && $(WHEEL_TMP)/venv/bin/afismc run ramp --no-plots --out out
	test -s $(WHEEL_TMP)/user/out/ramp/summary.json

# the committed reports/thesis.md against what the code prints now (cheap: the sections' inputs)
report-check: $(STAMP)
	$(BIN)/afismc report --check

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
	rm -rf runs .pytest_cache docs/_build docs/generated build dist
	find . -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV) *.egg-info
