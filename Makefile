# symctl: `make demo` and `make test` work on a fresh clone (they install into .venv).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
SYMCTL := $(VENV)/bin/symctl
STAMP  := $(VENV)/.installed
WARM   := $(VENV)/.kernels-compiled
WARM_BLOCKS := $(VENV)/.kernels-compiled-blocks
BYTECODE := $(VENV)/.bytecode
AOT    := $(VENV)/.kernels-aot
SOURCES := $(shell find symctl -name '*.py')
# the modules that hold numba kernels: numba's cache of each is keyed on its source
KERNELS := $(wildcard symctl/kernels/*.py) symctl/rowsets.py
# the test suite on every core (at most 4 workers; each test module on one
# worker, so that its module fixtures are built once), the 10 slowest tests at the end
# the tests of the ahead-of-time kernels fail (not skip) when a C compiler is
# there but the kernels were not built
REQUIRE_AOT := $(shell command -v cc >/dev/null 2>&1 && echo 1 || echo 0)
PYTEST := $(PY) -m pytest -q -n auto --maxprocesses 4 --dist loadscope --durations=10

.PHONY: install demo test test-fast bench lint clean fig3 fig4 fig5 fig7 fig8 uav-controllers

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test,figures,distributed]'
	touch $(STAMP)

## compile every numba kernel into numba's cache once, at installation, so
## that no command compiles on its first run (one progress line per group);
## the block kernels of the distributed extra (`--workers`, about 25 s) in a
## step of their own, which `make demo` leaves out
## byte-compile symctl's modules, as a regular (non-editable) pip install
## does: the editable install compiles them on import only where Python may
## write bytecode (not under PYTHONDONTWRITEBYTECODE=1), else every command
## would compile them again (0.05-0.1 s of each process)
$(BYTECODE): $(STAMP) $(SOURCES)
	$(PY) -m compileall -q symctl
	touch $(BYTECODE)

$(WARM): $(STAMP) $(KERNELS)
	@echo "symctl: compiling the numba kernels into their cache (once; about 30-60 s)" >&2
	$(PY) -m symctl.warmup --skip blocks
	touch $(WARM)

$(WARM_BLOCKS): $(WARM)
	@echo "symctl: compiling the block kernels of --workers/--blocks (once; about 25 s)" >&2
	$(PY) -m symctl.warmup blocks
	touch $(WARM_BLOCKS)

## compile the entry points of synthesis, insertion, verify and the block solves
## ahead of time (numba's pycc, about 50 s; needs a C compiler, else it says why
## and numba's kernels run): a command, and a Dask worker, then neither imports
## numba nor loads its cache (symctl/kernels/compiled.py); rebuilt when a
## kernel source changes
$(AOT): $(WARM_BLOCKS) $(KERNELS)
	@echo "symctl: compiling the kernels of synthesis, insertion, verify and the block solves ahead of time (once; about 50 s)" >&2
	$(PY) -m symctl.kernels.aot_build
	touch $(AOT)

install: $(BYTECODE) $(WARM) $(WARM_BLOCKS) $(AOT)

## demo: synthesize the small embedded example, then inspect it
demo: $(BYTECODE) $(WARM)
	$(SYMCTL) synthesize specs/tiny/demo.yaml -o artifacts/demo.h5
	$(SYMCTL) info artifacts/demo.h5

## test: the whole test suite (property tests, soundness sampling, CLI smoke runs)
test: $(BYTECODE) $(WARM) $(WARM_BLOCKS) $(AOT)
	SYMCTL_REQUIRE_AOT=$(REQUIRE_AOT) $(PYTEST)

test-fast: $(BYTECODE) $(WARM) $(WARM_BLOCKS) $(AOT)
	SYMCTL_REQUIRE_AOT=$(REQUIRE_AOT) $(PYTEST) -m "not slow"

## bench: problem size, time per phase and peak memory of the benchmarks
bench: $(BYTECODE) $(WARM) $(WARM_BLOCKS) $(AOT)
	$(PY) bench/run.py

## lint: pyflakes-level checks with ruff (installed into .venv on first use)
lint: $(STAMP)
	$(PY) -m ruff --version >/dev/null 2>&1 || $(PY) -m pip install --quiet ruff
	$(PY) -m ruff check symctl tests bench scripts

## figures of the paper (PNG files in artifacts/)
fig3: $(WARM)
	$(PY) scripts/fig3.py -o artifacts/fig3.png

## the full 4-D vehicle controller of Section IV (under a minute)
artifacts/vehicle.h5: specs/vehicle.yaml $(WARM)
	$(SYMCTL) synthesize specs/vehicle.yaml -o $@

fig4: artifacts/vehicle.h5
	$(PY) scripts/vehicle_figs.py 4 --controller artifacts/vehicle.h5 -o artifacts/fig4.png

fig5: artifacts/vehicle.h5
	$(PY) scripts/vehicle_figs.py 5 --controller artifacts/vehicle.h5 -o artifacts/fig5.png

## the five UAV controllers of Section V (one per target; about 10 s)
UAV_TARGETS := a1 a2 a3 a4 base base1 base2
UAV_H5 := $(UAV_TARGETS:%=artifacts/uav-%.h5)
artifacts/uav-%.h5: specs/uav/%.yaml $(WARM)
	$(SYMCTL) synthesize $< -o $@ -q

uav-controllers: $(UAV_H5)

## the two-UAV scenario of Section V and its figures
artifacts/mission/summary.json: specs/mission/firefighting.yaml $(UAV_H5)
	$(SYMCTL) mission-run specs/mission/firefighting.yaml -o artifacts/mission -q

fig7: artifacts/mission/summary.json
	$(PY) scripts/mission_figs.py 7 --run artifacts/mission -o artifacts/fig7.png

fig8: artifacts/mission/summary.json
	$(PY) scripts/mission_figs.py 8 --run artifacts/mission -o artifacts/fig8.png

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache artifacts/*.h5 artifacts/*.png symctl/kernels/_aot*.so symctl/kernels/_aot.json
