# Runtime build (libfacelib, programs, C tests). Included by the top-level Makefile.
#   make runtime          build/lib/libfacelib.{a,so}, build/bin/* (one per runtime/tools/NAME.c),
#                         and a check that facelib.h compiles as C++
#   make test-runtime     every C test in tests/runtime/ (test_*.c), plus an ASan+UBSan (clang)
#                         build of the loader tests; fails on any failure
#   make install-runtime  PREFIX=…: include/facelib.h, lib/libfacelib.{a,so}, lib/pkgconfig/facelib.pc
#                         + a libFuzzer smoke (glb, manifest, EXR), the manifest rules against the
#                         JSON Schema (tests/runtime/schema_diff.py) and an installed-copy check
# Test packages (build/test-data/): synth/ from tests/runtime/make_test_package.py; demo.facepkg,
# ict.facepkg and lps.facepkg from facelib-bake (ICT-FaceKit / Lee Perry-Smith skipped with a
# message when ../shared/data lacks them, required when CI=1).
.PHONY: runtime test-runtime install-runtime runtime-cxx-check runtime-test-data runtime-fuzz-smoke

RT_BUILD    := $(BUILD)
RT_CC       ?= $(CC)
RT_CXX      ?= $(CXX)
RT_SAN_CC   ?= clang
RT_PKGS     := osmesa egl glfw3 libcjson
RT_WARN     := -std=c11 -Wall -Wextra -Werror
# The pkg-config flags are read lazily (`=`, not `:=`): only when a recipe runs, which is after
# the `deps` prerequisite has installed the packages, never while the Makefile is parsed (a
# fresh machine would otherwise build its first run with empty flags).
RT_CPPFLAGS  = -Iruntime/include -Iruntime/src -I/usr/include/OpenEXR $(shell pkg-config --cflags $(RT_PKGS))
RT_CFLAGS   := $(RT_WARN) -O2 -g -fPIC -fvisibility=default -MMD -MP
RT_LIBS      = $(shell pkg-config --libs $(RT_PKGS)) -lOpenEXRCore-3_1 -lstb -lm
# Every build product depends on the flags it was built with: $(RT_FLAGS) is rewritten (and so
# everything below rebuilt) only when the compilers or the flags change.
RT_FLAGS    := $(RT_BUILD)/flags.txt
RT_SAN      := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer

RT_SRC      := $(sort $(wildcard runtime/src/*.c))
RT_SHADERS  := $(sort $(wildcard shaders/*.vert shaders/*.frag shaders/*.glsl))
RT_GEN      := $(RT_BUILD)/gen/fl_shaders.c
RT_OBJ      := $(patsubst runtime/src/%.c,$(RT_BUILD)/obj/%.o,$(RT_SRC)) \
               $(if $(RT_SHADERS),$(RT_BUILD)/obj/fl_shaders.o)
RT_LIB_A    := $(RT_BUILD)/lib/libfacelib.a
RT_LIB_SO   := $(RT_BUILD)/lib/libfacelib.so
RT_TOOLS    := $(patsubst runtime/tools/%.c,$(RT_BUILD)/bin/%,$(wildcard runtime/tools/*.c))
RT_TESTS    := $(patsubst tests/runtime/%.c,$(RT_BUILD)/tests/%,$(wildcard tests/runtime/test_*.c))
# The loader tests touch only loading code, so they also build with the sanitizers on just it.
RT_LOADER_SRC   := $(addprefix runtime/src/,fl_error.c fl_package.c fl_manifest.c fl_glb.c fl_exr.c fl_image.c fl_part_load.c)
RT_LOADER_TESTS := test_loader test_corrupt
RT_SAN_TESTS    := $(addprefix $(RT_BUILD)/asan/,$(RT_LOADER_TESTS))
# The GL tests with the sanitizers on the whole library (Mesa's own leak suppressed, see the file).
RT_GL_SAN_TESTS := $(addprefix $(RT_BUILD)/asan-gl/,test_stages test_face)
RT_GL_SAN_ENV   := LSAN_OPTIONS=suppressions=$(CURDIR)/tests/runtime/lsan-mesa.supp \
                   $(if $(wildcard /usr/lib/*/dri/swrast_dri.so),LD_PRELOAD=$(firstword $(wildcard /usr/lib/*/dri/swrast_dri.so)))
RT_DATA     := $(RT_BUILD)/test-data
RT_ICT      := ../shared/data/ict-facekit

runtime: $(RT_LIB_A) $(RT_LIB_SO) $(RT_TOOLS) runtime-cxx-check

.PHONY: rt-flags-force
$(RT_FLAGS): rt-flags-force | deps
	@mkdir -p $(@D)
	@printf '%s\n' "CC=$(RT_CC) $$($(RT_CC) -dumpfullversion 2>/dev/null)" "CXX=$(RT_CXX)" "SAN_CC=$(RT_SAN_CC)" \
	    "CPPFLAGS=$(RT_CPPFLAGS)" "CFLAGS=$(RT_CFLAGS)" "LIBS=$(RT_LIBS)" > $@.tmp
	@if cmp -s $@.tmp $@; then rm -f $@.tmp; else mv $@.tmp $@; echo "build flags changed: rebuilding (see $@)"; fi

$(RT_BUILD)/obj/%.o: runtime/src/%.c $(RT_FLAGS)
	@mkdir -p $(@D)
	$(RT_CC) $(RT_CPPFLAGS) $(RT_CFLAGS) -c $< -o $@

# GLSL sources become C strings (fl_shader_source) so the library needs no shader folder.
$(RT_GEN): $(RT_SHADERS) runtime/src/embed_shaders.sh $(RT_FLAGS)
	@mkdir -p $(@D)
	sh runtime/src/embed_shaders.sh $@ $(RT_SHADERS)
$(RT_BUILD)/obj/fl_shaders.o: $(RT_GEN) $(RT_FLAGS)
	@mkdir -p $(@D)
	$(RT_CC) $(RT_CPPFLAGS) $(RT_CFLAGS) -c $< -o $@

$(RT_LIB_A): $(RT_OBJ)
	@mkdir -p $(@D)
	rm -f $@ && ar rcs $@ $(RT_OBJ)
$(RT_LIB_SO): $(RT_OBJ) $(RT_FLAGS)
	@mkdir -p $(@D)
	$(RT_CC) -shared -Wl,-soname,libfacelib.so -Wl,--no-undefined -o $@ $(RT_OBJ) $(RT_LIBS)

$(RT_BUILD)/bin/%: runtime/tools/%.c $(wildcard runtime/tools/*.h) $(RT_LIB_A) $(RT_FLAGS)
	@mkdir -p $(@D)
	$(RT_CC) $(RT_CPPFLAGS) $(RT_WARN) -O2 -g $< -o $@ $(RT_LIB_A) $(RT_LIBS)

runtime-cxx-check: runtime/include/facelib.h
	@mkdir -p $(RT_BUILD)/obj
	printf '#include "facelib.h"\nint main() { return fl_status_name(FL_OK) ? 0 : 1; }\n' > $(RT_BUILD)/obj/cxx_check.cpp
	$(RT_CXX) -std=c++11 -Wall -Wextra -Werror -pedantic -Iruntime/include -fsyntax-only $(RT_BUILD)/obj/cxx_check.cpp

# ---- tests ----------------------------------------------------------------------------------
$(RT_BUILD)/tests/%: tests/runtime/%.c tests/runtime/fl_test.h $(RT_LIB_A) $(RT_FLAGS)
	@mkdir -p $(@D)
	$(RT_CC) $(RT_CPPFLAGS) $(RT_WARN) -O1 -g $< -o $@ $(RT_LIB_A) $(RT_LIBS)

# The whole library built once with the sanitizers (objects in asan-obj/, their headers tracked
# by -MMD like the library's), linked into each asan-gl test.
RT_SAN_OBJ := $(patsubst runtime/src/%.c,$(RT_BUILD)/asan-obj/%.o,$(RT_SRC)) $(RT_BUILD)/asan-obj/fl_shaders.o
# Named only as a pattern rule's prerequisites, make would take them for intermediate files and
# delete them when it ends: `make test`'s second round would then compile them all again.
.SECONDARY: $(RT_SAN_OBJ)
$(RT_BUILD)/asan-obj/%.o: runtime/src/%.c $(RT_FLAGS)
	@mkdir -p $(@D)
	$(RT_SAN_CC) $(RT_CPPFLAGS) $(RT_WARN) -O1 -g $(RT_SAN) -MMD -MP -c $< -o $@
$(RT_BUILD)/asan-obj/fl_shaders.o: $(RT_GEN) $(RT_FLAGS)
	@mkdir -p $(@D)
	$(RT_SAN_CC) $(RT_CPPFLAGS) $(RT_WARN) -O1 -g $(RT_SAN) -c $< -o $@
$(RT_BUILD)/asan-gl/%: tests/runtime/%.c tests/runtime/fl_test.h $(RT_SAN_OBJ) runtime/src/fl_internal.h \
                       runtime/src/fl_gl.h runtime/include/facelib.h $(RT_FLAGS)
	@mkdir -p $(@D)
	$(RT_SAN_CC) $(RT_CPPFLAGS) $(RT_WARN) -O1 -g $(RT_SAN) $< $(RT_SAN_OBJ) -o $@ $(RT_LIBS)

$(RT_BUILD)/asan/%: tests/runtime/%.c tests/runtime/fl_test.h $(RT_LOADER_SRC) runtime/src/fl_internal.h runtime/include/facelib.h $(RT_FLAGS)
	@mkdir -p $(@D)
	$(RT_SAN_CC) $(RT_CPPFLAGS) $(RT_WARN) -O1 -g $(RT_SAN) $< $(RT_LOADER_SRC) -o $@ \
	    $(shell pkg-config --libs libcjson) -lOpenEXRCore-3_1 -lstb -lm

$(RT_DATA)/synth/.stamp: tests/runtime/make_test_package.py | venv
	rm -rf $(RT_DATA)/synth
	$(PY) tests/runtime/make_test_package.py $(RT_DATA)/synth
	@touch $@

# Real packages from the baker; each is rebuilt when missing or when the baker's code or schemas
# changed since (a checkout that pulled a new baker must not test the runtime on an old package).
RT_BAKER_SRC := $(shell find authoring/facelib_bake -name '*.py' -o -name '*.json' 2>/dev/null)
# demo.facepkg has 3 LODs (fl_face_set_lod is tested on it).
# Until the baker has the commands, outside CI the rule says so and the tests skip the package.
RT_HAVE_BAKE = for c in $(1); do $(BAKE) $$c --help >/dev/null 2>&1 || { \
    echo "note: 'facelib-bake $$c' is not available; runtime tests skip $(2)"; test -z "$(CI)" && exit 0; exit 1; }; done
# Exit 1 (findings, e.g. a bake error above its bound) still writes the package: the loader
# tests take it; the findings go to NAME-bake.log. Exit 2 (unusable input) fails the build.
RT_BAKE = $(BAKE) bake $(1) -q --out $(RT_DATA)/$(2).facepkg > $(RT_DATA)/$(2)-bake.log 2>&1 || { rc=$$?; \
    tail -3 $(RT_DATA)/$(2)-bake.log; test $$rc -eq 1 && test -f $(RT_DATA)/$(2).facepkg/package.json && \
    echo "note: facelib-bake reported findings for $(2).facepkg (exit 1), see $(RT_DATA)/$(2)-bake.log"; }
$(RT_DATA)/demo.facepkg/package.json: $(RT_BAKER_SRC) | venv
	@mkdir -p $(RT_DATA)
	@$(call RT_HAVE_BAKE,demo-face bake,demo.facepkg); set -ex; \
	rm -rf $(RT_DATA)/demo-src $(RT_DATA)/demo.facepkg; \
	$(BAKE) demo-face --out $(RT_DATA)/demo-src; \
	$(call RT_BAKE,$(RT_DATA)/demo-src/neutral.obj -b $(RT_DATA)/demo-src/targets --lods 3,demo)
$(RT_DATA)/ict.facepkg/package.json: $(RT_BAKER_SRC) | venv
	@mkdir -p $(RT_DATA)
	@$(call RT_HAVE_BAKE,bake,ict.facepkg); set -ex; \
	rm -rf $(RT_DATA)/ict.facepkg; \
	$(call RT_BAKE,$(RT_ICT)/generic_neutral_mesh.obj -b $(RT_ICT),ict)

# Lee Perry-Smith: a glb with no blend shapes; the muscles (placed from the landmark file in
# tests/data) are what the baker bakes. Its UVs ignore the glTF convention (SOURCE.md). The
# glb embeds no images: its colour and normal maps are the jpgs beside it.
RT_LPS      := ../shared/data/lee-perry-smith
$(RT_DATA)/lps.facepkg/package.json: $(RT_BAKER_SRC) | venv
	@mkdir -p $(RT_DATA)
	@$(call RT_HAVE_BAKE,muscles bake,lps.facepkg); set -ex; \
	rm -rf $(RT_DATA)/lps.facepkg; \
	$(BAKE) muscles $(RT_LPS)/LeePerrySmith.glb --landmarks tests/data/lee-perry-smith.landmarks.json \
	    --uv-convention obj --out $(RT_DATA)/lps-muscles.json > $(RT_DATA)/lps-muscles.log 2>&1; \
	$(call RT_BAKE,$(RT_LPS)/LeePerrySmith.glb --uv-convention obj --muscles $(RT_DATA)/lps-muscles.json \
	    --color-map $(RT_LPS)/color.jpg --normal-map $(RT_LPS)/normal.jpg,lps)

# Two packages of one normal-mapped model, on its own UVs and on an atlas (test_surface.c).
$(RT_DATA)/nm/.stamp: tests/runtime/make_normal_map_packages.py tests/authoring/meshkit.py | venv
	rm -rf $(RT_DATA)/nm
	$(PY) tests/runtime/make_normal_map_packages.py $(RT_DATA)/nm > $(RT_DATA)/nm.log 2>&1 || { tail -5 $(RT_DATA)/nm.log; exit 1; }
	@touch $@

RT_REAL_DATA := $(RT_DATA)/demo.facepkg/package.json $(RT_DATA)/nm/.stamp
ifneq ($(wildcard $(RT_ICT)/generic_neutral_mesh.obj),)
RT_REAL_DATA += $(RT_DATA)/ict.facepkg/package.json
else ifneq ($(CI),)
RT_REAL_DATA += rt-ict-missing
endif
ifneq ($(wildcard $(RT_LPS)/LeePerrySmith.glb),)
RT_REAL_DATA += $(RT_DATA)/lps.facepkg/package.json
else ifneq ($(CI),)
RT_REAL_DATA += rt-lps-missing
endif
.PHONY: rt-lps-missing
rt-lps-missing:
	@echo "error: $(RT_LPS) is missing (required in CI)" >&2; exit 1
.PHONY: rt-ict-missing
rt-ict-missing:
	@echo "error: $(RT_ICT) is missing (required in CI)" >&2; exit 1

runtime-test-data: $(RT_DATA)/synth/.stamp $(RT_REAL_DATA)
ifeq ($(wildcard $(RT_ICT)/generic_neutral_mesh.obj),)
	@echo "note: $(RT_ICT) is missing; ICT-FaceKit runtime tests skip"
endif
ifeq ($(wildcard $(RT_LPS)/LeePerrySmith.glb),)
	@echo "note: $(RT_LPS) is missing; Lee Perry-Smith runtime tests skip"
endif

# Each test gets FL_TEST_DATA; a test skips a package that is absent only outside CI. The tests
# run RT_TEST_JOBS at a time (one per core), the slow sanitizer builds first; each one's output
# is printed whole when it ends.
RT_TEST_JOBS ?= $(shell nproc 2>/dev/null || echo 1)
test-runtime: runtime runtime-test-data $(RT_TESTS) $(RT_SAN_TESTS) $(RT_GL_SAN_TESTS) runtime-install-check \
              runtime-fuzz-smoke runtime-schema-diff runtime-view-smoke
	@FL_TEST_DATA=$(RT_DATA) MESA_SHADER_CACHE_DISABLE=true RT_GL_SAN_ENV="$(RT_GL_SAN_ENV)" \
	    ASAN_OPTIONS=detect_leaks=1:abort_on_error=0 UBSAN_OPTIONS=print_stacktrace=1 \
	    tests/runtime/run_tests.sh $(RT_TEST_JOBS) $(RT_BUILD)/test-logs $(RT_GL_SAN_TESTS) $(RT_SAN_TESTS) $(RT_TESTS)

# The C rules against schemas/package.schema.json and expressions.schema.json (python-jsonschema).
.PHONY: runtime-schema-diff
runtime-schema-diff: $(RT_BUILD)/tests/manifest_check $(RT_BUILD)/tests/expressions_check runtime-test-data
	$(PY) tests/runtime/schema_diff.py manifest $(RT_BUILD)/tests/manifest_check \
	    $(RT_DATA)/synth/synthetic.facepkg/package.json $(RT_BUILD)/schema-diff/manifest
	$(PY) tests/runtime/schema_diff.py expressions $(RT_BUILD)/tests/expressions_check $(RT_DATA)/synth/synthetic.facepkg \
	    $(RT_DATA)/synth/synthetic.facepkg/expressions.json $(RT_BUILD)/schema-diff/expressions

# A consumer found through pkg-config links against an installed copy (shared and static).
runtime-install-check: $(RT_LIB_A) $(RT_LIB_SO)
	rm -rf $(RT_BUILD)/prefix
	$(MAKE) --no-print-directory install-runtime PREFIX=$(CURDIR)/$(RT_BUILD)/prefix >/dev/null
	printf '#include <facelib.h>\n#include <stdio.h>\nint main(void) { puts(fl_status_name(FL_E_EXR_SIZE)); return 0; }\n' \
	    > $(RT_BUILD)/prefix/consumer.c
	PKG_CONFIG_PATH=$(RT_BUILD)/prefix/lib/pkgconfig $(RT_CC) $(RT_WARN) $(RT_BUILD)/prefix/consumer.c \
	    $$(PKG_CONFIG_PATH=$(RT_BUILD)/prefix/lib/pkgconfig pkg-config --cflags --libs facelib) -o $(RT_BUILD)/prefix/consumer
	LD_LIBRARY_PATH=$(RT_BUILD)/prefix/lib $(RT_BUILD)/prefix/consumer | grep -qx FL_E_EXR_SIZE
	PKG_CONFIG_PATH=$(RT_BUILD)/prefix/lib/pkgconfig $(RT_CC) $(RT_WARN) -static-libgcc $(RT_BUILD)/prefix/consumer.c \
	    -o $(RT_BUILD)/prefix/consumer-static $$(PKG_CONFIG_PATH=$(RT_BUILD)/prefix/lib/pkgconfig pkg-config --cflags facelib) \
	    $(RT_BUILD)/prefix/lib/libfacelib.a $$(PKG_CONFIG_PATH=$(RT_BUILD)/prefix/lib/pkgconfig pkg-config --static --libs facelib | sed 's/-lfacelib//')
	$(RT_BUILD)/prefix/consumer-static | grep -qx FL_E_EXR_SIZE

# ---- fuzzing (libFuzzer): a short smoke in test-runtime; run longer by hand, e.g.
#   build/fuzz/fuzz_glb build/fuzz/corpus-glb -max_total_time=600
RT_FUZZ       := $(RT_BUILD)/fuzz/fuzz_glb $(RT_BUILD)/fuzz/fuzz_manifest $(RT_BUILD)/fuzz/fuzz_exr
RT_FUZZ_TIME  ?= 3
$(RT_BUILD)/fuzz/%: tests/runtime/fuzz/%.c $(RT_LOADER_SRC) runtime/src/fl_internal.h runtime/include/facelib.h $(RT_FLAGS)
	@mkdir -p $(@D)
	$(RT_SAN_CC) $(RT_CPPFLAGS) $(RT_WARN) -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
	    $< $(RT_LOADER_SRC) -o $@ $(shell pkg-config --libs libcjson) -lOpenEXRCore-3_1 -lstb -lm
# RT_FUZZ_RUN(target, corpus, seed files…): seed the corpus, run, fail on a crash.
RT_FUZZ_RUN = mkdir -p $(RT_BUILD)/fuzz/$(2) && i=0 && for f in $(3); do i=$$((i+1)); \
    cp $$f $(RT_BUILD)/fuzz/$(2)/seed$$i-$$(basename $$f) || exit 1; done && \
    $(RT_BUILD)/fuzz/$(1) $(RT_BUILD)/fuzz/$(2) -max_total_time=$(RT_FUZZ_TIME) -max_len=16384 \
    -print_final_stats=1 -artifact_prefix=$(RT_BUILD)/fuzz/ 2>&1 | grep -E "number_of_executed_units|ERROR|SUMMARY"; \
    test $${PIPESTATUS[0]} -eq 0
RT_SYNTH := $(RT_DATA)/synth/synthetic.facepkg
RT_SYNTH_HALF := $(RT_DATA)/synth/synthetic-half.facepkg
runtime-fuzz-smoke: $(RT_FUZZ) $(RT_DATA)/synth/.stamp
	$(call RT_FUZZ_RUN,fuzz_glb,corpus-glb,$(RT_SYNTH)/geometry/lod0.glb)
	$(call RT_FUZZ_RUN,fuzz_manifest,corpus-manifest,$(RT_SYNTH)/package.json $(RT_SYNTH_HALF)/package.json)
	$(call RT_FUZZ_RUN,fuzz_exr,corpus-exr,$(RT_SYNTH)/maps/jawOpen.exr $(RT_SYNTH_HALF)/maps/eyeBlink_L.exr)

# ---- install ----------------------------------------------------------------------------------
install-runtime: $(RT_LIB_A) $(RT_LIB_SO)
	install -d $(DESTDIR)$(PREFIX)/include $(DESTDIR)$(PREFIX)/lib/pkgconfig
	install -m 644 runtime/include/facelib.h $(DESTDIR)$(PREFIX)/include/
	install -m 644 $(RT_LIB_A) $(DESTDIR)$(PREFIX)/lib/
	install -m 755 $(RT_LIB_SO) $(DESTDIR)$(PREFIX)/lib/
	printf '%s\n' 'prefix=$(PREFIX)' 'includedir=$${prefix}/include' 'libdir=$${prefix}/lib' '' \
	    'Name: facelib' 'Description: FaceLib runtime: deformation-map facial animation' 'Version: 0.1.0' \
	    'Requires.private: $(RT_PKGS)' 'Cflags: -I$${includedir}' 'Libs: -L$${libdir} -lfacelib' \
	    'Libs.private: -lOpenEXRCore-3_1 -lstb -lm' > $(DESTDIR)$(PREFIX)/lib/pkgconfig/facelib.pc

-include $(wildcard $(RT_BUILD)/obj/*.d $(RT_BUILD)/asan-obj/*.d)

# facelib-view opens a GLFW window under xvfb-run, renders scripted frames (an expression, the
# jaw, a gaze, an orbit step), saves a screenshot and exits; the PNG must show a face (not
# one flat colour). Skips without xvfb-run outside CI. Then --speak "Bob" (view_speak_check.py):
# the frames of the open vowel and of the b's differ at the mouth.
.PHONY: runtime-view-smoke
runtime-view-smoke: runtime runtime-test-data
	@if ! command -v xvfb-run >/dev/null; then \
	    if [ -n "$(CI)" ]; then echo "error: xvfb-run missing (scripts/install-deps.sh installs xvfb)" >&2; exit 1; fi; \
	    echo "note: xvfb-run missing; facelib-view smoke test skipped"; exit 0; fi; \
	rm -f $(RT_BUILD)/view-smoke.png; \
	MESA_SHADER_CACHE_DISABLE=true timeout 300 xvfb-run -a $(RT_BUILD)/bin/facelib-view $(RT_DATA)/demo.facepkg \
	    --size 160x160 --quality 0 --frames 4 --keys 1,j,gaze:20:10 --screenshot $(RT_BUILD)/view-smoke.png \
	    > $(RT_BUILD)/view-smoke.log 2>&1 || { cat $(RT_BUILD)/view-smoke.log; exit 1; }; \
	$(PY) -c "import sys; from PIL import Image; im = Image.open(sys.argv[1]).convert('RGB'); \
	lo, hi = zip(*im.getextrema()); assert im.size == (160, 160) and max(hi) - min(lo) > 100, im.getextrema(); \
	print('facelib-view smoke: 4 frames under xvfb-run, screenshot', im.size, 'colour range', im.getextrema())" \
	    $(RT_BUILD)/view-smoke.png && \
	$(PY) tests/runtime/view_speak_check.py $(RT_BUILD)/bin/facelib-view $(RT_DATA)/demo.facepkg $(BAKE) $(RT_BUILD)/view-speak
