/* fl_gl.h: our own GL 3.3-core loader and small GL helpers (private to libfacelib).
 *
 * Entry points live in one table of prefixed pointers (flgl.GenTextures, …) filled through
 * the current context's GetProcAddress: libepoxy aborts under OSMesa, and libOSMesa exports
 * ~1300 unprefixed gl* symbols that would clash with our own. Every helper checks
 * glGetError and turns a failure into an fl_status naming the call. */
#ifndef FL_GL_H
#define FL_GL_H

#include "fl_internal.h"

#include <GL/glcorearb.h>

/* X(return type, name, parameters): one line per GL function we use. */
#define FL_GL_FUNCS(X)                                                                   \
    X(GLenum, GetError, (void))                                                          \
    X(const GLubyte *, GetString, (GLenum name))                                         \
    X(void, GetIntegerv, (GLenum pname, GLint *data))                                    \
    X(void, Enable, (GLenum cap))                                                        \
    X(void, Disable, (GLenum cap))                                                       \
    X(void, Viewport, (GLint x, GLint y, GLsizei w, GLsizei h))                          \
    X(void, Scissor, (GLint x, GLint y, GLsizei w, GLsizei h))                           \
    X(void, ClearColor, (GLfloat r, GLfloat g, GLfloat b, GLfloat a))                    \
    X(void, ClearDepth, (GLdouble d))                                                    \
    X(void, Clear, (GLbitfield mask))                                                    \
    X(void, BlendFunc, (GLenum s, GLenum d))                                             \
    X(void, BlendFuncSeparate, (GLenum sc, GLenum dc, GLenum sa, GLenum da))             \
    X(void, BlendEquationSeparate, (GLenum c, GLenum a))                                 \
    X(void, DepthFunc, (GLenum f))                                                       \
    X(void, ColorMask, (GLboolean r, GLboolean g, GLboolean b, GLboolean a))             \
    X(void, Finish, (void))                                                              \
    X(void, PixelStorei, (GLenum pname, GLint param))                                    \
    X(void, ReadPixels, (GLint x, GLint y, GLsizei w, GLsizei h, GLenum f, GLenum t, void *p)) \
    X(void, ReadBuffer, (GLenum src))                                                    \
    X(void, DrawBuffers, (GLsizei n, const GLenum *bufs))                                \
    X(void, GenTextures, (GLsizei n, GLuint *t))                                         \
    X(void, DeleteTextures, (GLsizei n, const GLuint *t))                                \
    X(void, BindTexture, (GLenum target, GLuint t))                                      \
    X(void, ActiveTexture, (GLenum unit))                                                \
    X(void, TexImage2D, (GLenum target, GLint level, GLint ifmt, GLsizei w, GLsizei h, GLint border, GLenum f, GLenum t, const void *p)) \
    X(void, TexImage3D, (GLenum target, GLint level, GLint ifmt, GLsizei w, GLsizei h, GLsizei d, GLint border, GLenum f, GLenum t, const void *p)) \
    X(void, TexSubImage2D, (GLenum target, GLint level, GLint x, GLint y, GLsizei w, GLsizei h, GLenum f, GLenum t, const void *p)) \
    X(void, TexSubImage3D, (GLenum target, GLint level, GLint x, GLint y, GLint z, GLsizei w, GLsizei h, GLsizei d, GLenum f, GLenum t, const void *p)) \
    X(void, TexParameteri, (GLenum target, GLenum pname, GLint param))                   \
    X(void, GenerateMipmap, (GLenum target))                                             \
    X(void, GenFramebuffers, (GLsizei n, GLuint *f))                                     \
    X(void, DeleteFramebuffers, (GLsizei n, const GLuint *f))                            \
    X(void, BindFramebuffer, (GLenum target, GLuint f))                                  \
    X(void, FramebufferTexture2D, (GLenum target, GLenum att, GLenum textarget, GLuint t, GLint level)) \
    X(void, FramebufferRenderbuffer, (GLenum target, GLenum att, GLenum rbt, GLuint rb)) \
    X(GLenum, CheckFramebufferStatus, (GLenum target))                                   \
    X(void, GenRenderbuffers, (GLsizei n, GLuint *r))                                    \
    X(void, DeleteRenderbuffers, (GLsizei n, const GLuint *r))                           \
    X(void, BindRenderbuffer, (GLenum target, GLuint r))                                 \
    X(void, RenderbufferStorage, (GLenum target, GLenum ifmt, GLsizei w, GLsizei h))     \
    X(GLuint, CreateShader, (GLenum type))                                               \
    X(void, ShaderSource, (GLuint s, GLsizei n, const GLchar *const *src, const GLint *len)) \
    X(void, CompileShader, (GLuint s))                                                   \
    X(void, GetShaderiv, (GLuint s, GLenum pname, GLint *p))                             \
    X(void, GetShaderInfoLog, (GLuint s, GLsizei n, GLsizei *len, GLchar *log))          \
    X(void, DeleteShader, (GLuint s))                                                    \
    X(GLuint, CreateProgram, (void))                                                     \
    X(void, AttachShader, (GLuint p, GLuint s))                                          \
    X(void, BindAttribLocation, (GLuint p, GLuint idx, const GLchar *name))              \
    X(void, TransformFeedbackVaryings, (GLuint p, GLsizei n, const GLchar *const *v, GLenum mode)) \
    X(void, LinkProgram, (GLuint p))                                                     \
    X(void, GetProgramiv, (GLuint p, GLenum pname, GLint *v))                            \
    X(void, GetProgramInfoLog, (GLuint p, GLsizei n, GLsizei *len, GLchar *log))         \
    X(void, DeleteProgram, (GLuint p))                                                   \
    X(void, UseProgram, (GLuint p))                                                      \
    X(GLint, GetUniformLocation, (GLuint p, const GLchar *name))                         \
    X(void, Uniform1i, (GLint loc, GLint v))                                             \
    X(void, Uniform1ui, (GLint loc, GLuint v))                                           \
    X(void, TexBuffer, (GLenum target, GLenum ifmt, GLuint buffer))                      \
    X(void, DepthRange, (GLdouble n, GLdouble f))                                        \
    X(void, DepthMask, (GLboolean flag))                                                 \
    X(void, Uniform1iv, (GLint loc, GLsizei n, const GLint *v))                          \
    X(void, Uniform1f, (GLint loc, GLfloat v))                                           \
    X(void, Uniform1fv, (GLint loc, GLsizei n, const GLfloat *v))                        \
    X(void, Uniform4fv, (GLint loc, GLsizei n, const GLfloat *v))                        \
    X(void, Uniform2f, (GLint loc, GLfloat a, GLfloat b))                                \
    X(void, Uniform2i, (GLint loc, GLint a, GLint b))                                    \
    X(void, Uniform3f, (GLint loc, GLfloat a, GLfloat b, GLfloat c))                     \
    X(void, Uniform4f, (GLint loc, GLfloat a, GLfloat b, GLfloat c, GLfloat d))          \
    X(void, Uniform4iv, (GLint loc, GLsizei n, const GLint *v))                          \
    X(void, UniformMatrix4fv, (GLint loc, GLsizei n, GLboolean tr, const GLfloat *m))    \
    X(void, GenVertexArrays, (GLsizei n, GLuint *a))                                     \
    X(void, DeleteVertexArrays, (GLsizei n, const GLuint *a))                            \
    X(void, BindVertexArray, (GLuint a))                                                 \
    X(void, GenBuffers, (GLsizei n, GLuint *b))                                          \
    X(void, DeleteBuffers, (GLsizei n, const GLuint *b))                                 \
    X(void, BindBuffer, (GLenum target, GLuint b))                                       \
    X(void, BindBufferBase, (GLenum target, GLuint idx, GLuint b))                       \
    X(void, BufferData, (GLenum target, GLsizeiptr n, const void *d, GLenum usage))      \
    X(void, BufferSubData, (GLenum target, GLintptr off, GLsizeiptr n, const void *d))   \
    X(void, GetBufferSubData, (GLenum target, GLintptr off, GLsizeiptr n, void *d))      \
    X(void, VertexAttribPointer, (GLuint i, GLint n, GLenum t, GLboolean norm, GLsizei stride, const void *off)) \
    X(void, EnableVertexAttribArray, (GLuint i))                                         \
    X(void, DrawArrays, (GLenum mode, GLint first, GLsizei n))                           \
    X(void, DrawElements, (GLenum mode, GLsizei n, GLenum type, const void *off))        \
    X(void, BeginTransformFeedback, (GLenum mode))                                       \
    X(void, EndTransformFeedback, (void))                                                \
    X(void, GenQueries, (GLsizei n, GLuint *q))                                          \
    X(void, DeleteQueries, (GLsizei n, const GLuint *q))                                 \
    X(void, BeginQuery, (GLenum target, GLuint q))                                       \
    X(void, EndQuery, (GLenum target))                                                   \
    X(void, GetQueryObjectui64v, (GLuint q, GLenum pname, GLuint64 *v))                 \
    X(void, GetQueryObjectiv, (GLuint q, GLenum pname, GLint *v))                        \
    X(void, Flush, (void))                                                               \
    X(void *, MapBufferRange, (GLenum target, GLintptr off, GLsizeiptr n, GLbitfield access)) \
    X(GLboolean, UnmapBuffer, (GLenum target))                                           \
    X(void, GetFramebufferAttachmentParameteriv, (GLenum target, GLenum att, GLenum pname, GLint *v))

