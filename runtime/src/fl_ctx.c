/* fl_ctx.c: fl_gl_context_* — picks a backend, owns the offscreen target programs draw into. */
#include "fl_gl.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static fl_status make_target(fl_gl_context *c)
{
    fl_status st = fl_gl_texture_2d(GL_RGBA8, c->w, c->h, GL_RGBA, GL_UNSIGNED_BYTE, NULL, 0, &c->target_color);
    if (st) return st;
    flgl.GenRenderbuffers(1, &c->target_depth);
    flgl.BindRenderbuffer(GL_RENDERBUFFER, c->target_depth);
    flgl.RenderbufferStorage(GL_RENDERBUFFER, GL_DEPTH_COMPONENT24, c->w, c->h);
    flgl.BindRenderbuffer(GL_RENDERBUFFER, 0);
    flgl.GenFramebuffers(1, &c->target_fbo);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, c->target_fbo);
    flgl.FramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, c->target_color, 0);
    flgl.FramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER, c->target_depth);
    GLenum s = flgl.CheckFramebufferStatus(GL_FRAMEBUFFER);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    if (s != GL_FRAMEBUFFER_COMPLETE) return fl_fail(FL_E_GL, "GL: offscreen target incomplete (0x%04x)", s);
    return fl_gl_check("offscreen target");
}

fl_status fl_gl_context_create(int backends, int w, int h, fl_gl_context **out)
{
    if (!out || w < 1 || h < 1 || w > 16384 || h > 16384 || !(backends & (FL_GL_OSMESA | FL_GL_EGL | FL_GL_GLFW)))
        return fl_fail(FL_E_ARGUMENT, "fl_gl_context_create: need a backend and 1..16384 pixels (got %dx%d)", w, h);
    *out = NULL;
    /* Order when several are allowed: a window if asked, then a GPU through EGL, then OSMesa. */
    static const int order[] = {FL_GL_GLFW, FL_GL_EGL, FL_GL_OSMESA};
    fl_status st = FL_E_CONTEXT;
    char why[1024] = "";
    for (int i = 0; i < 3; i++) {
        if (!(backends & order[i])) continue;
        fl_gl_context *c = calloc(1, sizeof *c);
        if (!c) return fl_fail(FL_E_NOMEM, "fl_gl_context_create: out of memory");
        c->backend = order[i];
        c->w = w;
        c->h = h;
        st = order[i] == FL_GL_GLFW ? fl_ctx_glfw_create(c)
           : order[i] == FL_GL_EGL  ? fl_ctx_egl_create(c)
                                    : fl_ctx_osmesa_create(c);
        if (!st && c->backend != FL_GL_GLFW) st = make_target(c);
        if (!st) {
            const char *name = c->backend == FL_GL_GLFW ? "GLFW" : c->backend == FL_GL_EGL ? "EGL" : "OSMesa";
            char via[64] = "";
            const char *v = c->description[0] ? c->description : name;
            size_t vn = strlen(v) < sizeof via - 1 ? strlen(v) : sizeof via - 1;
            memcpy(via, v, vn);
            snprintf(c->description, sizeof c->description, "%.63s: %.96s, GL %.80s", via,
                     (const char *)flgl.GetString(GL_RENDERER), (const char *)flgl.GetString(GL_VERSION));
            *out = c;
            return FL_OK;
        }
        /* keep each backend's reason, without its "FL_E_…: " prefix (fl_fail adds one) */
        const char *msg = fl_last_error(), *colon = strstr(msg, ": ");
        size_t n = strlen(why);
        snprintf(why + n, sizeof why - n, "%s%s", n ? "; " : "", colon ? colon + 2 : msg);
        fl_gl_context_destroy(c);
    }
    return fl_fail(st, "%s", why);
}

fl_status fl_gl_context_make_current(fl_gl_context *c)
{
    if (!c) return fl_fail(FL_E_ARGUMENT, "fl_gl_context_make_current: NULL context");
    return c->backend == FL_GL_GLFW ? fl_ctx_glfw_current(c)
         : c->backend == FL_GL_EGL  ? fl_ctx_egl_current(c)
                                    : fl_ctx_osmesa_current(c);
}

void fl_gl_context_destroy(fl_gl_context *c)
{
    if (!c) return;
    if (flgl.loaded) {
        fl_gl_quad_release();
        if (c->target_fbo) flgl.DeleteFramebuffers(1, &c->target_fbo);
        if (c->target_color) flgl.DeleteTextures(1, &c->target_color);
        if (c->target_depth) flgl.DeleteRenderbuffers(1, &c->target_depth);
        if (c->read_pbo[0]) flgl.DeleteBuffers(2, c->read_pbo);
    }
    if (c->backend == FL_GL_GLFW) fl_ctx_glfw_destroy(c);
    else if (c->backend == FL_GL_EGL) fl_ctx_egl_destroy(c);
    else fl_ctx_osmesa_destroy(c);
    memset(&flgl, 0, sizeof flgl);
    fl_gl_epoch++;   /* programs cached for this context are gone */
    free(c);
}

