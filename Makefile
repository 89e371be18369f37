# MonoIndoor Lab. Every target sets up .venv by itself on a fresh machine.
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
NBVAL  := --nbval --nbval-current-env --nbval-sanitize-with notebooks/sanitize.cfg

.PHONY: setup demo test test-newcomer unit lab bench notebooks student clean

$(STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q -e ".[dev]"
	$(PY) -m ipykernel install --sys-prefix --name python3 >/dev/null
	@touch $(STAMP)

setup: $(STAMP)

## the main job: train the full model (tiny width) on the synthetic world, evaluate, write runs/demo/
demo: $(STAMP)
	$(PY) -m mi_lib.demo

## every test: unit tests and the notebooks (nbval), then the notebooks as a user's clone sees them
test: $(STAMP)
	$(PY) -m pytest -q -p no:cacheprovider tests $(NBVAL) notebooks
	$(MAKE) --no-print-directory test-newcomer

## the newcomer check: the stored notebooks re-run from a copy outside the repository with the shared folder hidden
## (MI_LIB_SHARED=none), so nothing beside the repository can reach a stored output (issue: a student's clone)
test-newcomer: $(STAMP)
	@d=$$(mktemp -d) && trap 'rm -rf "$$d"' EXIT && mkdir -p "$$d/clone" && cp -r notebooks "$$d/clone/" && \
	  echo "newcomer check: notebooks from $$d/clone (nothing beside it), MI_LIB_SHARED=none" && \
	  MI_LIB_SHARED=none $(abspath $(PY)) -m pytest -q -p no:cacheprovider --rootdir "$$d/clone" \
	    --nbval --nbval-current-env --nbval-sanitize-with "$$d/clone/notebooks/sanitize.cfg" "$$d/clone/notebooks"

unit: $(STAMP)
	$(PY) -m pytest -q tests

lab: $(STAMP)
	$(VENV)/bin/jupyter lab notebooks

bench: $(STAMP)
	$(PY) -m mi_lib.bench

## re-execute every notebook in place from a clean kernel (outputs are stored in git)
notebooks: $(STAMP)
	cd notebooks && for nb in [0-9]*.ipynb; do \
	  ../$(PY) -m nbconvert --to notebook --execute --inplace --ExecutePreprocessor.timeout=600 "$$nb" || exit 1; done

## the student edition: every notebook with its exercise solutions removed and outputs cleared (runs/ is not in git)
student: $(STAMP)
	$(PY) -m mi_lib.course student --src notebooks --out runs/student

clean:
	rm -rf runs .pytest_cache
