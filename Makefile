# Two commands do all the set-up (see README): `make demo` and `make test`.
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test install lint bench mutation study study-v3 clean

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "need $(PYTHON) on PATH"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# The 2.13 CPU line first: any other torch request resolves to a multi-GB CUDA build.
	$(PY) -m pip install --quiet "torch==2.13.0"
	$(PY) -m pip install --quiet -e ".[dev,ray]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/workbench demo --out demo_out

test: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check workbench cli tests

bench: $(STAMP)
	$(PY) bench/run_all.py $(BENCH_ARGS)

# Mutation testing of the evaluation core against tests/evaluation (docs/testing.md); the last
# line printed is the score. MUTATION_ARGS: e.g. --resume, or mutant name globs.
mutation: $(STAMP)
	OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE $(PY) scripts/mutation.py $(MUTATION_ARGS)

# The benchmark study (docs/results/README.md): campaign v2 at the paper's settings, both
# protocols, the fail-safe study; regenerates docs/results/ and resumes when run again.
# STUDY_ARGS: e.g. --jobs 4, --only report.
study: $(STAMP)
	$(PY) scripts/benchmark_study.py $(STUDY_ARGS)

# The benchmark study v3 (scripts/study_v3.py): campaign v3 driven by an independent DAVE-2 and by
# the DE5 monitor, three training seeds per method; into out/v3 and docs/results/v3, resumable.
# `make study` moves to it once its results are in docs/results (see the script's docstring).
study-v3: $(STAMP)
	$(PY) scripts/study_v3.py $(STUDY_ARGS)

clean:
	rm -rf $(VENV) demo_out mutants
