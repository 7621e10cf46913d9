# The README's two commands. Each sets everything up first (idempotent, cached), then runs.
.PHONY: setup demo demo-quick test test-quick bench bench-cpu bench-gpu

setup:
	@bash scripts/setup.sh

demo: setup          ## the whole system on built-in data -> outputs/demo/report.md (21-23 min on 2 cores with native bf16, 1-1.5 h without: docs/results_demo.md)
	.venv/bin/depth-wm demo

demo-quick: setup    ## 4-minute smoke run of the demo (learns nothing)
	.venv/bin/depth-wm demo --quick

test: setup          ## the full test suite (what CI runs)
	.venv/bin/python -m pytest

test-quick: setup    ## skip end-to-end cases marked slow
	.venv/bin/python -m pytest -m "not slow"

bench: setup
	.venv/bin/python benchmarks/bench_train.py

bench-cpu: setup     ## the performance targets on this CPU, then the loader (~15 min on 2 cores)
	cd benchmarks && ../.venv/bin/python bench_targets.py && ../.venv/bin/python bench_loader.py

bench-gpu: setup     ## the same on a CUDA GPU (224 px bf16 batch 128, MFU, CEM, merged vs vanilla; < 5 min on an H100)
	cd benchmarks && ../.venv/bin/python bench_targets.py --device cuda && ../.venv/bin/python bench_loader.py --items 100
