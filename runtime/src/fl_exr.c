/* fl_exr.c: one deformation map (docs/CONTRACTS.md) through OpenEXR's C core.
 * The header is checked completely (layout, size against the manifest, channels, pixel
 * types) before the pixel buffer is allocated; pixels decode to float RGBA, row 0 top. */
#include "fl_internal.h"

#include <math.h>
#include <openexr.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The core prints to stderr by default; our message carries the problem instead. */
static void fl_exr_quiet(exr_const_context_t ctxt, exr_result_t code, const char *msg)
{
    (void)ctxt; (void)code; (void)msg;
}

/* The core's own allocation failures are ours too: out of memory is not a corrupt file. */
static fl_status exr_code(exr_result_t r) { return r == EXR_ERR_OUT_OF_MEMORY ? FL_E_NOMEM : FL_E_EXR_READ; }

static fl_status fl_exr_header(exr_context_t ctx, const char *path, int w, int h, bool half)
{
    int parts = 0;
    exr_storage_t storage;
    exr_attr_box2i_t dw, disp;
    const exr_attr_chlist_t *ch = NULL;

    if (exr_get_count(ctx, &parts) != EXR_ERR_SUCCESS || parts != 1)
        return fl_fail(FL_E_EXR_LAYOUT, "%s: expected a single-part EXR, found %d parts", path, parts);
    if (exr_get_storage(ctx, 0, &storage) != EXR_ERR_SUCCESS || storage != EXR_STORAGE_SCANLINE)
        return fl_fail(FL_E_EXR_LAYOUT, "%s: expected a scanline EXR (not tiled or deep)", path);
    if (exr_get_data_window(ctx, 0, &dw) != EXR_ERR_SUCCESS ||
        exr_get_display_window(ctx, 0, &disp) != EXR_ERR_SUCCESS)
        return fl_fail(FL_E_EXR_READ, "%s: no dataWindow/displayWindow", path);

    /* Widths in 64 bits: a hostile box (min = INT_MIN) must not overflow. */
    int64_t fw = (int64_t)dw.max.x - dw.min.x + 1, fh = (int64_t)dw.max.y - dw.min.y + 1;
    if (fw > FL_MAX_MAP_SIZE || fh > FL_MAX_MAP_SIZE)
        return fl_fail(FL_E_EXR_TOO_LARGE, "%s: claims %lld x %lld texels, limit is %d",
                       path, (long long)fw, (long long)fh, FL_MAX_MAP_SIZE);
    if (fw != w || fh != h)
        return fl_fail(FL_E_EXR_SIZE, "%s: is %lld x %lld, map_resolution says %d x %d",
                       path, (long long)fw, (long long)fh, w, h);
    if (dw.min.x != 0 || dw.min.y != 0 || memcmp(&dw, &disp, sizeof dw) != 0)
        return fl_fail(FL_E_EXR_LAYOUT, "%s: dataWindow must equal displayWindow (0,0)-(%d,%d)",
                       path, w - 1, h - 1);

    if (exr_get_channels(ctx, 0, &ch) != EXR_ERR_SUCCESS || ch == NULL)
        return fl_fail(FL_E_EXR_READ, "%s: no channel list", path);
    static const char *want[4] = {"A", "B", "G", "R"}; /* EXR stores channels sorted */
    if (ch->num_channels != 4)
        return fl_fail(FL_E_EXR_CHANNELS, "%s: has %d channels, expected exactly R, G, B, A",
                       path, ch->num_channels);
    for (int i = 0; i < 4; i++) {
        const exr_attr_chlist_entry_t *e = &ch->entries[i];
        if (e->name.str == NULL || strcmp(e->name.str, want[i]) != 0)
            return fl_fail(FL_E_EXR_CHANNELS, "%s: channel '%s', expected exactly R, G, B, A",
                           path, e->name.str ? e->name.str : "");
        if (e->x_sampling != 1 || e->y_sampling != 1)
            return fl_fail(FL_E_EXR_CHANNELS, "%s: channel %s is subsampled", path, want[i]);
        exr_pixel_type_t t = half ? EXR_PIXEL_HALF : EXR_PIXEL_FLOAT;
        if (e->pixel_type != t)
            return fl_fail(FL_E_EXR_PIXEL_TYPE, "%s: channel %s is %s, map_precision says %s", path,
                           want[i],
                           e->pixel_type == EXR_PIXEL_UINT ? "uint" :
                           e->pixel_type == EXR_PIXEL_HALF ? "half" :
                           e->pixel_type == EXR_PIXEL_FLOAT ? "float" : "unknown",
                           half ? "half" : "float");
    }
    return FL_OK;
}

