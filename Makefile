# The README's commands. Each target creates .venv and installs the project (in place) when missing.
PYTHON ?= python3.11
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# pyproject.toml's [build-system] requires (read by the venv's Python), plus CMake and Ninja where the machine has none
BUILD_REQUIRES = $$($(PY) -c 'import tomllib; print(" ".join(tomllib.load(open("pyproject.toml", "rb"))["build-system"]["requires"]))') \
	$(if $(shell command -v cmake),,cmake) $(if $(shell command -v ninja),,ninja)
# pytest-xdist workers: one per core, at most 8 (each holds Mitsuba, a few hundred MB)
JOBS ?= $(shell n=$$(nproc 2>/dev/null || echo 2); [ $$n -gt 8 ] && n=8; echo $$n)
SOURCES := pyproject.toml CMakeLists.txt $(wildcard tracer/src/*.cpp tracer/src/*.h)

# Mitsuba's llvm variant needs LLVM >= 16; reference/variant.py also searches for it on its own.
export DRJIT_LIBLLVM_PATH ?= $(firstword $(wildcard /usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 /usr/lib/x86_64-linux-gnu/libLLVM-1[6-9].so /usr/lib/llvm-1[6-9]/lib/libLLVM.so))

.PHONY: build report report-tracer test test-fast test-all bench stability references clean

# A fresh venv, or a changed pyproject.toml: the full install, every dependency. The build requirements go
# into the venv first and the core is built without isolation, so that every later build (a C++ edit, the
# wheel test's `pip wheel`) finds the same configured CMake folder (build/{wheel_tag}) and is incremental:
# a few seconds instead of most of a minute.
$(STAMP): $(SOURCES)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	if [ -f $(STAMP) ] && [ -z "$(filter pyproject.toml,$?)" ] && $(PY) -c "import scikit_build_core, nanobind" 2>/dev/null; then \
		$(PY) -m pip install -q --no-build-isolation --no-deps -e . ; \
	else \
		$(PY) -m pip install -q --upgrade pip $(BUILD_REQUIRES) && \
		$(PY) -m pip install -q --no-build-isolation -e '.[dev]' ; \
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

## The tests, a worker per core (what CI runs): unit tests, and every documented command run as a user runs it
test: $(STAMP)
	$(PY) -m pytest -n $(JOBS) --dist worksteal $(PYTEST_ARGS)

## The unit tests alone, without the whole-program runs
test-fast: $(STAMP)
	$(PY) -m pytest -n $(JOBS) --dist worksteal -m 'not slow and not exhaustive' $(PYTEST_ARGS)

## The tests and the full tables: every planted fault, every legitimate choice in both modes
test-all: $(STAMP)
	$(PY) -m pytest -n $(JOBS) --dist worksteal -m '' $(PYTEST_ARGS)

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
