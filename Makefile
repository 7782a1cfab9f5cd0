# Benchmarks (not part of the test run). Each prints what it measured and whether it met its target.
PY ?= python

.PHONY: test bench
test:
	$(PY) -m pytest -q

bench:
	$(PY) bench/bench_wrapper.py
	$(PY) bench/bench_ppo_overhead.py
	$(PY) bench/bench_parallel.py
	$(PY) bench/bench_plan.py
	$(PY) bench/bench_sweep.py
	$(PY) bench/bench_training_cost.py
	$(PY) bench/bench_rerun.py
	$(PY) bench/bench_pool_exit.py
