/* fl_ctx_glfw.c: a window with a GL 3.3 core context (needs a display; `xvfb-run -a` works). */
#include "fl_gl.h"

#include <GLFW/glfw3.h>
#include <stdio.h>

static int glfw_users;      /* glfwInit/glfwTerminate around the first and last window */
static char glfw_message[256];

static void on_error(int code, const char *msg)
{
    snprintf(glfw_message, sizeof glfw_message, "%s (0x%x)", msg, code);
}

static fl_gl_proc getproc(const char *name) { return (fl_gl_proc)glfwGetProcAddress(name); }

fl_status fl_ctx_glfw_create(fl_gl_context *c)
{
    glfwSetErrorCallback(on_error);
    if (glfw_users == 0 && !glfwInit())
        return fl_fail(FL_E_CONTEXT, "GLFW: cannot initialise (is DISPLAY set? try xvfb-run -a): %s", glfw_message);
    glfw_users++;
    glfwDefaultWindowHints();
    glfwWindowHint(GLFW_CONTEXT_VERSION_MAJOR, 3);
    glfwWindowHint(GLFW_CONTEXT_VERSION_MINOR, 3);
    glfwWindowHint(GLFW_OPENGL_PROFILE, GLFW_OPENGL_CORE_PROFILE);
    glfwWindowHint(GLFW_OPENGL_FORWARD_COMPAT, GLFW_TRUE);
    glfwWindowHint(GLFW_DEPTH_BITS, 24);
    GLFWwindow *win = glfwCreateWindow(c->w, c->h, "FaceLib", NULL, NULL);
    if (!win) {
        fl_ctx_glfw_destroy(c);
        return fl_fail(FL_E_CONTEXT, "GLFW: cannot open a %dx%d GL 3.3 core window: %s", c->w, c->h, glfw_message);
    }
    c->native = win;
    return fl_ctx_glfw_current(c);
}

fl_status fl_ctx_glfw_current(fl_gl_context *c)
{
    glfwMakeContextCurrent((GLFWwindow *)c->native);
    return fl_gl_load(getproc);
}

void fl_ctx_glfw_swap(fl_gl_context *c)
{
    glfwSwapBuffers((GLFWwindow *)c->native);
    glfwPollEvents();
}

int fl_ctx_glfw_should_close(fl_gl_context *c) { return glfwWindowShouldClose((GLFWwindow *)c->native); }

void fl_ctx_glfw_destroy(fl_gl_context *c)
{
    if (c->native) glfwDestroyWindow((GLFWwindow *)c->native);
    c->native = NULL;
    if (glfw_users > 0 && --glfw_users == 0) glfwTerminate();
}