typedef struct fl_gl_table {
#define FL_GL_MEMBER(ret, name, args) ret(APIENTRY *name) args;
    FL_GL_FUNCS(FL_GL_MEMBER)
#undef FL_GL_MEMBER
    int loaded;             /* 1 once fl_gl_load succeeded */
} fl_gl_table;

extern fl_gl_table flgl;     /* the one table; valid for the context it was loaded from */

typedef void (*fl_gl_proc)(void);
typedef fl_gl_proc (*fl_gl_getproc)(const char *name);

/* Fill flgl through getproc (the current context's GetProcAddress); checks GL >= 3.3. */
fl_status fl_gl_load(fl_gl_getproc getproc);
/* FL_E_GL naming `what` if glGetError reports anything (drains every queued error). */
fl_status fl_gl_check(const char *what);

/* Small helpers, each checked. Formats: GL_RGBA32F / GL_RGBA16F / GL_R32F / GL_RGBA8. */
fl_status fl_gl_program(const char *name, const char *vert_src, const char *frag_src,
                        const char *const *feedback, int feedback_count, GLuint *out);
fl_status fl_gl_texture_2d(GLenum ifmt, int w, int h, GLenum fmt, GLenum type, const void *data,
                           int linear, GLuint *out);
fl_status fl_gl_texture_rgba8_mipmapped(int w, int h, const uint8_t *rgba, const char *what, GLuint *out); /* 8-bit picture, trilinear, clamp */
fl_status fl_gl_fbo(GLuint color_tex, GLuint *out);     /* FBO with one colour attachment, checked complete */
size_t fl_gl_format_bytes(GLenum ifmt);                 /* bytes per texel of an internal format */
/* Read a float RGBA texture back (w×h×4 floats, row 0 = texel row 0) through a temporary FBO. */
fl_status fl_gl_read_rgba32f(GLuint tex, int w, int h, float *out);

