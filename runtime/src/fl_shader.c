/* fl_shader.c: GLSL snippets. A shader line `#include "NAME.glsl"` is replaced by that
 * embedded file (recursively, each file once per shader), and `defines` ("FL_TEXSPACE\nX 2")
 * become #define lines right after #version, so passes share shading functions
 * (shaders/NAME.glsl) and build variants of one shader. GLSL itself has no #include. */
#include "fl_gl.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct buf { char *s; size_t n, cap; } buf;

static int put(buf *b, const char *s, size_t n)
{
    if (b->n + n + 1 > b->cap) {
        size_t cap = (b->cap ? b->cap * 2 : 4096) + n;
        char *p = realloc(b->s, cap);
        if (!p) return -1;
        b->s = p, b->cap = cap;
    }
    memcpy(b->s + b->n, s, n);
    b->n += n;
    b->s[b->n] = 0;
    return 0;
}

#define FL_SHADER_MAX_FILES 32
typedef struct seen { char name[FL_SHADER_MAX_FILES][64]; int n; } seen;

static fl_status expand(buf *b, const char *file, seen *done, int depth)
{
    const char *src = fl_shader_source(file);
    if (!src) return fl_fail(FL_E_GL, "GL: shader file %s is not embedded (shaders/%s)", file, file);
    for (int i = 0; i < done->n; i++)
        if (!strcmp(done->name[i], file)) return FL_OK;   /* included already */
    if (done->n == FL_SHADER_MAX_FILES || depth > 8) return fl_fail(FL_E_GL, "GL: %s: too many nested #include", file);
    snprintf(done->name[done->n++], 64, "%s", file);
    for (const char *p = src; *p;) {
        const char *end = strchr(p, '\n');
        size_t len = end ? (size_t)(end - p) + 1 : strlen(p);
        const char *q = p;
        while (*q == ' ' || *q == '\t') q++;
        if (!strncmp(q, "#include", 8)) {
            const char *a = strchr(q, '"'), *z = a ? strchr(a + 1, '"') : NULL;
            if (!a || !z || z > p + len || z - a - 1 >= 64)
                return fl_fail(FL_E_GL, "GL: %s: malformed #include line", file);
            char name[64];
            memcpy(name, a + 1, (size_t)(z - a - 1));
            name[z - a - 1] = 0;
            if (!fl_shader_source(name)) return fl_fail(FL_E_GL, "GL: %s includes %s, which is not in shaders/", file, name);
            char line[96];
            snprintf(line, sizeof line, "// ---- %s\n", name);
            if (put(b, line, strlen(line))) return fl_fail(FL_E_NOMEM, "GL: out of memory expanding %s", file);
            fl_status st = expand(b, name, done, depth + 1);
            if (st) return st;
        } else if (put(b, p, len)) {
            return fl_fail(FL_E_NOMEM, "GL: out of memory expanding %s", file);
        }
        p += len;
    }
    if (b->n && b->s[b->n - 1] != '\n' && put(b, "\n", 1)) return fl_fail(FL_E_NOMEM, "GL: out of memory");
    return FL_OK;
}

fl_status fl_shader_build(const char *file, const char *defines, char **out)
{
    *out = NULL;
    buf body = {0}, all = {0};
    seen done;
    done.n = 0;
    fl_status st = expand(&body, file, &done, 0);
    if (st) { free(body.s); return st; }
    /* #version must stay the first line: defines go right after it. */
    const char *nl = strchr(body.s, '\n');
    size_t head = nl && !strncmp(body.s, "#version", 8) ? (size_t)(nl - body.s) + 1 : 0;
    int bad = put(&all, body.s, head);
    for (const char *d = defines; d && *d && !bad;) {
        const char *e = strchr(d, '\n');
        size_t len = e ? (size_t)(e - d) : strlen(d);
        bad = put(&all, "#define ", 8) || put(&all, d, len) || put(&all, "\n", 1);
        d += len + (e ? 1 : 0);
    }
    if (!bad) bad = put(&all, body.s + head, body.n - head);
    free(body.s);
    if (bad) { free(all.s); return fl_fail(FL_E_NOMEM, "GL: out of memory building %s", file); }
    *out = all.s;
    return FL_OK;
}

fl_status fl_gl_cached_variant(fl_gl_cached_program *p, const char *name, const char *vert_file, const char *frag_file,
                               const char *defines)
{
    if (p->id && p->epoch == fl_gl_epoch) return FL_OK;
    p->id = 0;
    char *vs = NULL, *fs = NULL;
    fl_status st = fl_shader_build(vert_file, defines, &vs);
    if (!st && frag_file) st = fl_shader_build(frag_file, defines, &fs);
    if (!st) st = fl_gl_program(name, vs, fs, NULL, 0, &p->id);
    free(vs), free(fs);
    if (!st) p->epoch = fl_gl_epoch;
    return st;
}
