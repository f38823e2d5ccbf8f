# robopid — every target sets up .venv itself when missing or stale.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test bench fmus clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

fmus: $(STAMP)
	$(PY) build_fmus.py

RESULTS ?= results

demo: $(STAMP)
	$(PY) build_fmus.py
	$(VENV)/bin/robopid tune --lambda 0.5 --step 0.001
	$(VENV)/bin/robopid tune --lambda 0.1 --step 0.001
	$(VENV)/bin/robopid run scenarios/paper_fig5.toml --out $(RESULTS)/paper_fig5
	$(VENV)/bin/robopid run scenarios/paper_fig6.toml --out $(RESULTS)/paper_fig6
	$(VENV)/bin/robopid run scenarios/swap_plants.toml --out $(RESULTS)/swap_plants
	$(VENV)/bin/robopid campaign campaigns/lambda_mass_map.toml --out $(RESULTS)/lambda_mass_map
	$(VENV)/bin/robopid campaign campaigns/mass_monte_carlo.toml --out $(RESULTS)/mass_monte_carlo
	@echo "figures and tables: $(RESULTS)/paper_fig5/, $(RESULTS)/paper_fig6/, $(RESULTS)/swap_plants/ (summary.md, *.png, results.csv)"
	@echo "robustness maps: $(RESULTS)/lambda_mass_map/, $(RESULTS)/mass_monte_carlo/ (summary.md, *.png, runs.csv)"

# Test modules are spread over TEST_WORKERS processes (pytest-xdist), each file whole on one worker
# (its module fixtures run once); TEST_WORKERS=0 runs them in this process, one after the other.
TEST_WORKERS ?= 2

test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

bench: $(STAMP)
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) fmus/*.fmu results build
