/* fl_ctx_egl.c: headless GL through EGL without any surface. On a GPU (NVIDIA) the first
 * device from EGL_EXT_device_enumeration; on Mesa the surfaceless platform. */
#include "fl_gl.h"

#include <EGL/egl.h>
#include <EGL/eglext.h>
#include <stdio.h>
#include <string.h>

static fl_gl_proc getproc(const char *name) { return (fl_gl_proc)eglGetProcAddress(name); }

static int has_ext(const char *list, const char *ext)
{
    size_t n = strlen(ext);
    for (const char *p = list; p && (p = strstr(p, ext)); p += n)
        if ((p == list || p[-1] == ' ') && (p[n] == ' ' || p[n] == '\0')) return 1;
    return 0;
}

/* Try a device display first (GPU drivers), then Mesa's surfaceless platform. */
static EGLDisplay open_display(const char **how)
{
    const char *client = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
    PFNEGLGETPLATFORMDISPLAYEXTPROC get_display =
        (PFNEGLGETPLATFORMDISPLAYEXTPROC)eglGetProcAddress("eglGetPlatformDisplayEXT");
    if (!get_display) return EGL_NO_DISPLAY;
    if (has_ext(client, "EGL_EXT_device_enumeration") && has_ext(client, "EGL_EXT_platform_device")) {
        PFNEGLQUERYDEVICESEXTPROC query =
            (PFNEGLQUERYDEVICESEXTPROC)eglGetProcAddress("eglQueryDevicesEXT");
        PFNEGLQUERYDEVICESTRINGEXTPROC dev_string =
            (PFNEGLQUERYDEVICESTRINGEXTPROC)eglGetProcAddress("eglQueryDeviceStringEXT");
        EGLDeviceEXT devs[8];
        EGLint n = 0;
        if (query && query(8, devs, &n)) {
            for (EGLint i = 0; i < n; i++) {
                /* Mesa lists its software device too; the surfaceless platform covers it. */
                const char *exts = dev_string ? dev_string(devs[i], EGL_EXTENSIONS) : NULL;
                if (exts && has_ext(exts, "EGL_MESA_device_software")) continue;
                EGLDisplay d = get_display(EGL_PLATFORM_DEVICE_EXT, devs[i], NULL);
                EGLint maj, min;
                if (d != EGL_NO_DISPLAY && eglInitialize(d, &maj, &min)) {
                    *how = "EGL device";
                    return d;
                }
            }
        }
    }
    if (has_ext(client, "EGL_MESA_platform_surfaceless")) {
        EGLDisplay d = get_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, NULL);
        EGLint maj, min;
        if (d != EGL_NO_DISPLAY && eglInitialize(d, &maj, &min)) {
            *how = "EGL surfaceless";
            return d;
        }
    }
    return EGL_NO_DISPLAY;
}

fl_status fl_ctx_egl_create(fl_gl_context *c)
{
    const char *how = "EGL";
    EGLDisplay d = open_display(&how);
    if (d == EGL_NO_DISPLAY)
        return fl_fail(FL_E_CONTEXT, "EGL: no device display and no surfaceless platform (0x%04x)", eglGetError());
    if (!eglBindAPI(EGL_OPENGL_API)) {
        eglTerminate(d);
        return fl_fail(FL_E_CONTEXT, "EGL: desktop OpenGL API not available");
    }
    const EGLint cfg_attr[] = {EGL_SURFACE_TYPE, EGL_PBUFFER_BIT, EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_NONE};
    EGLConfig cfg = NULL;
    EGLint ncfg = 0;
    if (!eglChooseConfig(d, cfg_attr, &cfg, 1, &ncfg) || ncfg < 1) cfg = NULL; /* surfaceless: no config needed */
    const EGLint ctx_attr[] = {EGL_CONTEXT_MAJOR_VERSION, 3, EGL_CONTEXT_MINOR_VERSION, 3,
                               EGL_CONTEXT_OPENGL_PROFILE_MASK, EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT, EGL_NONE};
    EGLContext ctx = eglCreateContext(d, cfg, EGL_NO_CONTEXT, ctx_attr);
    if (ctx == EGL_NO_CONTEXT) {
        EGLint err = eglGetError();
        eglTerminate(d);
        return fl_fail(FL_E_CONTEXT, "EGL: cannot create a GL 3.3 core context (0x%04x)", err);
    }
    c->display = d;
    c->native = ctx;
    snprintf(c->description, sizeof c->description, "%s", how);
    return fl_ctx_egl_current(c);
}

fl_status fl_ctx_egl_current(fl_gl_context *c)
{
    if (!eglMakeCurrent((EGLDisplay)c->display, EGL_NO_SURFACE, EGL_NO_SURFACE, (EGLContext)c->native))
        return fl_fail(FL_E_CONTEXT, "EGL: cannot make the context current (0x%04x)", eglGetError());
    return fl_gl_load(getproc);
}

void fl_ctx_egl_destroy(fl_gl_context *c)
{
    if (!c->display) return;
    eglMakeCurrent((EGLDisplay)c->display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
    if (c->native) eglDestroyContext((EGLDisplay)c->display, (EGLContext)c->native);
    eglTerminate((EGLDisplay)c->display);
    eglReleaseThread();
    c->native = c->display = NULL;
}