/* A program built once per context: fl_gl_epoch changes whenever a context goes away. */
extern unsigned fl_gl_epoch;
typedef struct fl_gl_cached_program { GLuint id; unsigned epoch; } fl_gl_cached_program;
fl_status fl_gl_cached(fl_gl_cached_program *p, const char *name, const char *vert_file, const char *frag_file);
/* fl_shader.c: a shader file with its `#include "NAME.glsl"` lines expanded (each file once)
 * and `defines` ("A\nB 2": one #define per line) inserted after #version; *out is malloc'ed. */
fl_status fl_shader_build(const char *file, const char *defines, char **out);
/* fl_gl_cached for a variant of the shaders (defines as above; NULL = none). */
fl_status fl_gl_cached_variant(fl_gl_cached_program *p, const char *name, const char *vert_file, const char *frag_file,
                               const char *defines);

/* One full-screen triangle pair, shared by the texture-space passes. */
fl_status fl_gl_quad_draw(void);
void fl_gl_quad_release(void);
/* End a texture-space pass: unbind 2D texture units 0..units-1, the program and the FBO,
 * delete the FBO; returns st if it failed, else the GL error state named after the pass. */
/* A texture-space pass into out_tex (w x h): a framebuffer (*fbo, for fl_gl_pass_end), no depth
 * test or blending, `prog` in use, and tex[i] bound to unit i as the sampler names[i]. */
fl_status fl_gl_pass_begin(GLuint prog, GLuint out_tex, int w, int h, int units, const GLuint *tex,
                           const char *const *names, GLuint *fbo);
fl_status fl_gl_pass_end(int units, GLuint fbo, fl_status st, const char *pass);
/* Embedded shader sources (generated from shaders/ at build time): NULL if unknown. */
const char *fl_shader_source(const char *file);

#endif /* FL_GL_H */

