# MonoIndoor Lab. Every target sets up .venv by itself on a fresh machine.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
NBVAL  := --nbval --nbval-current-env --nbval-sanitize-with notebooks/sanitize.cfg

.PHONY: setup demo test test-all nbval test-newcomer unit unit-fast lab browser bench gpu-check notebooks student site badges lock clean

## the versions the tests passed with (make lock writes it); CONSTRAINTS= installs the newest that pyproject allows
CONSTRAINTS ?= constraints.txt
PIN = $(if $(CONSTRAINTS),-c $(CONSTRAINTS),)

$(STAMP): pyproject.toml $(wildcard $(CONSTRAINTS))
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q $(PIN) -e ".[dev]"
	$(PY) -m ipykernel install --sys-prefix --name python3 >/dev/null
	@touch $(STAMP)

setup: $(STAMP)

## the main job: train the full model (tiny width) on the synthetic world, evaluate, write runs/demo/
demo: $(STAMP)
	$(PY) -m mi_lib.experiments.demo

## every test, the course executed once (issue 33): the unit tests (the real-browser test opens every notebook and
## moves one widget each; the student edition is built and checked without running it), then the notebooks under
## nbval as a user's clone sees them (the newcomer check: the one full execution of the course).
## JOBS pytest-xdist workers (2: this machine's cores; JOBS=0 runs in one process). One torch/OpenMP thread per
## process: the tests and notebooks set it themselves, OMP_NUM_THREADS=1 covers the CLIs the tests start.
## --dist worksteal: an idle worker takes queued tests from a busy one, so both finish together; --durations=10
## prints the ten slowest. Tests marked course_rerun (the course run again) are make test-all's.
JOBS ?= 2
XDIST = $(if $(filter 0,$(JOBS)),,-n $(JOBS))
test: $(STAMP) browser
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -p no:cacheprovider $(XDIST) --dist worksteal --durations=10 \
	  -m "not course_rerun" tests
	$(MAKE) --no-print-directory test-newcomer

## make test, then the course run again (what .ci/run runs): every notebook Run-All in Chromium with every widget
## moved, the student edition executed top to bottom unanswered (no error allowed), and the wrong edition (each
## solution replaced by its mi_lib.wrong answer) up to its last graded cell: every auto-graded check must fail
test-all: test
	OMP_NUM_THREADS=1 $(PY) -m pytest -q -p no:cacheprovider $(XDIST) --dist worksteal --durations=10 \
	  -m course_rerun tests

## the notebooks under nbval in place (the repository's copy, the shared folder visible): what `make notebooks` wrote
nbval: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider $(NBVAL) notebooks

## the newcomer check: the stored notebooks re-run from a copy outside the repository with the shared folder hidden
## (MI_LIB_SHARED=none), so nothing beside the repository can reach a stored output (issue: a student's clone).
## It is `make test`'s nbval run: the stored outputs must come out the same without anything beside the clone.
## --dist loadscope: each notebook's cells stay in order on one worker.
test-newcomer: $(STAMP)
	@d=$$(mktemp -d) && trap 'rm -rf "$$d"' EXIT && mkdir -p "$$d/clone" && cp -r notebooks "$$d/clone/" && \
	  echo "newcomer check: notebooks from $$d/clone (nothing beside it), MI_LIB_SHARED=none" && \
	  MI_LIB_SHARED=none OMP_NUM_THREADS=1 $(abspath $(PY)) -m pytest -q -p no:cacheprovider $(XDIST) --dist loadscope \
	    --durations=5 --rootdir "$$d/clone" --nbval --nbval-current-env --nbval-sanitize-with "$$d/clone/notebooks/sanitize.cfg" \
	    "$$d/clone/notebooks"

unit: $(STAMP)
	$(PY) -m pytest -q $(XDIST) --dist worksteal tests

## the quick tier: every unit test not marked slow (tests/conftest.py lists the slow ones); make test runs all
unit-fast: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider $(XDIST) --dist worksteal -m "not slow and not course_rerun" tests

## JupyterLab on the course notebooks; --allow-root: it runs in a root container too (a no-op for other users).
## Extra options: make lab LAB_ARGS="--no-browser --port 8890"
lab: $(STAMP)
	$(VENV)/bin/jupyter lab --ServerApp.root_dir=notebooks --allow-root $(LAB_ARGS)

## what tests/test_browser.py needs: playwright in the venv (pip) and Debian's chromium (apt-get, as root only);
## where they cannot be installed it says so in one line and exits 0 (the browser test then skips)
browser: $(STAMP)
	@$(PY) -c "import playwright" 2>/dev/null || $(PY) -m pip install -q $(PIN) playwright >/dev/null 2>&1 || true
	@command -v chromium >/dev/null || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null && \
	  apt-get update -qq >/dev/null 2>&1 && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null 2>&1; } || true
	@miss=""; $(PY) -c "import playwright" 2>/dev/null || miss="playwright (pip install playwright)"; \
	  command -v chromium >/dev/null || miss="$${miss:+$$miss and }Debian's chromium (apt-get install chromium, as root)"; \
	  if [ -n "$$miss" ]; then echo "browser test will be skipped: could not install $$miss"; \
	  else echo "browser test ready: playwright and $$(command -v chromium)"; fi

bench: $(STAMP)
	$(PY) -m mi_lib.experiments.bench

## the GPU check: the faithful full step (256x320 batch 12) with and without AMP, a short synthetic training run
## with a resume, one evaluation; one table with the card's name. Without CUDA: one line, exit 3 (nothing checked)
gpu-check: $(STAMP)
	$(PY) -m mi_lib.experiments.gpu_check $(GPU_CHECK_ARGS)

## re-execute every notebook in place from a clean kernel (outputs are stored in git), then store them light: no
## widget state, PNGs re-encoded smaller within what a reader sees (mi_lib.lessons.course lighten; prints the sizes)
notebooks: $(STAMP)
	cd notebooks && for nb in [0-9]*.ipynb; do \
	  ../$(PY) -m nbconvert --to notebook --execute --inplace --ExecutePreprocessor.timeout=600 "$$nb" || exit 1; done
	$(PY) -m mi_lib.lessons.course lighten notebooks

## the student edition: every notebook with its solutions and hidden tests removed, outputs cleared (runs/ is not in
## git); grade a returned one: $(PY) -m mi_lib.lessons.course grade STUDENT.ipynb --source notebooks
student: $(STAMP)
	$(PY) -m mi_lib.lessons.course student --src notebooks --out runs/student

## the course site: README, docs/teaching.md and a page per notebook (the student edition with the lesson's stored
## outputs, no solution) rendered by Sphinx + myst-nb into runs/site/ (nothing executed); open runs/site/index.html
site: $(STAMP)
	$(PY) -m mi_lib.lessons.site --out runs/site

## the Binder/Colab badges and the install cell atop every notebook (idempotent; the URL: pyproject [project.urls])
badges: $(STAMP)
	$(PY) -m mi_lib.lessons.course badges notebooks

## write constraints.txt: every package of .venv at its installed version (run after make test-all passed)
lock: $(STAMP)
	@{ echo "# The versions make test-all passed with; written by make lock ($$(date -u +%Y-%m-%d), $$($(PY) -V))."; \
	  echo "# make setup installs with -c constraints.txt; make setup CONSTRAINTS= takes the newest pyproject allows."; \
	  $(PY) -m pip freeze --exclude-editable | grep -v "^-e "; } > constraints.txt.tmp && mv constraints.txt.tmp constraints.txt
	@echo "constraints.txt: $$(grep -vc '^#' constraints.txt) packages pinned"

clean:
	rm -rf runs .pytest_cache
