# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
TORCH_INDEX ?=
# The TorchRL stack, pinned exactly by constraints/torchrl-$(TORCHRL).txt: 0.15 (the newest supported, the default) or
# 0.14 (the oldest, `make test-compat`). The stamp names it, so that a venv switched to the other one is reinstalled.
TORCHRL ?= 0.15
CONSTRAINTS := constraints/torchrl-$(TORCHRL).txt
STAMP := $(VENV)/.installed-torchrl$(TORCHRL)
PIP := $(PY) -m pip install -q
export RL_LOGGING_LEVEL ?= WARNING
# Bytecode is written as each module is first imported, into .venv/pycache (nothing beside the sources), even where
# PYTHONDONTWRITEBYTECODE is set: else every test process would compile torch again. Compiling all of site-packages at
# install instead took 28 s here, for modules the tests never import.
export PYTHONPYCACHEPREFIX ?= $(CURDIR)/$(VENV)/pycache
unexport PYTHONDONTWRITEBYTECODE

.PHONY: install demo lint format test test-compat mutate bench clean

$(STAMP): pyproject.toml $(CONSTRAINTS)
	rm -f $(VENV)/.installed*
	# pip comes from the interpreter's own pip where it has one new enough (22.3, `--python`): 2 s, against 5-7 s for
	# ensurepip. An editable install needs pip >= 21.3.
	$(PYTHON) -m venv --without-pip $(VENV)
	$(PYTHON) -m pip --python $(PY) install -q --no-compile "pip>=21.3" || ($(PY) -m ensurepip && $(PIP) "pip>=21.3")
	# torch first and pinned. On Linux PyPI's torch is the CUDA build (GBs): TORCH_INDEX=https://download.pytorch.org/whl/cpu
	# gets the CPU one.
	$(PIP) --no-compile torch==2.13.0 $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	# One resolve and one editable build for everything `make test` needs, the docs extra included (video: the MP4
	# encoder; tensorboard: the video in an event file; slurm: reproduce's SLURM dry run).
	$(PIP) --no-compile -c $(CONSTRAINTS) -e ".[test,ray,docs,video,tensorboard,slurm]"
	touch $(STAMP)

install: $(STAMP)

# The cliff study's main rows (QL gamma 0.6/0.9/1, QL-LP, time-aware QL, MC, MC-LP) x 5 seeds through the seed-batched
# tabular engine: a table of exact greedy success per row, and figures in outputs/demo/. Resumable: delete
# outputs/demo/runs to start over.
demo: $(STAMP)
	$(PY) recipes/study_cliff.py --rows demo --seeds 5 --budgets 1000 --out outputs/demo/runs --figures outputs/demo --readme outputs/demo/README.md

# Everything, on 2 workers that take one test at a time (tests/conftest.py orders the longest first); a subset:
# $(PY) -m pytest -m "not engine and not ray and not slow".
test: lint
	$(PY) -m pytest -q -n 2 --maxschedchunk 1

# The suite on the oldest supported TorchRL (0.14.1) in its own venv, .venv-compat, less the tests that start ViZDoom or
# PyBullet (marker `engine`: the same TorchRL code paths as the cliff tests, behind a slower env).
COMPAT_VENV := .venv-compat
test-compat:
	$(MAKE) --no-print-directory install VENV=$(COMPAT_VENV) TORCHRL=0.14
	PYTHONPYCACHEPREFIX=$(CURDIR)/$(COMPAT_VENV)/pycache $(COMPAT_VENV)/bin/python -m pytest -q -n 2 --maxschedchunk 1 \
		-m "not engine"

# ruff (configured in pyproject.toml): the formatter's check and the linter; `make format` applies both.
lint: $(STAMP)
	$(VENV)/bin/ruff format --check --quiet .
	$(VENV)/bin/ruff check --quiet .

format: $(STAMP)
	$(VENV)/bin/ruff format --quiet .
	$(VENV)/bin/ruff check --fix --quiet .

# Mutation testing of transforms/ and torchrl_lp/objectives/ (config: [tool.mutmut] in pyproject.toml), niced.
mutate: $(STAMP)
	$(PIP) -e ".[dev]"
	test -e torchrl_lp/transforms || ln -s ../transforms torchrl_lp/transforms
	nice -n 10 $(VENV)/bin/mutmut run --max-children 2; $(VENV)/bin/mutmut results

bench: $(STAMP)
	$(PIP) -e ".[bench]"  # Stable-Baselines3 for bench_vs_sb3.py
	for b in benchmarks/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

# The documentation site (MkDocs-Material + mkdocstrings, the docs extra) into site/; --strict: any warning fails the
# build. `make test` builds it too, in a test of its own (tests/test_docs.py), beside the others.
.PHONY: docs
docs: $(STAMP)
	$(PY) -m mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) $(COMPAT_VENV) build dist *.egg-info outputs mutants
