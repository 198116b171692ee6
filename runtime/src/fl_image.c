/* fl_image.c: colour / normal / wrinkle textures (PNG) through stb_image (Debian libstb). */
#include "fl_internal.h"

#include <stdlib.h>
#include <string.h>

#include <stb/stb_image.h>

fl_status fl_image_read(const char *path, int *w, int *h, uint8_t **out_rgba)
{
    *out_rgba = NULL;
    uint8_t *bytes = NULL;
    size_t len = 0;
    fl_status st = fl_read_file(path, FL_MAX_FILE_BYTES, &bytes, &len);
    if (st != FL_OK)
        return st;
    if (len > (size_t)0x7fffffff) {
        free(bytes);
        return fl_fail(FL_E_FILE_TOO_LARGE, "%s: %zu bytes is more than stb_image reads", path, len);
    }
    /* Size from the header first: never let the decoder allocate for a hostile size. */
    int iw = 0, ih = 0, comp = 0;
    if (!stbi_info_from_memory(bytes, (int)len, &iw, &ih, &comp)) {
        free(bytes);
        return fl_fail(FL_E_IMAGE_READ, "%s: not a readable image (%s)", path, stbi_failure_reason());
    }
    if (iw < 1 || ih < 1 || iw > FL_MAX_TEXTURE_SIZE || ih > FL_MAX_TEXTURE_SIZE) {
        free(bytes);
        return fl_fail(FL_E_IMAGE_TOO_LARGE, "%s: %d x %d, limit %d", path, iw, ih, FL_MAX_TEXTURE_SIZE);
    }
    uint8_t *px = stbi_load_from_memory(bytes, (int)len, &iw, &ih, &comp, 4);
    if (px == NULL) {
        /* stb says "outofmem" when its own allocation fails, but not always: its zlib returns
         * NULL on a failed malloc without a reason, leaving the last format probe's ("no SOI").
         * So a decode failure is FL_E_NOMEM when what the decode needs (file, inflated rows,
         * RGBA out) cannot be had now; otherwise the file is bad. */
        const char *why = stbi_failure_reason();
        size_t need = len + (size_t)iw * (size_t)ih * 9u;
        void *probe = (why && strcmp(why, "outofmem") == 0) ? NULL : malloc(need);
        int nomem = probe == NULL;
        free(probe);
        free(bytes);
        return fl_fail(nomem ? FL_E_NOMEM : FL_E_IMAGE_READ, "%s: decoding failed (%s)", path,
                       nomem ? "out of memory" : (why ? why : "?"));
    }
    free(bytes);
    /* Hand back memory from our own malloc so fl_package_free needs one rule. */
    size_t n = (size_t)iw * (size_t)ih * 4;
    uint8_t *own = malloc(n);
    if (own == NULL) {
        stbi_image_free(px);
        return fl_fail(FL_E_NOMEM, "%s: %d x %d RGBA8", path, iw, ih);
    }
    memcpy(own, px, n);
    stbi_image_free(px);
    *w = iw;
    *h = ih;
    *out_rgba = own;
    return FL_OK;
}
