/* fuzz_manifest.c: libFuzzer target for the package.json rules (fl_manifest_check).
 * make runtime-fuzz-smoke runs it briefly from the test packages' manifests. */
#include "fl_internal.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    (void)fl_manifest_check((const char *)data, size, "fuzz/package.json");
    return 0;
}
