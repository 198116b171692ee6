/* fl_ctx_osmesa.c: headless GL on the CPU (Mesa llvmpipe) through OSMesa, core profile. */
#include "fl_gl.h"

#include <GL/osmesa.h>
#include <stdlib.h>

static fl_gl_proc getproc(const char *name) { return (fl_gl_proc)OSMesaGetProcAddress(name); }

fl_status fl_ctx_osmesa_create(fl_gl_context *c)
{
    const int attribs[] = {OSMESA_FORMAT, OSMESA_RGBA, OSMESA_DEPTH_BITS, 24,
                           OSMESA_PROFILE, OSMESA_CORE_PROFILE,
                           OSMESA_CONTEXT_MAJOR_VERSION, 3, OSMESA_CONTEXT_MINOR_VERSION, 3, 0};
    OSMesaContext ctx = OSMesaCreateContextAttribs(attribs, NULL);
    if (!ctx) return fl_fail(FL_E_CONTEXT, "OSMesa: cannot create a GL 3.3 core context");
    c->osmesa_buffer = malloc((size_t)c->w * (size_t)c->h * 4);
    if (!c->osmesa_buffer) {
        OSMesaDestroyContext(ctx);
        return fl_fail(FL_E_NOMEM, "OSMesa: no memory for a %dx%d buffer", c->w, c->h);
    }
    c->native = ctx;
    return fl_ctx_osmesa_current(c);
}

fl_status fl_ctx_osmesa_current(fl_gl_context *c)
{
    if (!OSMesaMakeCurrent((OSMesaContext)c->native, c->osmesa_buffer, GL_UNSIGNED_BYTE, c->w, c->h))
        return fl_fail(FL_E_CONTEXT, "OSMesa: cannot make the context current");
    return fl_gl_load(getproc);
}

void fl_ctx_osmesa_destroy(fl_gl_context *c)
{
    if (c->native) OSMesaDestroyContext((OSMesaContext)c->native);
    free(c->osmesa_buffer);
    c->native = NULL;
    c->osmesa_buffer = NULL;
}
