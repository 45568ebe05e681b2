# symctl: `make demo` and `make test` work on a fresh clone (they install into .venv).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
SYMCTL := $(VENV)/bin/symctl
STAMP  := $(VENV)/.installed

.PHONY: install demo test test-fast bench lint clean fig3 fig4 fig5 fig7 fig8

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,figures]'
	touch $(STAMP)

install: $(STAMP)

## demo: synthesize the small embedded example, then inspect it
demo: $(STAMP)
	$(SYMCTL) synthesize specs/tiny/demo.yaml -o artifacts/demo.h5
	$(SYMCTL) info artifacts/demo.h5

## test: the whole test suite (property tests, soundness sampling, CLI smoke runs)
test: $(STAMP)
	$(PY) -m pytest -q

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

## bench: problem size, time per phase and peak memory of the benchmarks
bench: $(STAMP)
	$(PY) bench/run.py

lint: $(STAMP)
	$(PY) -m compileall -q symctl tests bench
	$(PY) -m pyflakes symctl tests bench 2>/dev/null || true

## figures of the paper (PNG files in artifacts/)
fig3: $(STAMP)
	$(PY) scripts/fig3.py -o artifacts/fig3.png

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache artifacts/*.h5 artifacts/*.png
