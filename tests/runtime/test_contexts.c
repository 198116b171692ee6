/* test_contexts.c: every context helper. OSMesa and EGL make a 3.3-core context and draw
 * into their offscreen target; GLFW fails cleanly (FL_E_CONTEXT, a message) without a
 * display, and opens a window under `xvfb-run -a` (the test re-runs itself there when
 * xvfb-run is installed). */
#define _POSIX_C_SOURCE 200809L
#include "fl_test.h"
#include "facelib.h"

#include <stdint.h>
#include <unistd.h>

static void draw_and_read(int backend, const char *name)
{
    fl_gl_context *ctx = NULL;
    fl_status st = fl_gl_context_create(backend, 24, 16, &ctx);
    CHECK_STATUS(st, FL_OK);
    if (st) return;
    CHECK(fl_gl_context_backend(ctx) == backend);
    CHECK(strstr(fl_gl_context_description(ctx), "GL") != NULL);
    printf("  %s: %s\n", name, fl_gl_context_description(ctx));
    CHECK_STATUS(fl_gl_context_bind_target(ctx), FL_OK);
    fl_gl_clear(1.0f, 0.5f, 0.0f);
    if (backend != FL_GL_GLFW) {
        uint8_t px[24 * 16 * 4];
        CHECK_STATUS(fl_gl_context_read_rgba(ctx, px), FL_OK);
        CHECK(px[0] == 255 && px[1] >= 127 && px[1] <= 128 && px[2] == 0 && px[3] == 255);
    } else {
        fl_gl_context_swap(ctx);
        CHECK(!fl_gl_context_should_close(ctx));
    }
    fl_gl_context_destroy(ctx);
}

static void test_headless(void)
{
    draw_and_read(FL_GL_OSMESA, "OSMesa");
    draw_and_read(FL_GL_EGL, "EGL");
    /* Several allowed: EGL is preferred to OSMesa. */
    fl_gl_context *ctx = NULL;
    CHECK_STATUS(fl_gl_context_create(FL_GL_OSMESA | FL_GL_EGL, 8, 8, &ctx), FL_OK);
    CHECK(fl_gl_context_backend(ctx) == FL_GL_EGL);
    fl_gl_context_destroy(ctx);
    CHECK_STATUS(fl_gl_context_create(0, 8, 8, &ctx), FL_E_ARGUMENT);
    CHECK_STATUS(fl_gl_context_create(FL_GL_OSMESA, 0, 8, &ctx), FL_E_ARGUMENT);
}

static void test_glfw_without_display(void)
{
    char *saved = getenv("DISPLAY") ? strdup(getenv("DISPLAY")) : NULL;
    char *wl = getenv("WAYLAND_DISPLAY") ? strdup(getenv("WAYLAND_DISPLAY")) : NULL;
    unsetenv("DISPLAY");
    unsetenv("WAYLAND_DISPLAY");
    fl_gl_context *ctx = NULL;
    CHECK_STATUS(fl_gl_context_create(FL_GL_GLFW, 64, 64, &ctx), FL_E_CONTEXT);
    CHECK(ctx == NULL && strstr(fl_last_error(), "GLFW") != NULL);
    printf("  no display: %s\n", fl_last_error());
    if (saved) setenv("DISPLAY", saved, 1), free(saved);
    if (wl) setenv("WAYLAND_DISPLAY", wl, 1), free(wl);
}

int main(int argc, char **argv)
{
    if (argc > 1 && !strcmp(argv[1], "--window")) {   /* the re-run under xvfb-run */
        draw_and_read(FL_GL_GLFW, "GLFW");
        return FL_TEST_REPORT();
    }
    RUN(test_headless);
    RUN(test_glfw_without_display);
    if (system("command -v xvfb-run >/dev/null 2>&1") == 0) {
        char cmd[4096];
        snprintf(cmd, sizeof cmd, "xvfb-run -a '%s' --window", argv[0]);
        int rc = system(cmd);
        CHECK_MSG(rc == 0, "GLFW under xvfb-run failed (%d)", rc);
        printf("%s GLFW window under xvfb-run\n", rc == 0 ? "ok  " : "FAIL");
    } else {
        SKIP("xvfb-run not installed: no GLFW window test");
    }
    return FL_TEST_REPORT();
}
