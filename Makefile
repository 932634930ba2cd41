# The README's commands. Each target creates .venv and installs the project (in place) when missing.
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
SOURCES := pyproject.toml CMakeLists.txt $(wildcard tracer/src/*.cpp tracer/src/*.h)

# Mitsuba's llvm variant needs LLVM >= 16; reference/variant.py also searches for it on its own.
export DRJIT_LIBLLVM_PATH ?= $(firstword $(wildcard /usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 /usr/lib/x86_64-linux-gnu/libLLVM-1[6-9].so /usr/lib/llvm-1[6-9]/lib/libLLVM.so))

.PHONY: build report report-tracer test test-fast bench stability references clean

# A fresh venv, or a changed pyproject.toml: the full install (build isolation, every dependency). Only C++ or
# CMake sources changed: rebuild in place without isolation (the venv has scikit-build-core and nanobind
# from the dev extra), a few seconds instead of most of a minute.
$(STAMP): $(SOURCES)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	if [ -f $(STAMP) ] && [ -z "$(filter pyproject.toml,$?)" ] && $(PY) -c "import scikit_build_core, nanobind" 2>/dev/null; then \
		$(PY) -m pip install -q --no-build-isolation --no-deps -e . ; \
	else \
		$(PY) -m pip install -q --upgrade pip && $(PY) -m pip install -q -e '.[dev]' ; \
	fi
	touch $(STAMP)

## Rebuild the C++ core after an edit (incremental; what every target does first)
build: $(STAMP)

## Main job: render every canonical scene, check it against its reference, write out/report/index.html
report: $(STAMP)
	$(PY) -m reports

## The main job for another tracer: make report-tracer TRACER_CMD="prog {scene_json} {out} --spp {spp}" PATTERN=centers
TRACER_LABEL ?= external
report-tracer: $(STAMP)
	$(PY) -m reports --tracer-cmd '$(TRACER_CMD)' $(if $(PATTERN),--pattern $(PATTERN)) --label $(TRACER_LABEL) \
		--out out/report-$(TRACER_LABEL) --junit-xml out/report-$(TRACER_LABEL)/junit.xml

## Unit tests and the gate over every canonical scene (what CI runs)
test: $(STAMP)
	$(PY) -m pytest

## The same without the slow exhaustive checks
test-fast: $(STAMP)
	$(PY) -m pytest -m 'not slow'

## Speed against accuracy, tracer and Mitsuba side by side (writes out/bench/)
bench: $(STAMP)
	$(PY) -m reports.bench

## Stress scenes and sweeps where methods break down (writes out/stability/)
stability: $(STAMP)
	$(PY) -m reports.stability

## Regenerate missing or stale stored references
references: $(STAMP)
	$(PY) -m reference update

clean:
	rm -rf build out .pytest_cache tracer/_core*.so
