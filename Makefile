# `make check` is what CI (.ci/run) runs after its install: the lint, then the tests.
# Benchmarks (`make bench`) are not part of it; each prints what it measured and whether it met
# its target.
PY ?= python
# bench_rerun.py times a fully cached rerun of a finished `quick` study: its store
QUICK_STORE ?= /work/runs/quick-store

.PHONY: check lint format test test-fast bench
check: lint test

lint:
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	.ci/mypy

# rewrite what `make lint` would refuse and ruff can fix
format:
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

test:
	$(PY) -m pytest -q

# the edit loop's tier: what needs no whole study, no training and no Prefect server
test-fast:
	$(PY) -m pytest -q -m "not slow and not heavy"

# the runs docs/performance.md reports, with its flags
bench:
	$(PY) bench/bench_wrapper.py
	$(PY) bench/bench_ppo_overhead.py
	$(PY) bench/bench_parallel.py --budget 32768
	$(PY) bench/bench_plan.py
	$(PY) bench/bench_sweep.py
	$(PY) bench/bench_training_cost.py --steps 8192
	$(PY) bench/bench_rerun.py --store $(QUICK_STORE)
	$(PY) bench/bench_pool_exit.py
	$(PY) bench/bench_checkpoint_memory.py --filled 300000
