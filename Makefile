# FaceLib build. `make` builds everything, `make test` runs every test, `make demo` runs the
# main job on the built-in default face. Each target installs what it needs first.
SHELL := /bin/bash
PY      := .venv/bin/python
BAKE    := .venv/bin/facelib-bake
BUILD   := build
PREFIX  ?= /usr/local
export MESA_SHADER_CACHE_DISABLE := true

.PHONY: all deps venv test test-builds test-steps test-python demo install clean
all: venv runtime

deps:
	@./scripts/install-deps.sh

# The venv is rebuilt when pyproject.toml changes.
venv: .venv/.stamp
.venv/.stamp: pyproject.toml | deps
	@test -x $(PY) || python3 -m venv .venv
	@$(PY) -m pip install -q --upgrade pip >/dev/null
	@$(PY) -m pip install -q -e '.[test]'
	@touch $@

# C runtime: targets runtime, test-runtime, install-runtime live in runtime/runtime.mk.
include runtime/runtime.mk

# The ICT-FaceKit and Lee Perry-Smith packages the runtime tests bake (runtime.mk) are the ones
# the Python tests' fixtures take (same commands): each face is baked once per `make test`.
# One pytest worker per core (pytest-xdist), each test file on one worker (module fixtures once),
# the files in conftest.HEAVY_FIRST's order.
PYTEST_JOBS ?= auto
PY_ICT := $(filter $(RT_DATA)/ict.facepkg/package.json,$(RT_REAL_DATA))
PY_LPS := $(filter $(RT_DATA)/lps.facepkg/package.json,$(RT_REAL_DATA))
# (runtime: test_talking_head renders with build/bin/facelib-render, test_names and
# test_track_contract load build/lib/libfacelib.so.)
test-python: deps venv runtime $(PY_ICT) $(PY_LPS)
	$(if $(PY_ICT),FACELIB_TEST_ICT_PKG=$(CURDIR)/$(RT_DATA)/ict.facepkg) \
	$(if $(PY_LPS),FACELIB_TEST_LPS_PKG=$(CURDIR)/$(RT_DATA)/lps.facepkg) \
    $(PY) -m pytest -q -p no:cacheprovider -n $(PYTEST_JOBS) --dist loadfile --no-loadscope-reorder tests/authoring

# `make test` runs TEST_JOBS steps at a time (one per core), in two rounds: first the venv
# install beside every C build (library, tests, sanitizer and fuzz builds), then the bakes,
# pytest and the C tests side by side. (One round would start the bakes pytest waits for only
# after the C builds queued before them.) Each step's output is printed whole when it ends.
TEST_JOBS ?= $(shell nproc 2>/dev/null || echo 1)
test: deps
	@$(MAKE) --no-print-directory -j$(TEST_JOBS) --output-sync=target test-builds
	@$(MAKE) --no-print-directory -j$(TEST_JOBS) --output-sync=target test-steps
test-builds: venv runtime $(RT_TESTS) $(RT_SAN_TESTS) $(RT_GL_SAN_TESTS) $(RT_FUZZ) \
             $(RT_BUILD)/tests/manifest_check $(RT_BUILD)/tests/expressions_check
test-steps: test-python test-runtime

demo: deps all
	./scripts/demo.sh

install: install-runtime

clean:
	rm -rf $(BUILD)
