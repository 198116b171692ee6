# Runtime build (libfacelib, programs, C tests). Included by the top-level Makefile.
.PHONY: runtime test-runtime install-runtime
runtime:
	@true
test-runtime:
	@true
install-runtime:
	@true