/* Each chunk decodes into planar scratch (one plane per channel) that we interleave: the
 * core's own interleaving fast path for 4 half channels ignores our pointers' order (it
 * wrote A,B,G,R into R,G,B,A in OpenEXR 3.1.5), planar output takes the generic path. */
static fl_status fl_exr_pixels(exr_context_t ctx, const char *path, int w, int h, float *rgba)
{
    int lines = 0;
    if (exr_get_scanlines_per_chunk(ctx, 0, &lines) != EXR_ERR_SUCCESS || lines < 1 || lines > 4096)
        return fl_fail(FL_E_EXR_READ, "%s: bad scanlines per chunk", path);
    size_t plane = (size_t)w * (size_t)lines;
    float *scratch = malloc(plane * 4 * sizeof(float));
    if (scratch == NULL)
        return fl_fail(FL_E_NOMEM, "%s: decode scratch", path);

    exr_decode_pipeline_t dec = EXR_DECODE_PIPELINE_INITIALIZER;
    bool started = false;
    fl_status st = FL_OK;
    for (int y = 0; y < h && st == FL_OK; y += lines) {
        exr_chunk_info_t ci;
        exr_result_t r = exr_read_scanline_chunk_info(ctx, 0, y, &ci);
        if (r == EXR_ERR_SUCCESS)
            r = started ? exr_decoding_update(ctx, 0, &ci, &dec) : exr_decoding_initialize(ctx, 0, &ci, &dec);
        if (r != EXR_ERR_SUCCESS) {
            st = fl_fail(exr_code(r), "%s: scanlines from %d unreadable (%s) - truncated or corrupt?",
                         path, y, exr_get_error_code_as_string(r));
            break;
        }
        started = true;
        if (ci.start_y != y || ci.height < 1 || ci.height > lines || ci.start_y + ci.height > h ||
            dec.channel_count != 4) {
            st = fl_fail(FL_E_EXR_READ, "%s: chunk at line %d covers lines %d..%d", path, y,
                         ci.start_y, ci.start_y + ci.height - 1);
            break;
        }
        int comp_of[4];
        for (int c = 0; c < 4; c++) {
            exr_coding_channel_info_t *cc = &dec.channels[c];
            char n = cc->channel_name[0];
            comp_of[c] = n == 'R' ? 0 : n == 'G' ? 1 : n == 'B' ? 2 : 3;
            cc->decode_to_ptr = (uint8_t *)(scratch + (size_t)c * plane);
            cc->user_pixel_stride = (int32_t)sizeof(float);
            cc->user_line_stride = w * (int32_t)sizeof(float);
            cc->user_bytes_per_element = sizeof(float);
            cc->user_data_type = EXR_PIXEL_FLOAT;
        }
        r = exr_decoding_choose_default_routines(ctx, 0, &dec);
        if (r == EXR_ERR_SUCCESS)
            r = exr_decoding_run(ctx, 0, &dec);
        if (r != EXR_ERR_SUCCESS) {
            st = fl_fail(exr_code(r), "%s: decoding lines %d..%d failed (%s) - truncated or corrupt?",
                         path, ci.start_y, ci.start_y + ci.height - 1, exr_get_error_code_as_string(r));
            break;
        }
        float *dst = rgba + (size_t)ci.start_y * (size_t)w * 4;
        size_t n = (size_t)w * (size_t)ci.height;
        for (int c = 0; c < 4; c++) {
            const float *src = scratch + (size_t)c * plane;
            for (size_t i = 0; i < n; i++)
                dst[4 * i + (size_t)comp_of[c]] = src[i];
        }
    }
    if (started)
        exr_decoding_destroy(ctx, &dec);
    free(scratch);
    return st;
}