int fl_gl_context_backend(const fl_gl_context *c) { return c ? c->backend : 0; }
const char *fl_gl_context_description(const fl_gl_context *c) { return c ? c->description : ""; }

fl_status fl_gl_context_bind_target(fl_gl_context *c)
{
    if (!c) return fl_fail(FL_E_ARGUMENT, "fl_gl_context_bind_target: NULL context");
    flgl.BindFramebuffer(GL_FRAMEBUFFER, c->target_fbo);   /* 0 = the window for GLFW */
    flgl.Viewport(0, 0, c->w, c->h);
    return fl_gl_check("bind target");
}

fl_status fl_gl_context_read_rgba(fl_gl_context *c, uint8_t *rgba)
{
    if (!c || !rgba) return fl_fail(FL_E_ARGUMENT, "fl_gl_context_read_rgba: NULL argument");
    c->read_pending = 0;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, c->target_fbo);
    flgl.PixelStorei(GL_PACK_ALIGNMENT, 1);
    flgl.ReadPixels(0, 0, c->w, c->h, GL_RGBA, GL_UNSIGNED_BYTE, rgba);
    fl_status st = fl_gl_check("read pixels");
    if (st) return st;
    /* GL's row 0 is the bottom; images want the top first. */
    size_t row = (size_t)c->w * 4;
    uint8_t *tmp = malloc(row);
    if (!tmp) return fl_fail(FL_E_NOMEM, "fl_gl_context_read_rgba: out of memory");
    for (int y = 0; y < c->h / 2; y++) {
        uint8_t *a = rgba + (size_t)y * row, *b = rgba + (size_t)(c->h - 1 - y) * row;
        memcpy(tmp, a, row);
        memcpy(a, b, row);
        memcpy(b, tmp, row);
    }
    free(tmp);
    return FL_OK;
}

fl_status fl_gl_context_read_rgba_late(fl_gl_context *c, uint8_t *rgba, int *got)
{
    if (got) *got = 0;
    if (!c || !rgba || !got) return fl_fail(FL_E_ARGUMENT, "fl_gl_context_read_rgba_late: NULL argument");
    size_t row = (size_t)c->w * 4, bytes = row * (size_t)c->h;
    if (!c->read_pbo[0]) {
        flgl.GenBuffers(2, c->read_pbo);
        for (int i = 0; i < 2; i++) {
            flgl.BindBuffer(GL_PIXEL_PACK_BUFFER, c->read_pbo[i]);
            flgl.BufferData(GL_PIXEL_PACK_BUFFER, (GLsizeiptr)bytes, NULL, GL_STREAM_READ);
        }
    }
    int i = c->read_next;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, c->target_fbo);
    flgl.PixelStorei(GL_PACK_ALIGNMENT, 1);
    flgl.BindBuffer(GL_PIXEL_PACK_BUFFER, c->read_pbo[i]);
    flgl.ReadPixels(0, 0, c->w, c->h, GL_RGBA, GL_UNSIGNED_BYTE, NULL);
    flgl.Flush();   /* the GL starts on it now */
    fl_status st = fl_gl_check("read pixels (pixel buffer)");
    if (!st && c->read_pending) {   /* the other buffer: the previous frame, most likely finished */
        flgl.BindBuffer(GL_PIXEL_PACK_BUFFER, c->read_pbo[1 - i]);
        const uint8_t *px = flgl.MapBufferRange(GL_PIXEL_PACK_BUFFER, 0, (GLsizeiptr)bytes, GL_MAP_READ_BIT);
        if (!px) st = fl_gl_check("map pixel buffer"), st = st ? st : fl_fail(FL_E_GL, "GL: cannot map the pixel buffer");
        for (int y = 0; px && y < c->h; y++) memcpy(rgba + (size_t)y * row, px + (size_t)(c->h - 1 - y) * row, row);   /* top row first */
        if (px) flgl.UnmapBuffer(GL_PIXEL_PACK_BUFFER), *got = 1;
    }
    flgl.BindBuffer(GL_PIXEL_PACK_BUFFER, 0);
    c->read_next = 1 - i, c->read_pending = !st;
    return st ? st : fl_gl_check("read pixels (pixel buffer)");
}

void fl_gl_context_swap(fl_gl_context *c)
{
    if (c && c->backend == FL_GL_GLFW) fl_ctx_glfw_swap(c);
}

int fl_gl_context_should_close(fl_gl_context *c)
{
    return c && c->backend == FL_GL_GLFW ? fl_ctx_glfw_should_close(c) : 0;
}

void fl_gl_clear(float r, float g, float b)
{
    if (!flgl.loaded) return;
    flgl.ClearColor(r, g, b, 1.0f);
    flgl.ClearDepth(1.0);
    flgl.Clear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
}
