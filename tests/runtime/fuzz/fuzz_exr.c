/* fuzz_exr.c: libFuzzer target for deformation-map decoding (OpenEXR's C core behind our
 * header checks), at the synthetic packages' 16x16, float and half. */
#include "fl_internal.h"

#include <stdlib.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    for (int half = 0; half < 2; half++) {
        float *rgba = NULL;
        if (fl_exr_decode(data, size, "fuzz.exr", 16, 16, half, &rgba) == FL_OK)
            free(rgba);
    }
    return 0;
}
