# The two commands of the README: `make demo` and `make test`. Both bootstrap .venv first.
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test test-fast lint bench

$(STAMP): pyproject.toml scripts/bootstrap.sh
	./scripts/bootstrap.sh

demo: $(STAMP)
	$(VENV)/bin/swatchlab demo --demosaic half

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports --no-cache
	$(VENV)/bin/python -m pytest

# The inner loop: the tests not marked slow (under 4 minutes on 2 cores).
test-fast: $(STAMP)
	$(VENV)/bin/python -m pytest -m "not slow"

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
