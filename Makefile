# Quick start: `make demo` and `make test` do all the set-up they need.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup demo test bench figures clean clean-cache

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch's CPU build first: an unpinned torch would pull a multi-GB CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[dev]"
	# numba compiles the kernels on first use (one to four minutes): do it here, once, with a message.
	$(PY) -m evaluation.warmup
	touch $(STAMP)

setup: $(STAMP)

# The main job: the paper's baseline (SHS + formation + cascade) evaluated on the paper's scenario.
demo: $(STAMP)
	$(VENV)/bin/climb-eval --policy baseline --config configs/paper.yaml --episodes 3 --seed 0 --out demo_out --overwrite

test: $(STAMP)
	$(PY) -m pytest -q -n 2

bench: $(STAMP)
	$(PY) benchmarks/geometry.py
	$(PY) benchmarks/dynamics.py
	$(PY) benchmarks/env.py

figures: $(STAMP)
	$(PY) scripts/geometry_demo.py --out docs/figures
	$(PY) scripts/appendix_fig14.py --out docs/figures/appendix_fig14.png
	$(PY) scripts/paper_figures.py --out docs/figures
	$(PY) scripts/readme_frame.py --out docs/figures/frame.png

# numba's disk cache does not follow a kernel's calls into other modules: clear it after editing one.
clean-cache:
	find climb_env agents evaluation train -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) demo_out .pytest_cache .hypothesis
