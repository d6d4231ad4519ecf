# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export RL_LOGGING_LEVEL ?= WARNING

.PHONY: install demo test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip setuptools wheel
	# torch first and pinned: an unpinned torch makes pip fetch a multi-GB CUDA build.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[test,ray]"
	touch $(STAMP)

install: $(STAMP)

# The cliff study's main rows (QL gamma 0.6/0.9/1, QL-LP, time-aware QL, MC, MC-LP) x 5 seeds through the seed-batched
# tabular engine: a table of exact greedy success per row, and figures in outputs/demo/. Resumable: delete
# outputs/demo/runs to start over.
demo: $(STAMP)
	$(PY) recipes/study_cliff.py --rows demo --seeds 5 --budgets 1000 --out outputs/demo/runs --figures outputs/demo --readme outputs/demo/README.md

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m pip install -q -e ".[bench]"  # Stable-Baselines3 for bench_vs_sb3.py
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) build dist *.egg-info outputs
