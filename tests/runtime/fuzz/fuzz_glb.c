/* fuzz_glb.c: libFuzzer target for the glb parser (clang -fsanitize=fuzzer,address,undefined).
 * make runtime-fuzz-smoke runs it briefly from the test packages' glb files. */
#include "fl_internal.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fl_lod lod = {0};
    if (fl_glb_parse(data, size, "fuzz.glb", &lod) == FL_OK)
        fl_lod_clear(&lod);
    return 0;
}
