# The two commands of the README: `make demo` and `make test`. Both bootstrap .venv first.
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast lint bench
# The suite on every core (pytest-xdist): one worker per core, a test module (or the demo's modules) per worker;
# tests/conftest.py says how they are grouped. `make test PARALLEL=` runs it in one process.
PARALLEL := -n auto --dist loadgroup --no-loadscope-reorder

$(STAMP): pyproject.toml scripts/bootstrap.sh
	./scripts/bootstrap.sh

demo: $(STAMP)
	$(VENV)/bin/swatchlab demo --demosaic half

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports --no-cache
	$(VENV)/bin/python -m pytest $(PARALLEL)

# The inner loop: the tests not marked slow.
test-fast: $(STAMP)
	$(VENV)/bin/python -m pytest -m "not slow" $(PARALLEL)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports --no-cache

bench: $(STAMP)
	$(VENV)/bin/python benchmarks/ingest_throughput.py
	$(VENV)/bin/python benchmarks/fiber_vs_hair.py
	$(VENV)/bin/python benchmarks/calibration_vs_peers.py
	$(VENV)/bin/python benchmarks/fit_convergence.py
	$(VENV)/bin/python benchmarks/gallery_load.py
	$(VENV)/bin/python benchmarks/model_cost.py
	$(VENV)/bin/python benchmarks/trade_curves.py
