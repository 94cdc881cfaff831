# SPDX-License-Identifier: LGPL-2.1-or-later
PY := /usr/bin/python3

.PHONY: deps demo test quick study bench

deps:
	@scripts/install-deps

demo: deps
	@scripts/demo

# (the 15 slowest tests listed at the end: where the time goes)
test: deps
	$(PY) -m pytest -q --durations=15 tests

# the fast part: the numpy core and the tests not marked slow (a few minutes)
quick: deps
	$(PY) -m pytest -q tests/unit tests/integration -m "not slow"

study: deps
	$(PY) -m core.study --out resources/study

bench: deps
	$(PY) bench/compare.py --out bench
	$(PY) bench/scaling.py --out bench
	$(PY) bench/seed_reproduction.py --out bench
	$(PY) bench/indentation.py --out bench
	$(PY) bench/bending.py --out bench --jobs 2
	$(PY) bench/patch_totals.py --out bench --before-json bench/patch_totals_before.json
	$(PY) bench/uv_grid_sweep.py --out bench
	$(PY) bench/results.py --out bench