/* ---- GL contexts (fl_ctx_osmesa.c / fl_ctx_egl.c / fl_ctx_glfw.c) ---------------------- */
struct fl_gl_context {
    int backend;                /* FL_GL_OSMESA / FL_GL_EGL / FL_GL_GLFW */
    int w, h;
    void *native;               /* OSMesaContext / EGLContext / GLFWwindow* */
    void *display;              /* EGLDisplay */
    uint8_t *osmesa_buffer;     /* OSMesa's own colour buffer (we draw into FBOs anyway) */
    GLuint target_fbo, target_color, target_depth;   /* offscreen w×h RGBA8 + depth */
    GLuint read_pbo[2];         /* fl_gl_context_read_rgba_late's pixel buffers */
    int read_next, read_pending;   /* the buffer the next read starts in; whether the other holds one */
    char description[256];      /* "OSMesa: llvmpipe (LLVM 15, 256 bits), GL 4.5" */
};
fl_status fl_ctx_osmesa_create(fl_gl_context *c);
fl_status fl_ctx_osmesa_current(fl_gl_context *c);
void fl_ctx_osmesa_destroy(fl_gl_context *c);
fl_status fl_ctx_egl_create(fl_gl_context *c);
fl_status fl_ctx_egl_current(fl_gl_context *c);
void fl_ctx_egl_destroy(fl_gl_context *c);
fl_status fl_ctx_glfw_create(fl_gl_context *c);
fl_status fl_ctx_glfw_current(fl_gl_context *c);
void fl_ctx_glfw_destroy(fl_gl_context *c);
void fl_ctx_glfw_swap(fl_gl_context *c);
int fl_ctx_glfw_should_close(fl_gl_context *c);

/* ---- GL passes the face uses beyond the public stage API -------------------------------- */
typedef struct fl_displace_gl {
    GLuint vao, map_tex, verts_tex, ring_tex;   /* final map; vertex table and rings (fl_displace_gl_tables) */
    uint32_t vertex_count, index_count;
    int w, h;                                   /* map size */
    const float *eye_turn;                      /* own eyeballs' turns (fl_eye_turn.c), NULL = none */
} fl_displace_gl;
/* displace.vert's eye-turn uniforms (u_eye_on, u_eye_turn) on the current program prog. */
void fl_displace_gl_eye_turn(GLuint prog, const float *eye_turn);
/* displace.vert's vertex table (P, deform, duv, T, N: 4 texels a vertex) and ring entries
 * (corners c, a, b) as RGBA32F textures 1024 texels wide. */
fl_status fl_displace_gl_tables(const fl_mesh_view *m, const fl_displace_rings *r, GLuint *verts_tex, GLuint *ring_tex,
                                size_t *gpu_bytes);
/* Run displace.vert over every vertex and read back model-space positions and normals. */
fl_status fl_displace_gl_feedback(const fl_displace_gl *g, float *pos, float *nrm);

/* ---- stage timing and memory accounting (fl_stats.c) ------------------------------------ */
typedef struct fl_stage_acc {
    long count, gpu_count;
    double cpu_sum, cpu_min, cpu_max, gpu_sum, gpu_min, gpu_max;   /* ms */
    double proc_sum;                /* process CPU time, ms (issue 7: honest on a shared machine) */
} fl_stage_acc;
/* A GL stage's timer query is read when its result is there (polled at the stage's next begin,
 * waited for only when FL_STATS_LAG are in flight or the stats are exported), so no pass waits
 * for the GL: the CPU's next frame runs while the GL finishes this one (issue 7). */
enum { FL_STATS_LAG = 3 };
typedef struct fl_stats_acc {
    fl_stage_acc stage[FL_STAGE_COUNT];
    GLuint query[FL_STAGE_COUNT][FL_STATS_LAG];   /* GL_TIME_ELAPSED queries per stage (0 = none yet) */
    double query_begun[FL_STAGE_COUNT][FL_STATS_LAG];   /* CPU clock at the query's begin, ms */
    long query_seq[FL_STAGE_COUNT][FL_STATS_LAG];   /* > 0: ended, result not read yet (order of ending) */
    long seq;
    int running_query;              /* the running stage's query slot */
    double started;                 /* CPU clock at fl_stats_begin, ms */
    double started_proc;            /* process CPU time then, ms */
    int running, running_gl;        /* stage being timed, whether it has a GL query open */
    size_t gpu_bytes, cpu_bytes;
    int textures, buffers;
} fl_stats_acc;
void fl_stats_init(fl_stats_acc *a);
void fl_stats_begin(fl_stats_acc *a, fl_stage s, int gl);   /* gl: also a timer query */
void fl_stats_end(fl_stats_acc *a);                        /* ends the query; its result is read later */
void fl_stats_release(fl_stats_acc *a);                    /* delete the queries */
void fl_stats_export(fl_stats_acc *a, fl_stats *out);      /* waits for the results still in flight */
double fl_clock_ms(void);