/* The file is read whole (a map is small; the size limit applies first) and decoded from
 * memory, so the fuzz target runs exactly the path a package load runs. */
typedef struct exr_mem {
    const uint8_t *data;
    size_t len;
} exr_mem;

static int64_t exr_mem_read(exr_const_context_t ctxt, void *user, void *buffer, uint64_t sz, uint64_t offset,
                            exr_stream_error_func_ptr_t error_cb)
{
    (void)ctxt; (void)error_cb;
    const exr_mem *m = user;
    if (offset >= m->len)
        return 0;
    uint64_t n = m->len - offset < sz ? m->len - offset : sz;
    memcpy(buffer, m->data + offset, (size_t)n);
    return (int64_t)n;
}

static int64_t exr_mem_size(exr_const_context_t ctxt, void *user)
{
    (void)ctxt;
    return (int64_t)((const exr_mem *)user)->len;
}

fl_status fl_exr_decode(const uint8_t *data, size_t len, const char *path, int w, int h, bool half, float **out_rgba)
{
    *out_rgba = NULL;
    exr_mem mem = {data, len};
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.error_handler_fn = fl_exr_quiet;
    init.user_data = &mem;
    init.read_fn = exr_mem_read;
    init.size_fn = exr_mem_size;
    init.flags = EXR_CONTEXT_FLAG_SILENT_HEADER_PARSE | EXR_CONTEXT_FLAG_DISABLE_CHUNK_RECONSTRUCTION;
    exr_context_t ctx = NULL;
    exr_result_t r = exr_start_read(&ctx, path, &init);
    if (r != EXR_ERR_SUCCESS) {
        exr_finish(&ctx);
        return fl_fail(exr_code(r), "%s: not a readable EXR header (%s)", path,
                       exr_get_error_code_as_string(r));
    }
    fl_status st = fl_exr_header(ctx, path, w, h, half);
    float *rgba = NULL;
    if (st == FL_OK) {
        rgba = malloc((size_t)w * (size_t)h * 4 * sizeof(float)); /* w, h <= FL_MAX_MAP_SIZE: no overflow */
        if (rgba == NULL)
            st = fl_fail(FL_E_NOMEM, "%s: %d x %d RGBA float", path, w, h);
    }
    if (st == FL_OK)
        st = fl_exr_pixels(ctx, path, w, h, rgba);
    exr_finish(&ctx);
    if (st == FL_OK) {
        size_t n = (size_t)w * (size_t)h * 4;
        for (size_t i = 0; i < n; i++)
            if (!isfinite(rgba[i])) {
                st = fl_fail(FL_E_MAP_VALUE, "%s: texel (%zu, %zu) channel %zu is not finite", path,
                             (i / 4) % (size_t)w, (i / 4) / (size_t)w, i % 4);
                break;
            }
    }
    if (st != FL_OK) {
        free(rgba);
        return st;
    }
    *out_rgba = rgba;
    return FL_OK;
}

fl_status fl_exr_read(const char *path, int w, int h, bool half, float **out_rgba)
{
    *out_rgba = NULL;
    uint8_t *data = NULL;
    size_t len = 0;
    fl_status st = fl_read_file(path, FL_MAX_FILE_BYTES, &data, &len);
    if (st == FL_OK)
        st = fl_exr_decode(data, len, path, w, h, half, out_rgba);
    free(data);
    return st;
}
