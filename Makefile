# afismc: every target that runs code goes through .venv, created on demand.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
NAME   ?= ramp
export MPLBACKEND := Agg

.PHONY: test test-slow experiment report bench clean distclean venv

venv: $(STAMP)

# Re-install whenever pyproject.toml changes.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

experiment: $(STAMP)
	$(BIN)/afismc run experiments/$(NAME).toml

report: $(STAMP)
	$(BIN)/afismc report

bench: $(STAMP)
	$(BIN)/afismc bench

clean:
	rm -rf runs reports/*.png reports/thesis.md bench/results.json bench/results.md .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV) *.egg-info
