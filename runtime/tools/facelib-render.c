/* facelib-render: one frame of a package's displaced face, rendered by the skin passes.
 *
 *   facelib-render PACKAGE (--weights NAME=W[,NAME=W…] | --expression NAME) [--sim-steps N]
 *                  [--size WxH] [--backend osmesa|egl|cpu] [--yaw DEG] [--lod N] [--half]
 *                  [--quality 0..3] [--camera YAW,PITCH,DIST] [--light X,Y,Z]
 *                  [--debug wrinkles|irradiance|shadow|normals] --out frame.png [--dump-map final.exr]
 *
 * --quality: 0 colour + normals, 1 + normal map and wrinkles, 2 + shadows, 3 + subsurface
 * scattering (default). --camera: degrees around and above the face, DIST × the distance
 * that frames it (default 0,0,1; --yaw DEG = --camera DEG,0,1). --light: the key light's
 * direction in the camera's frame (x right, y up, z toward the camera; default -0.5,0.6,1).
 * --backend cpu runs every animation and simulation stage on its CPU reference and only
 * draws through GL (OSMesa). --sim-steps N starts the skin at rest on the neutral face,
 * switches to the expression and simulates N frames of 1/60 s (0 = no simulation).
 * Exit codes: 0 ok, 1 failure while rendering, 2 usage or unreadable package. */
#define _POSIX_C_SOURCE 200809L
#include "facelib.h"
#include "fl_tool_exr.h"

#include <stb/stb_image_write.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static int usage(const char *msg)
{
    if (msg) fprintf(stderr, "facelib-render: %s\n", msg);
    fprintf(stderr, "usage: facelib-render PACKAGE (--weights NAME=W[,NAME=W...] | --expression NAME)\n"
                    "       [--sim-steps N] [--size WxH] [--backend osmesa|egl|cpu] [--yaw DEG] [--lod N]\n"
                    "       [--half] [--quality 0..3] [--camera YAW,PITCH,DIST] [--light X,Y,Z]\n"
                    "       [--debug wrinkles|irradiance|shadow|normals] --out frame.png [--dump-map final.exr]\n");
    return 2;
}

/* Write beside the destination and rename into place: never a half-written file. */
static int tmp_name(char *buf, size_t n, const char *path) { return snprintf(buf, n, "%s.tmp%ld", path, (long)getpid()) >= (int)n; }
static int write_atomic_png(const char *path, int w, int h, const uint8_t *rgba)
{
    char tmp[4200];
    if (tmp_name(tmp, sizeof tmp, path) || !stbi_write_png(tmp, w, h, 4, rgba, w * 4)) return -1;
    if (rename(tmp, path)) { remove(tmp); return -1; }
    return 0;
}
static int write_atomic_exr(const char *path, int w, int h, const float *rgba)
{
    char tmp[4200];
    if (tmp_name(tmp, sizeof tmp, path) || fl_tool_write_exr(tmp, w, h, rgba)) return -1;
    if (rename(tmp, path)) { remove(tmp); return -1; }
    return 0;
}

static int fail(fl_status st, int code)
{
    const char *msg = fl_last_error();
    fprintf(stderr, "facelib-render: %s\n", msg[0] ? msg : fl_status_name(st));
    return code;
}

