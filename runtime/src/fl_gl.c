/* fl_gl.c: the GL loader table, error checks and the small helpers every pass uses. */
#include "fl_gl.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

fl_gl_table flgl;
unsigned fl_gl_epoch = 1;

static GLuint quad_vao;     /* empty VAO for the full-screen pass (core profile needs one bound) */

fl_status fl_gl_load(fl_gl_getproc getproc)
{
    if (!getproc) return fl_fail(FL_E_ARGUMENT, "GL: no GetProcAddress given");
    memset(&flgl, 0, sizeof flgl);
    quad_vao = 0;
#define FL_GL_LOAD(ret, name, args)                                                         \
    flgl.name = (ret(APIENTRY *) args)getproc("gl" #name);                                  \
    if (!flgl.name) return fl_fail(FL_E_UNSUPPORTED, "GL: entry point gl%s missing", #name);
    FL_GL_FUNCS(FL_GL_LOAD)
#undef FL_GL_LOAD
    GLint major = 0, minor = 0;
    flgl.GetIntegerv(GL_MAJOR_VERSION, &major);
    flgl.GetIntegerv(GL_MINOR_VERSION, &minor);
    while (flgl.GetError() != GL_NO_ERROR) {}
    if (major * 10 + minor < 33)
        return fl_fail(FL_E_UNSUPPORTED, "GL: version %d.%d, need 3.3 core", major, minor);
    flgl.loaded = 1;
    return FL_OK;
}

fl_status fl_gl_check(const char *what)
{
    if (!flgl.loaded) return fl_fail(FL_E_CONTEXT, "GL: %s: no GL context loaded", what);
    GLenum e, first = GL_NO_ERROR;
    while ((e = flgl.GetError()) != GL_NO_ERROR)
        if (first == GL_NO_ERROR) first = e;
    if (first != GL_NO_ERROR) return fl_fail(FL_E_GL, "GL: %s failed with error 0x%04x", what, first);
    return FL_OK;
}

static fl_status compile(const char *name, GLenum type, const char *src, GLuint *out)
{
    if (!src) return fl_fail(FL_E_GL, "GL: shader %s has no source", name);
    GLuint s = flgl.CreateShader(type);
    flgl.ShaderSource(s, 1, &src, NULL);
    flgl.CompileShader(s);
    GLint ok = 0;
    flgl.GetShaderiv(s, GL_COMPILE_STATUS, &ok);
    if (!ok) {
        char log[2048] = {0};
        flgl.GetShaderInfoLog(s, sizeof log - 1, NULL, log);
        flgl.DeleteShader(s);
        return fl_fail(FL_E_GL, "GL: shader %s does not compile: %s", name, log);
    }
    *out = s;
    return fl_gl_check(name);
}

fl_status fl_gl_program(const char *name, const char *vert_src, const char *frag_src,
                        const char *const *feedback, int feedback_count, GLuint *out)
{
    GLuint vs = 0, fs = 0;
    fl_status st = compile(name, GL_VERTEX_SHADER, vert_src, &vs);
    if (st) return st;
    if (frag_src && (st = compile(name, GL_FRAGMENT_SHADER, frag_src, &fs))) {
        flgl.DeleteShader(vs);
        return st;
    }
    GLuint p = flgl.CreateProgram();
    flgl.AttachShader(p, vs);
    if (fs) flgl.AttachShader(p, fs);
    if (feedback_count > 0) flgl.TransformFeedbackVaryings(p, feedback_count, feedback, GL_INTERLEAVED_ATTRIBS);
    flgl.LinkProgram(p);
    flgl.DeleteShader(vs);
    if (fs) flgl.DeleteShader(fs);
    GLint ok = 0;
    flgl.GetProgramiv(p, GL_LINK_STATUS, &ok);
    if (!ok) {
        char log[2048] = {0};
        flgl.GetProgramInfoLog(p, sizeof log - 1, NULL, log);
        flgl.DeleteProgram(p);
        return fl_fail(FL_E_GL, "GL: program %s does not link: %s", name, log);
    }
    *out = p;
    return fl_gl_check(name);
}

size_t fl_gl_format_bytes(GLenum ifmt)
{
    switch (ifmt) {
    case GL_RGBA32F: return 16;
    case GL_RGBA16F: return 8;
    case GL_R32F: return 4;
    case GL_RG32F: return 8;
    case GL_RG16F: return 4;
    case GL_RGBA8: case GL_SRGB8_ALPHA8: return 4;
    case GL_DEPTH_COMPONENT24: case GL_DEPTH_COMPONENT32F: return 4;
    default: return 4;
    }
}

fl_status fl_gl_texture_2d(GLenum ifmt, int w, int h, GLenum fmt, GLenum type, const void *data,
                           int linear, GLuint *out)
{
    GLuint t = 0;
    flgl.GenTextures(1, &t);
    flgl.BindTexture(GL_TEXTURE_2D, t);
    flgl.PixelStorei(GL_UNPACK_ALIGNMENT, 1);
    flgl.TexImage2D(GL_TEXTURE_2D, 0, (GLint)ifmt, w, h, 0, fmt, type, data);
    GLint filt = linear ? GL_LINEAR : GL_NEAREST;
    flgl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, filt);
    flgl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, filt);
    flgl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
    flgl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
    flgl.BindTexture(GL_TEXTURE_2D, 0);
    fl_status st = fl_gl_check("texture upload");
    if (st) {
        flgl.DeleteTextures(1, &t);
        return st;
    }
    *out = t;
    return FL_OK;
}

