/* fl_tool_exr.h: write a W×H RGBA float map as an EXR deformation map (channels A, B, G, R,
 * FLOAT, ZIP per scanline) with OpenEXR's C core; shared by the programs. */
#ifndef FL_TOOL_EXR_H
#define FL_TOOL_EXR_H

#include <openexr.h>
#include <stdio.h>
#include <string.h>

static int fl_tool_write_exr(const char *path, int w, int h, const float *rgba)
{
    exr_context_t ctx = NULL;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    int part = 0;
    if (exr_start_write(&ctx, path, EXR_WRITE_FILE_DIRECTLY, &init) != EXR_ERR_SUCCESS) return -1;
    exr_result_t r = exr_add_part(ctx, "main", EXR_STORAGE_SCANLINE, &part);
    if (!r) r = exr_initialize_required_attr_simple(ctx, part, w, h, EXR_COMPRESSION_ZIPS);
    const char *names[4] = {"A", "B", "G", "R"};
    for (int c = 0; c < 4 && !r; c++) r = exr_add_channel(ctx, part, names[c], EXR_PIXEL_FLOAT, EXR_PERCEPTUALLY_LINEAR, 1, 1);
    if (!r) r = exr_write_header(ctx);
    for (int y = 0; y < h && !r; y++) {
        exr_chunk_info_t ci;
        exr_encode_pipeline_t enc;
        memset(&enc, 0, sizeof enc);
        r = exr_write_scanline_chunk_info(ctx, part, y, &ci);
        if (!r) r = exr_encoding_initialize(ctx, part, &ci, &enc);
        if (r) break;
        for (int c = 0; c < enc.channel_count; c++) {
            const char *n = enc.channels[c].channel_name;
            int off = n[0] == 'R' ? 0 : n[0] == 'G' ? 1 : n[0] == 'B' ? 2 : 3;
            enc.channels[c].encode_from_ptr = (const uint8_t *)(rgba + ((size_t)y * (size_t)w) * 4 + off);
            enc.channels[c].user_pixel_stride = 16;
            enc.channels[c].user_line_stride = w * 16;
            enc.channels[c].user_bytes_per_element = 4;
            enc.channels[c].user_data_type = EXR_PIXEL_FLOAT;
        }
        r = exr_encoding_choose_default_routines(ctx, part, &enc);
        if (!r) r = exr_encoding_run(ctx, part, &enc);
        exr_encoding_destroy(ctx, &enc);
    }
    exr_finish(&ctx);
    if (r) remove(path);
    return r ? -1 : 0;
}

#endif