int main(int argc, char **argv)
{
    const char *pkg_dir = NULL, *weights = NULL, *expression = NULL, *out = NULL, *dump = NULL, *backend = "osmesa";
    int w = 512, h = 512, sim_steps = 0, lod = 0, half = 0;
    float yaw = 0.0f, pitch = 0.0f, dist = 1.0f, light[3] = {-0.5f, 0.6f, 1.0f};
    fl_render_options ro;
    fl_render_default_options(&ro);
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) { usage(NULL); return 0; }
        else if (!strcmp(a, "--half")) half = 1;
        else if (a[0] == '-' && a[1] == '-' && !v) return usage("missing value after an option");
        else if (!strcmp(a, "--weights")) weights = v, i++;
        else if (!strcmp(a, "--expression")) expression = v, i++;
        else if (!strcmp(a, "--out")) out = v, i++;
        else if (!strcmp(a, "--dump-map")) dump = v, i++;
        else if (!strcmp(a, "--backend")) backend = v, i++;
        else if (!strcmp(a, "--sim-steps")) { char *e; sim_steps = (int)strtol(v, &e, 10); if (*e || sim_steps < 0 || sim_steps > 100000) return usage("--sim-steps needs 0..100000"); i++; }
        else if (!strcmp(a, "--lod")) { char *e; lod = (int)strtol(v, &e, 10); if (*e || lod < 0) return usage("--lod needs a level"); i++; }
        else if (!strcmp(a, "--yaw")) { char *e; yaw = strtof(v, &e); if (*e) return usage("--yaw needs degrees"); i++; }
        else if (!strcmp(a, "--quality")) { char *e; ro.quality = (int)strtol(v, &e, 10); if (*e || ro.quality < 0 || ro.quality > 3) return usage("--quality needs 0..3"); i++; }
        else if (!strcmp(a, "--camera")) {
            if (sscanf(v, "%f,%f,%f", &yaw, &pitch, &dist) != 3 || !(dist > 0.0f) || pitch < -89.0f || pitch > 89.0f)
                return usage("--camera needs YAW,PITCH,DIST (degrees, degrees in -89..89, DIST > 0)");
            i++;
        } else if (!strcmp(a, "--light")) {
            if (sscanf(v, "%f,%f,%f", &light[0], &light[1], &light[2]) != 3 ||
                light[0] * light[0] + light[1] * light[1] + light[2] * light[2] < 1e-12f)
                return usage("--light needs X,Y,Z, not all zero");
            i++;
        } else if (!strcmp(a, "--debug")) {
            static const char *const views[] = {"none", "wrinkles", "irradiance", "shadow", "normals"};
            int k = 0;
            while (k < 5 && strcmp(v, views[k])) k++;
            if (k == 5) return usage("--debug needs wrinkles, irradiance, shadow or normals");
            ro.debug = (fl_debug_view)k, i++;
        } else if (!strcmp(a, "--size")) {
            if (sscanf(v, "%dx%d", &w, &h) != 2 || w < 1 || h < 1 || w > 8192 || h > 8192) return usage("--size needs WxH, 1..8192");
            i++;
        } else if (a[0] == '-') return usage("unknown option");
        else if (!pkg_dir) pkg_dir = a;
        else return usage("more than one package given");
    }
    if (!pkg_dir) return usage("no package given");
    if (!out) return usage("--out is required");
    if (weights && expression) return usage("give --weights or --expression, not both");
    int backends = !strcmp(backend, "osmesa") || !strcmp(backend, "cpu") ? FL_GL_OSMESA
                 : !strcmp(backend, "egl")                             ? FL_GL_EGL : 0;
    if (!backends) return usage("--backend must be osmesa, egl or cpu");

    fl_package *pkg = NULL;
    fl_status st = fl_package_load(pkg_dir, &pkg);
    if (st) return fail(st, 2);
    fl_gl_context *ctx = NULL;
    if ((st = fl_gl_context_create(backends, w, h, &ctx))) { fl_package_free(pkg); return fail(st, 1); }
    fl_face_options opt = {0};
    opt.cpu = !strcmp(backend, "cpu");
    opt.simulate = sim_steps > 0;
    opt.half = half;
    fl_face *face = NULL;
    int code = 0;
    float *wts = NULL, *map = NULL;
    uint8_t *rgba = NULL;
    if ((st = fl_face_create(pkg, &opt, &face)) || (st = fl_face_set_render(face, &ro))) { code = fail(st, 1); goto done; }
    int n = fl_face_weight_count(face);
    wts = calloc((size_t)n + 1, sizeof(float));
    if (!wts) { code = fail(FL_E_NOMEM, 1); goto done; }
    if (weights) st = fl_face_parse_weights(face, weights, wts);
    else if (expression) st = fl_face_expression_weights(face, expression, wts);
    if (st) { code = fail(st, 2); goto done; }
    if (sim_steps > 0) {   /* at rest on neutral, then the expression as a step change */
        float *zero = calloc((size_t)n + 1, sizeof(float));
        st = zero ? fl_face_set_weights(face, zero) : FL_E_NOMEM;
        free(zero);
        if (!st) st = fl_face_update(face, 0.0f);
    }
    if (!st) st = fl_face_set_weights(face, wts);
    if (!st) st = fl_face_set_lod(face, lod);
    if (!st) st = fl_face_update(face, sim_steps > 0 ? 1.0f / 60.0f : 0.0f);
    for (int s = 1; s < sim_steps && !st; s++) st = fl_face_update(face, 1.0f / 60.0f);
    if (st) { code = fail(st, 1); goto done; }
    fl_view view;
    fl_view_orbit(pkg, w, h, yaw, pitch, dist, light, &view);
    if ((st = fl_gl_context_bind_target(ctx))) { code = fail(st, 1); goto done; }
    /* clear to a neutral backdrop; the face draws with depth testing */
    fl_gl_clear(0.18f, 0.19f, 0.21f);
    if ((st = fl_face_draw(face, &view))) { code = fail(st, 1); goto done; }
    rgba = malloc((size_t)w * (size_t)h * 4);
    if (!rgba || (st = fl_gl_context_read_rgba(ctx, rgba))) { code = fail(rgba ? st : FL_E_NOMEM, 1); goto done; }
    if (write_atomic_png(out, w, h, rgba)) { fprintf(stderr, "facelib-render: cannot write %s\n", out); code = 1; goto done; }
    if (dump) {
        int mw, mh;
        fl_package_map_size(pkg, &mw, &mh);
        map = malloc((size_t)mw * (size_t)mh * 16);
        if (!map || (st = fl_face_read_map(face, map))) { code = fail(map ? st : FL_E_NOMEM, 1); goto done; }
        if (write_atomic_exr(dump, mw, mh, map)) { fprintf(stderr, "facelib-render: cannot write %s\n", dump); code = 1; goto done; }
    }
    printf("%s: %s, %s backend, %dx%d -> %s%s%s\n", fl_package_name(pkg), fl_gl_context_description(ctx), backend, w, h,
           out, dump ? ", map -> " : "", dump ? dump : "");
done:
    free(wts), free(map), free(rgba);
    fl_face_destroy(face);
    fl_gl_context_destroy(ctx);
    fl_package_free(pkg);
    return code;
}