fl_status fl_gl_fbo(GLuint color_tex, GLuint *out)
{
    GLuint f = 0;
    flgl.GenFramebuffers(1, &f);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, f);
    flgl.FramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, color_tex, 0);
    GLenum s = flgl.CheckFramebufferStatus(GL_FRAMEBUFFER);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    if (s != GL_FRAMEBUFFER_COMPLETE) {
        flgl.DeleteFramebuffers(1, &f);
        return fl_fail(FL_E_GL, "GL: framebuffer incomplete (0x%04x)", s);
    }
    *out = f;
    return fl_gl_check("framebuffer");
}

fl_status fl_gl_read_rgba32f(GLuint tex, int w, int h, float *out)
{
    GLuint f = 0;
    fl_status st = fl_gl_fbo(tex, &f);
    if (st) return st;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, f);
    flgl.ReadBuffer(GL_COLOR_ATTACHMENT0);
    flgl.PixelStorei(GL_PACK_ALIGNMENT, 4);
    flgl.ReadPixels(0, 0, w, h, GL_RGBA, GL_FLOAT, out);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    flgl.DeleteFramebuffers(1, &f);
    return fl_gl_check("read back texture");
}

fl_status fl_gl_quad_draw(void)
{
    if (!quad_vao) flgl.GenVertexArrays(1, &quad_vao);
    flgl.BindVertexArray(quad_vao);
    flgl.DrawArrays(GL_TRIANGLES, 0, 3);   /* one triangle covering the viewport (quad.vert) */
    flgl.BindVertexArray(0);
    return fl_gl_check("full-screen pass");
}

fl_status fl_gl_pass_begin(GLuint prog, GLuint out_tex, int w, int h, int units, const GLuint *tex,
                           const char *const *names, GLuint *fbo)
{
    fl_status st = fl_gl_fbo(out_tex, fbo);
    if (st) return st;
    flgl.BindFramebuffer(GL_FRAMEBUFFER, *fbo);
    flgl.Viewport(0, 0, w, h);
    flgl.Disable(GL_DEPTH_TEST);
    flgl.Disable(GL_BLEND);
    flgl.UseProgram(prog);
    for (int i = 0; i < units; i++) {
        flgl.ActiveTexture(GL_TEXTURE0 + (GLenum)i);
        flgl.BindTexture(GL_TEXTURE_2D, tex[i]);
        flgl.Uniform1i(flgl.GetUniformLocation(prog, names[i]), i);
    }
    return FL_OK;
}

fl_status fl_gl_pass_end(int units, GLuint fbo, fl_status st, const char *pass)
{
    for (int i = units - 1; i >= 0; i--) {
        flgl.ActiveTexture(GL_TEXTURE0 + (GLenum)i);
        flgl.BindTexture(GL_TEXTURE_2D, 0);
    }
    flgl.UseProgram(0);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, 0);
    flgl.DeleteFramebuffers(1, &fbo);
    return st ? st : fl_gl_check(pass);
}

void fl_gl_quad_release(void)
{
    if (quad_vao && flgl.loaded) flgl.DeleteVertexArrays(1, &quad_vao);
    quad_vao = 0;
}

fl_status fl_gl_cached(fl_gl_cached_program *p, const char *name, const char *vert_file, const char *frag_file)
{
    return fl_gl_cached_variant(p, name, vert_file, frag_file, NULL);   /* fl_shader.c: #include expanded */
}

fl_status fl_gl_texture_rgba8_mipmapped(int w, int h, const uint8_t *rgba, const char *what, GLuint *out)
{
    flgl.GenTextures(1, out);
    flgl.BindTexture(GL_TEXTURE_2D, *out);
    flgl.PixelStorei(GL_UNPACK_ALIGNMENT, 1);
    flgl.TexImage2D(GL_TEXTURE_2D, 0, GL_RGBA8, w, h, 0, GL_RGBA, GL_UNSIGNED_BYTE, rgba);
    flgl.GenerateMipmap(GL_TEXTURE_2D);
    flgl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_LINEAR_MIPMAP_LINEAR);
    flgl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_LINEAR);
    flgl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
    flgl.TexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
    flgl.BindTexture(GL_TEXTURE_2D, 0);
    return fl_gl_check(what);
}
