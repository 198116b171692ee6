/* fl_face.c: the face object. Holds one package's maps, geometry and colour on the GPU (or
 * the CPU reference path's arrays), runs the stages per update and draws the result:
 *   keys --interp--> E  (or weights --compose--> E)  --skin sim--> D  --displace--> draw. */
#include "fl_pass.h"
#include "fl_threads.h"
#include "fl_parts.h"
#include "fl_gaze_lids.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define FL_FACE_MAX_KEYS 64
#define FL_SIM_MAX_FRAME 0.1f   /* the documented frame Δt range ends at 1/10 s */

typedef struct face_lod {
    GLuint vao, vbo, vbo_cpu, ibo;   /* vbo: every attribute; vbo_cpu: CPU-displaced pos + normal */
    GLuint verts_tex, ring_tex;      /* displace.vert's vertex table and rings */
    uint32_t nv, ni;
    fl_displace_rings rings;         /* each vertex's ring of triangles (the displaced normal) */
    fl_draw_range *ranges;           /* a model's own parts: triangles grouped by material (NULL = all skin) */
    uint32_t *indices;               /* the IBO's contents, in its order (fl_frame.indices: the CPU rasters, tables) */
    int range_count;
    float *eye_side;                 /* own eyeballs: 1 right, 2 left, 0 not (fl_eye_turn.c); NULL = none */
} face_lod;

struct fl_face {
    fl_package *pkg;
    fl_face_options opt;
    int w, h, n, lod_count, lod;
    GLenum target_fmt;
    /* GL path */
    GLuint maps_array, chart_tex, E_tex, sim_tex[3], key_tex[FL_FACE_MAX_KEYS];
    int *layers, *regions;
    /* CPU path */
    const float **map_px;
    float *chart, *E, *Dbuf[3], *key_px[FL_FACE_MAX_KEYS], *disp_pos, *disp_nrm, *ring_sum;
    int sim_cur;                     /* index of D in sim_tex / Dbuf; D_prev = cur+2, next = cur+1 (mod 3) */
    int sim_live;                    /* D has been seeded from E */
    unsigned displaced_gen;          /* a new number per CPU displacement (fl_frame.displaced_gen) */
    /* map_max: largest A·|RGB| of each map (sets the sim's safety clamp) */
    float *map_max, *key_w[FL_FACE_MAX_KEYS], interp_c[4];
    float interp_t1;                 /* time of key K1 at the last interpolation */
    int interp_idx[4], sim_substeps;   /* sub-steps of the last simulated frame */
    /* CPU path at real-time cost (issue 7): sparse half-float maps, tiled sleeping sim, threads */
    fl_threads *pool;
    fl_sparse_maps *sparse;
    fl_sim_grid *grid;
    float sim_tol;                   /* a tile at rest within this (model units) sleeps */
    int E_changed;                   /* E differs from the last simulated frame's */
    GLuint color_tex;
    face_lod lods[FL_MAX_LODS];
    /* animation state */
    float *weights, key_t[FL_FACE_MAX_KEYS], time;
    int key_count, dirty, displaced_lod;   /* displaced_lod: CPU vertex buffer is current for this lod (-1: the map moved) */
    int composed;                    /* E is the composition of `weights` (a track's E is not) */
    fl_stats_acc stats;
    fl_render *render;               /* the render passes (fl_pass.h) */
    struct fl_player *player;        /* track playback state (fl_track.c), NULL until fl_face_play */
    float texel_spacing;             /* model units per map texel (the wrinkle factor's scale) */
    fl_face_parts parts;             /* eyes, teeth, tongue, cavity (fl_parts.c) */
    fl_gaze_lids lids;               /* the lid shapes the gaze adds (fl_gaze_lids.c) */
    float *lid_weights;              /* the weights plus those, as composed */
};

static fl_status new_texture(fl_face *f, GLenum fmt, int w, int h, GLenum pfmt, const void *data, int linear, GLuint *out)
{
    fl_status st = fl_gl_texture_2d(fmt, w, h, pfmt, GL_FLOAT, data, linear, out);
    if (!st) f->stats.gpu_bytes += (size_t)w * (size_t)h * fl_gl_format_bytes(fmt), f->stats.textures++;
    return st;
}

static float *new_floats(fl_face *f, size_t n)
{
    float *p = calloc(n, sizeof(float));
    if (p) f->stats.cpu_bytes += n * sizeof(float);
    return p;
}

static GLuint new_buffer(fl_face *f, GLenum target, size_t bytes, const void *data, GLenum usage)
{
    GLuint b = 0;
    flgl.GenBuffers(1, &b);
    flgl.BindBuffer(target, b);
    flgl.BufferData(target, (GLsizeiptr)bytes, data, usage);
    f->stats.gpu_bytes += bytes, f->stats.buffers++;
    return b;
}

/* A model's own parts (geometry.materials, lod's _MATERIAL): the triangles sorted by their
 * first vertex's material into one index range each, drawn with that part's material. */
static uint32_t *material_ranges(const fl_package *pkg, const fl_mesh_view *m, fl_draw_range **ranges, int *count)
{
    uint32_t nt = m->index_count / 3, per[FL_MAX_MATERIALS] = {0}, at[FL_MAX_MATERIALS];
    uint32_t *out = malloc((size_t)m->index_count * 4 + 4);
    *ranges = calloc(FL_MAX_MATERIALS, sizeof **ranges);
    if (!out || !*ranges) { free(out), free(*ranges), *ranges = NULL; return NULL; }
    for (uint32_t t = 0; t < nt; t++) per[(int)m->material[m->indices[3 * t]]]++;
    int n = 0;
    for (int k = 0, first = 0; k < FL_MAX_MATERIALS; k++) {
        at[k] = (uint32_t)first / 3;   /* in triangles */
        if (!per[k]) continue;
        fl_draw_range *r = &(*ranges)[n++];
        float colour[3];
        fl_part_material kind = fl_package_material(pkg, k, NULL, NULL, colour);
        r->first = (uint32_t)first, r->count = 3 * per[k], r->hidden = kind == FL_MAT_HIDDEN;
        fl_part_composition_material(kind, colour, &r->material);
        first += (int)(3 * per[k]);
    }
    for (uint32_t t = 0; t < nt; t++) {
        int k = (int)m->material[m->indices[3 * t]];
        memcpy(out + 3 * at[k], m->indices + 3 * t, 12), at[k]++;
    }
    *count = n;
    return out;
}

/* first, count, group and the rest normal per vertex, 3 corners per entry */
static size_t rings_bytes(const fl_displace_rings *r)
{
    return ((size_t)r->vertex_count * 6 + (size_t)r->entry_count * 3) * 4;
}

/* One VBO holds each attribute in its own block; the CPU path's pos+normal live apart. */
static fl_status upload_lod(fl_face *f, int i)
{
    fl_mesh_view m;
    fl_status st = fl_package_lod(f->pkg, i, &m);
    if (st) return st;
    face_lod *L = &f->lods[i];
    L->nv = m.vertex_count, L->ni = m.index_count;
    if ((st = fl_displace_rings_build(&m, &L->rings))) return st;
    f->stats.cpu_bytes += rings_bytes(&L->rings);
    float *ring = malloc((size_t)m.vertex_count * 8);
    if (!ring) return fl_fail(FL_E_NOMEM, "fl_face_create: out of memory (lod %d)", i);
    for (uint32_t v = 0; v < m.vertex_count; v++) ring[2 * v] = (float)L->rings.first[v], ring[2 * v + 1] = (float)L->rings.count[v];
    if ((st = fl_eye_turn_sides(f->pkg, &m, &L->eye_side))) { free(ring); return st; }
    struct { const float *data; int comps; } attr[9] = {   /* locations 0–8 (displace.vert) */
        {m.positions, 3}, {m.normals, 3}, {m.tangents, 4}, {m.uv0, 2}, {m.deform_uv, 2}, {m.deform, 1},
        {ring, 2}, {m.tangents_uv0, 4}, {L->eye_side, 1}};
    int n_attr = L->eye_side ? 9 : 8;   /* without own eyes a_eye reads 0 */
    size_t total = 0;
    for (int a = 0; a < n_attr; a++) total += (size_t)attr[a].comps * m.vertex_count * sizeof(float);
    flgl.GenVertexArrays(1, &L->vao);
    flgl.BindVertexArray(L->vao);
    L->vbo = new_buffer(f, GL_ARRAY_BUFFER, total, NULL, GL_STATIC_DRAW);
    size_t off = 0;
    for (int a = 0; a < n_attr; a++) {
        size_t bytes = (size_t)attr[a].comps * m.vertex_count * sizeof(float);
        flgl.BufferSubData(GL_ARRAY_BUFFER, (GLintptr)off, (GLsizeiptr)bytes, attr[a].data);
        flgl.VertexAttribPointer((GLuint)a, attr[a].comps, GL_FLOAT, GL_FALSE, 0, (const void *)off);
        flgl.EnableVertexAttribArray((GLuint)a);
        off += bytes;
    }
    free(ring);
    if (!f->opt.cpu && (st = fl_displace_gl_tables(&m, &L->rings, &L->verts_tex, &L->ring_tex, &f->stats.gpu_bytes)))
        return st;
    if (!f->opt.cpu) f->stats.textures += 2;
    if (f->opt.cpu) {   /* locations 0 and 1 come from the CPU-displaced buffer instead */
        size_t bytes = (size_t)m.vertex_count * 3 * sizeof(float);
        L->vbo_cpu = new_buffer(f, GL_ARRAY_BUFFER, 2 * bytes, NULL, GL_DYNAMIC_DRAW);
        flgl.BufferSubData(GL_ARRAY_BUFFER, 0, (GLsizeiptr)bytes, m.positions);
        flgl.BufferSubData(GL_ARRAY_BUFFER, (GLintptr)bytes, (GLsizeiptr)bytes, m.normals);
        flgl.VertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 0, (const void *)0);
        flgl.VertexAttribPointer(1, 3, GL_FLOAT, GL_FALSE, 0, (const void *)bytes);
    }
    uint32_t *sorted = m.material ? material_ranges(f->pkg, &m, &L->ranges, &L->range_count) : NULL;
    if (m.material && !sorted) return fl_fail(FL_E_NOMEM, "fl_face_create: out of memory (lod %d materials)", i);
    L->indices = sorted ? sorted : malloc((size_t)m.index_count * 4 + 4);
    if (!L->indices) return fl_fail(FL_E_NOMEM, "fl_face_create: out of memory (lod %d indices)", i);
    if (!sorted) memcpy(L->indices, m.indices, (size_t)m.index_count * 4);
    f->stats.cpu_bytes += (size_t)m.index_count * 4;
    L->ibo = new_buffer(f, GL_ELEMENT_ARRAY_BUFFER, (size_t)m.index_count * 4, L->indices, GL_STATIC_DRAW);
    flgl.BindVertexArray(0);
    flgl.BindBuffer(GL_ARRAY_BUFFER, 0);
    flgl.BindBuffer(GL_ELEMENT_ARRAY_BUFFER, 0);
    return fl_gl_check("upload geometry");
}

/* Half a texel's spacing on the mesh: the median of |edge| / |edge in texels| (lod 0). */
static float half_texel_spacing(const fl_face *f)
{
    const face_lod *L = &f->lods[0];
    fl_mesh_view m;
    if (fl_package_lod(f->pkg, 0, &m) || !L->nv) return 0.05f;
    enum { SAMPLES = 2048 };
    float len[SAMPLES];
    size_t k = 0, step = L->nv / SAMPLES + 1;
    for (uint32_t v = 0; v < L->nv && k < SAMPLES; v += (uint32_t)step) {
        if (!L->rings.count[v]) continue;
        const uint32_t *t = L->rings.tri + 3 * L->rings.first[v];   /* one edge of the vertex's ring */
        const float *pa = m.positions + 3 * t[1], *pc = m.positions + 3 * t[0];
        const float e[3] = {pa[0] - pc[0], pa[1] - pc[1], pa[2] - pc[2]}, *uv = m.deform_uv + 2 * t[1], *u0 = m.deform_uv + 2 * t[0];
        float du = (uv[0] - u0[0]) * (float)f->w, dv = (uv[1] - u0[1]) * (float)f->h;
        float texels = sqrtf(du * du + dv * dv), model = sqrtf(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
        if (texels > 1e-6f && model > 0.0f) len[k++] = model / texels;
    }
    if (!k) return 0.05f;
    for (size_t i = 1; i < k; i++) {   /* insertion sort of a small sample */
        float x = len[i];
        size_t j = i;
        while (j > 0 && len[j - 1] > x) len[j] = len[j - 1], j--;
        len[j] = x;
    }
    return 0.5f * len[k / 2];
}

static fl_status setup_maps(fl_face *f)
{
    size_t texels = (size_t)f->w * (size_t)f->h;
    float *cov = calloc(texels, sizeof(float));
    f->chart = new_floats(f, texels);
    f->layers = calloc((size_t)f->n + 1, sizeof(int));
    f->regions = calloc((size_t)f->n * 4 + 4, sizeof(int));
    f->map_px = calloc((size_t)f->n + 1, sizeof(*f->map_px));
    f->map_max = calloc((size_t)f->n + 1, sizeof(float));
    if (!cov || !f->chart || !f->layers || !f->regions || !f->map_px || !f->map_max) {
        free(cov);
        return fl_fail(FL_E_NOMEM, "fl_face_create: out of memory");
    }
    for (int i = 0; i < f->n; i++) {
        fl_map_info info;
        fl_status st = fl_package_map_info(f->pkg, i, &info);
        if (st) { free(cov); return st; }
        memcpy(f->regions + 4 * i, info.region, sizeof info.region);
        f->layers[i] = i;
        f->map_px[i] = fl_package_map_pixels(f->pkg, i);
        if (!f->map_px[i]) { free(cov); return fl_fail(FL_E_ARGUMENT, "fl_face_create: map %s has no pixels (released?)", info.name); }
        float most = 0.0f;
        for (size_t t = 0; t < texels; t++) {
            const float *q = f->map_px[i] + 4 * t;
            if (q[3] > 0.0f) cov[t] = 1.0f;
            float len = q[3] * sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
            if (len > most) most = len;
        }
        f->map_max[i] = most;
    }
    /* Charts = connected texels that some map covers; springs stay inside one. */
    fl_sim_chart_ids(f->w, f->h, cov, f->chart);
    free(cov);
    if (f->opt.cpu) {
        fl_status st = fl_sparse_maps_for_face(f->pkg, f->w, f->h, f->n, f->map_px, f->regions, f->opt.compose_quantised, &f->sparse);
        if (!st) st = fl_sim_grid_create(f->w, f->h, f->chart, &f->grid);
        if (st) return st;
        f->stats.cpu_bytes += fl_sparse_maps_bytes(f->sparse) + fl_sim_grid_bytes(f->grid);
        f->E = new_floats(f, texels * 4);
        for (int k = 0; k < 3; k++) f->Dbuf[k] = new_floats(f, texels * 4);
        if (!f->E || !f->Dbuf[0] || !f->Dbuf[1] || !f->Dbuf[2]) return fl_fail(FL_E_NOMEM, "fl_face_create: out of memory");
        return FL_OK;
    }
    GLenum mfmt = fl_package_map_is_half(f->pkg) ? GL_RGBA16F : GL_RGBA32F;   /* lossless for the file's precision */
    flgl.GenTextures(1, &f->maps_array);
    flgl.BindTexture(GL_TEXTURE_2D_ARRAY, f->maps_array);
    flgl.TexImage3D(GL_TEXTURE_2D_ARRAY, 0, (GLint)mfmt, f->w, f->h, f->n > 0 ? f->n : 1, 0, GL_RGBA, GL_FLOAT, NULL);
    for (int i = 0; i < f->n; i++)
        flgl.TexSubImage3D(GL_TEXTURE_2D_ARRAY, 0, 0, 0, i, f->w, f->h, 1, GL_RGBA, GL_FLOAT, f->map_px[i]);
    flgl.TexParameteri(GL_TEXTURE_2D_ARRAY, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
    flgl.TexParameteri(GL_TEXTURE_2D_ARRAY, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
    flgl.BindTexture(GL_TEXTURE_2D_ARRAY, 0);
    f->stats.gpu_bytes += texels * (size_t)(f->n > 0 ? f->n : 1) * fl_gl_format_bytes(mfmt), f->stats.textures++;
    fl_status st = fl_gl_check("upload maps");
    if (!st) st = fl_gl_texture_2d(GL_R32F, f->w, f->h, GL_RED, GL_FLOAT, f->chart, 0, &f->chart_tex);
    if (!st) f->stats.gpu_bytes += texels * 4, f->stats.textures++;
    if (!st) st = new_texture(f, f->target_fmt, f->w, f->h, GL_RGBA, NULL, 0, &f->E_tex);
    for (int k = 0; k < 3 && !st; k++) st = new_texture(f, f->target_fmt, f->w, f->h, GL_RGBA, NULL, 0, &f->sim_tex[k]);
    return st;
}

static fl_status upload_color(fl_face *f)
{
    int w = 0, h = 0;
    const uint8_t *rgba = NULL;
    static const uint8_t grey[4] = {200, 170, 150, 255};
    if (fl_package_texture(f->pkg, "color", &w, &h, &rgba) || !rgba) w = h = 1, rgba = grey;
    fl_status st = fl_gl_texture_rgba8_mipmapped(w, h, rgba, "upload colour texture", &f->color_tex);
    if (!st) f->stats.gpu_bytes += (size_t)w * (size_t)h * 4 * 4 / 3, f->stats.textures++;   /* with mip levels */
    return st;
}

fl_status fl_face_create(fl_package *pkg, const fl_face_options *opt, fl_face **out)
{
    if (!pkg || !out) return fl_fail(FL_E_ARGUMENT, "fl_face_create: NULL argument");
    *out = NULL;
    if (!flgl.loaded) return fl_fail(FL_E_CONTEXT, "fl_face_create: no GL context is current (fl_gl_context_create)");
    fl_face *f = calloc(1, sizeof *f);
    if (!f) return fl_fail(FL_E_NOMEM, "fl_face_create: out of memory");
    if (opt) f->opt = *opt;
    if (!f->opt.interp) f->opt.interp = FL_INTERP_HERMITE;
    if (f->opt.sim.mass <= 0.0f) {
        float mm = f->opt.sim.max_move;
        fl_sim_default_params(&f->opt.sim);
        f->opt.sim.max_move = mm;
    }
    f->stats.running = -1;
    f->pkg = pkg;
    f->n = fl_package_map_count(pkg);
    fl_package_map_size(pkg, &f->w, &f->h);
    f->lod_count = fl_package_lod_count(pkg);
    f->target_fmt = f->opt.half ? GL_RGBA16F : GL_RGBA32F;
    f->displaced_lod = -1;
    f->weights = new_floats(f, (size_t)f->n + 1);
    f->lid_weights = new_floats(f, (size_t)f->n + 1);
    fl_status st = f->weights && f->lid_weights ? FL_OK : fl_fail(FL_E_NOMEM, "fl_face_create: out of memory");
    for (int i = 0; i < f->lod_count && !st; i++) st = upload_lod(f, i);
    if (!st) st = setup_maps(f);
    if (!st) st = upload_color(f);
    if (!st) st = fl_render_create(pkg, f->color_tex, &f->render);
    if (!st) fl_face_parts_init(&f->parts, pkg), fl_gaze_lids_init(&f->lids, pkg);
    if (st) {
        fl_face_destroy(f);
        return st;
    }
    /* The sub-steps keep every mode stable (fl_sim_substeps), so the clamp is a safety net
     * against non-finite or absurd input only: twice the largest |E| weights in [0, 1] make.
     * (It used to be half a texel, kept idle by up to 32 extra sub-steps a frame: issue 7.) */
    f->texel_spacing = 2.0f * half_texel_spacing(f);
    f->sim_tol = 1e-4f * half_texel_spacing(f);
    if (f->opt.sim.max_move <= 0.0f) {
        double most = 0.0;
        for (int i = 0; i < f->n; i++) most += f->map_max[i];
        f->opt.sim.max_move = most > 0.0 ? (float)(2.0 * most) : 2.0f * half_texel_spacing(f);
    }
    if (f->opt.cpu) {
        if ((st = fl_threads_create(f->opt.threads > 0 ? f->opt.threads : 0, &f->pool))) {
            fl_face_destroy(f);
            return st;
        }
        if (!f->opt.keep_pixels) {   /* the sparse copy is all the CPU path reads from now on */
            fl_package_release_pixels(pkg);
            free(f->map_px);
            f->map_px = NULL;
        }
        size_t most = 0;   /* one vertex buffer for whichever LOD is drawn */
        for (int i = 0; i < f->lod_count; i++) most = f->lods[i].nv > most ? f->lods[i].nv : most;
        f->disp_pos = new_floats(f, most * 3);
        f->disp_nrm = new_floats(f, most * 3);
        f->ring_sum = new_floats(f, most * 4);   /* the displacement's ring sums (a ring per vertex at most) */
        if (!f->disp_pos || !f->disp_nrm || !f->ring_sum) {
            fl_face_destroy(f);
            return fl_fail(FL_E_NOMEM, "fl_face_create: out of memory (vertex buffer)");
        }
    } else {
        /* The GPU holds the chart ids and the neighbour attributes; only the CPU path reads them. */
        size_t texels = (size_t)f->w * (size_t)f->h;
        free(f->chart), f->chart = NULL, f->stats.cpu_bytes -= texels * sizeof(float);
        for (int i = 0; i < f->lod_count; i++) {
            face_lod *L = &f->lods[i];
            f->stats.cpu_bytes -= rings_bytes(&L->rings);
            fl_displace_rings_free(&L->rings);
        }
        if (!f->opt.keep_pixels) {
            /* The GPU holds maps and textures now; the library keeps no system-memory copy. */
            fl_package_release_pixels(pkg);
            free(f->map_px);
            f->map_px = NULL;
        }
    }
    f->dirty = 1;
    *out = f;
    return FL_OK;
}

void fl_face_destroy(fl_face *f)
{
    if (!f) return;
    if (flgl.loaded) {
        GLuint t[6] = {f->maps_array, f->chart_tex, f->E_tex, f->sim_tex[0], f->sim_tex[1], f->sim_tex[2]};
        flgl.DeleteTextures(6, t);
        flgl.DeleteTextures(1, &f->color_tex);
        for (int k = 0; k < f->key_count; k++) flgl.DeleteTextures(1, &f->key_tex[k]);
        for (int i = 0; i < f->lod_count; i++) {
            face_lod *L = &f->lods[i];
            GLuint b[3] = {L->vbo, L->vbo_cpu, L->ibo}, t[2] = {L->verts_tex, L->ring_tex};
            flgl.DeleteBuffers(3, b);
            flgl.DeleteTextures(2, t);
            if (L->vao) flgl.DeleteVertexArrays(1, &L->vao);
        }
        fl_render_destroy(f->render);
        fl_stats_release(&f->stats);
    }
    for (int i = 0; i < f->lod_count; i++)
        fl_displace_rings_free(&f->lods[i].rings), free(f->lods[i].ranges), free(f->lods[i].indices), free(f->lods[i].eye_side);
    for (int k = 0; k < f->key_count; k++) free(f->key_px[k]), free(f->key_w[k]);
    free(f->map_max);
    fl_threads_destroy(f->pool), fl_sparse_maps_free(f->sparse), fl_sim_grid_free(f->grid);
    for (int k = 0; k < 3; k++) free(f->Dbuf[k]);
    free(f->E), free(f->chart), free(f->disp_pos), free(f->disp_nrm), free(f->ring_sum);
    free(f->layers), free(f->regions), free(f->map_px), free(f->weights), free(f->lid_weights);
    fl_player_free(f->player);
    free(f);
}

int fl_face_weight_count(const fl_face *f) { return f ? f->n : 0; }

/* ---- names ------------------------------------------------------------------------------ */
fl_status fl_face_expression_weights(const fl_face *f, const char *name, float *weights)
{
    if (!f || !name || !weights) return fl_fail(FL_E_ARGUMENT, "fl_face_expression_weights: NULL argument");
    int e = fl_package_find_expression(f->pkg, name);
    if (e < 0) return fl_fail(FL_E_NAME, "no expression named '%s' in package %s", name, fl_package_name(f->pkg));
    memcpy(weights, fl_package_expression_weights(f->pkg, e), sizeof(float) * (size_t)f->n);
    return FL_OK;
}

static fl_status add_named(const fl_face *f, const char *name, float w, float *weights)
{
    int m = fl_package_find_map(f->pkg, name);
    if (m >= 0) {
        weights[m] += w;
        return FL_OK;
    }
    int e = fl_package_find_expression(f->pkg, name);
    if (e < 0) return fl_fail(FL_E_NAME, "'%s' is neither a map nor an expression of package %s", name, fl_package_name(f->pkg));
    const float *ew = fl_package_expression_weights(f->pkg, e);
    for (int i = 0; i < f->n; i++) weights[i] += w * ew[i];
    return FL_OK;
}

fl_status fl_face_parse_weights(const fl_face *f, const char *spec, float *weights)
{
    if (!f || !spec || !weights) return fl_fail(FL_E_ARGUMENT, "fl_face_parse_weights: NULL argument");
    memset(weights, 0, sizeof(float) * (size_t)f->n);
    const char *p = spec;
    while (*p) {
        const char *end = strchr(p, ',');
        size_t len = end ? (size_t)(end - p) : strlen(p);
        char item[300];
        if (len >= sizeof item) return fl_fail(FL_E_ARGUMENT, "weights: item too long in '%s'", spec);
        memcpy(item, p, len);
        item[len] = '\0';
        char *eq = strchr(item, '=');
        float w = 1.0f;
        if (eq) {
            char *rest = NULL;
            *eq = '\0';
            w = strtof(eq + 1, &rest);
            if (rest == eq + 1 || *rest || !isfinite(w)) return fl_fail(FL_E_ARGUMENT, "weights: '%s' is not a number", eq + 1);
        }
        if (item[0]) {
            fl_status st = add_named(f, item, w, weights);
            if (st) return st;
        }
        if (!end) break;
        p = end + 1;
    }
    return FL_OK;
}

fl_status fl_face_set_weights(fl_face *f, const float *weights)
{
    if (!f || !weights) return fl_fail(FL_E_ARGUMENT, "fl_face_set_weights: NULL argument");
    if (f->key_count || !f->composed || memcmp(f->weights, weights, sizeof(float) * (size_t)f->n)) f->dirty = 1;   /* (same: E is) */
    memcpy(f->weights, weights, sizeof(float) * (size_t)f->n);
    for (int k = 0; k < f->key_count; k++) {
        if (flgl.loaded && f->key_tex[k]) flgl.DeleteTextures(1, &f->key_tex[k]), f->stats.gpu_bytes -= (size_t)f->w * (size_t)f->h * fl_gl_format_bytes(f->target_fmt), f->stats.textures--;
        if (f->key_px[k]) free(f->key_px[k]), f->stats.cpu_bytes -= (size_t)f->w * (size_t)f->h * 16;
        free(f->key_w[k]);
        f->key_tex[k] = 0, f->key_px[k] = NULL, f->key_w[k] = NULL;
    }
    f->key_count = 0;
    return FL_OK;
}

fl_status fl_face_set_weight(fl_face *f, const char *name, float w)
{
    if (!f || !name) return fl_fail(FL_E_ARGUMENT, "fl_face_set_weight: NULL argument");
    int m = fl_package_find_map(f->pkg, name);
    if (m < 0) return fl_fail(FL_E_NAME, "no map named '%s' in package %s", name, fl_package_name(f->pkg));
    float *copy = malloc(sizeof(float) * ((size_t)f->n + 1));
    if (!copy) return fl_fail(FL_E_NOMEM, "fl_face_set_weight: out of memory");
    memcpy(copy, f->weights, sizeof(float) * (size_t)f->n);
    copy[m] = w;
    fl_status st = fl_face_set_weights(f, copy);
    free(copy);
    return st;
}

/* ---- stages ----------------------------------------------------------------------------- */
static fl_status compose_into(fl_face *f, const float *weights, GLuint tex, float *px)
{
    if (fl_gaze_lids_apply(&f->lids, (const float(*)[2])f->parts.gaze, f->n, weights, f->lid_weights))
        weights = f->lid_weights;
    fl_stats_begin(&f->stats, FL_STAGE_COMPOSE, !f->opt.cpu);
    fl_status st = FL_OK;
    if (f->opt.cpu) fl_compose_sparse(f->sparse, weights, f->pool, px);   /* = fl_compose_cpu, tiles only */
    else st = fl_compose_gl(f->maps_array, f->w, f->h, f->n, f->layers, f->regions, weights, tex);
    fl_stats_end(&f->stats);
    return st;
}

fl_status fl_face_key(fl_face *f, float t, const float *weights)
{
    if (!f || !weights) return fl_fail(FL_E_ARGUMENT, "fl_face_key: NULL argument");
    if (f->key_count > 0 && !(t > f->key_t[f->key_count - 1]))
        return fl_fail(FL_E_ARGUMENT, "fl_face_key: key times must increase (%g after %g)", t, f->key_t[f->key_count - 1]);
    if (f->key_count == FL_FACE_MAX_KEYS)
        return fl_fail(FL_E_ARGUMENT, "fl_face_key: more than %d pending keys", FL_FACE_MAX_KEYS);
    int k = f->key_count;
    fl_status st;
    f->key_w[k] = malloc(sizeof(float) * ((size_t)f->n + 1));
    if (!f->key_w[k]) return fl_fail(FL_E_NOMEM, "fl_face_key: out of memory");
    memcpy(f->key_w[k], weights, sizeof(float) * (size_t)f->n);
    if (f->opt.cpu) {
        f->key_px[k] = new_floats(f, (size_t)f->w * (size_t)f->h * 4);
        if (!f->key_px[k]) return fl_fail(FL_E_NOMEM, "fl_face_key: out of memory");
        st = compose_into(f, weights, 0, f->key_px[k]);
    } else {
        st = new_texture(f, f->target_fmt, f->w, f->h, GL_RGBA, NULL, 0, &f->key_tex[k]);
        if (!st) st = compose_into(f, weights, f->key_tex[k], NULL);
    }
    if (st) {
        free(f->key_w[k]), f->key_w[k] = NULL;
        return st;
    }
    f->key_t[k] = t;
    f->key_count++;
    return FL_OK;
}

static void drop_first_key(fl_face *f)
{
    if (f->key_tex[0]) flgl.DeleteTextures(1, &f->key_tex[0]), f->stats.gpu_bytes -= (size_t)f->w * (size_t)f->h * fl_gl_format_bytes(f->target_fmt), f->stats.textures--;
    if (f->key_px[0]) free(f->key_px[0]), f->stats.cpu_bytes -= (size_t)f->w * (size_t)f->h * 16;
    memmove(f->key_tex, f->key_tex + 1, sizeof(GLuint) * (size_t)(f->key_count - 1));
    free(f->key_w[0]);
    memmove(f->key_px, f->key_px + 1, sizeof(float *) * (size_t)(f->key_count - 1));
    memmove(f->key_w, f->key_w + 1, sizeof(float *) * (size_t)(f->key_count - 1));
    memmove(f->key_t, f->key_t + 1, sizeof(float) * (size_t)(f->key_count - 1));
    f->key_count--;
    f->key_tex[f->key_count] = 0, f->key_px[f->key_count] = NULL, f->key_w[f->key_count] = NULL;
}

static fl_status interpolate(fl_face *f)
{
    /* Keys no longer needed (two behind the current interval) are dropped. */
    while (f->key_count > 2 && f->key_t[2] <= f->time) drop_first_key(f);
    int i1 = 0;
    while (i1 + 1 < f->key_count && f->key_t[i1 + 1] <= f->time) i1++;
    int i2 = i1 + 1 < f->key_count ? i1 + 1 : i1;
    int i0 = i1 > 0 ? i1 - 1 : i1, i3 = i2 + 1 < f->key_count ? i2 + 1 : i2;
    float kt[4] = {f->key_t[i0], f->key_t[i1], f->key_t[i2], f->key_t[i3]}, c[4];
    fl_interp_coefficients(f->opt.interp, kt, f->time, c);
    int idx[4] = {i0, i1, i2, i3};
    /* A held key (s clamped at 1) gives the same E again: the sleeping skin need not look. */
    if (memcmp(f->interp_c, c, sizeof c) || memcmp(f->interp_idx, idx, sizeof idx) || f->key_t[i1] != f->interp_t1)
        f->E_changed = 1;
    f->interp_t1 = f->key_t[i1];
    memcpy(f->interp_c, c, sizeof c), memcpy(f->interp_idx, idx, sizeof idx);
    fl_stats_begin(&f->stats, FL_STAGE_INTERP, !f->opt.cpu);
    fl_status st = FL_OK;
    if (f->opt.cpu) {
        const float *keys[4];
        for (int k = 0; k < 4; k++) keys[k] = f->key_px[idx[k]];
        fl_interp_sparse(f->sparse, keys, c, f->pool, f->E);   /* = fl_interp_cpu on the tiles maps touch */
    } else {
        unsigned keys[4];
        for (int k = 0; k < 4; k++) keys[k] = f->key_tex[idx[k]];
        st = fl_interp_gl(f->w, f->h, keys, c, f->E_tex);
    }
    fl_stats_end(&f->stats);
    return st;
}

static fl_status copy_map(fl_face *f, GLuint from, GLuint to)
{
    const unsigned keys[4] = {from, from, from, from};
    const float c[4] = {0, 1, 0, 0};
    return fl_interp_gl(f->w, f->h, keys, c, to);
}

static fl_status simulate(fl_face *f, float dt)
{
    size_t bytes = (size_t)f->w * (size_t)f->h * 16;
    fl_status st = FL_OK;
    if (!f->sim_live) {   /* start at rest on the current expression */
        for (int k = 0; k < 3 && !st; k++) {
            if (f->opt.cpu) memcpy(f->Dbuf[k], f->E, bytes);
            else st = copy_map(f, f->E_tex, f->sim_tex[k]);
        }
        if (f->grid) fl_sim_grid_wake(f->grid, NULL, NULL);
        f->sim_cur = 0, f->displaced_lod = -1;
        f->sim_live = 1;
    } else if (f->E_changed && f->grid) {
        fl_sim_grid_wake(f->grid, f->E, f->Dbuf[f->sim_cur]);   /* sleeping tiles hold D = E: wake where E moved */
    }
    f->E_changed = 0;
    /* A jump in time (a paused application, a seek) is simulated as one long frame at most. */
    if (dt > FL_SIM_MAX_FRAME) dt = FL_SIM_MAX_FRAME;
    /* Sub-steps for stability only (1 at 60 Hz with the defaults: the pull is integrated in closed form). */
    int n = fl_sim_substeps(&f->opt.sim, dt);
    float h = dt > 0.0f ? dt / (float)n : 0.0f;
    if (h <= 0.0f) return st;
    f->sim_substeps = n;
    fl_stats_begin(&f->stats, FL_STAGE_SIM, !f->opt.cpu);
    for (int s = 0; s < n && !st; s++) {
        int cur = f->sim_cur, next = (cur + 1) % 3, prev = (cur + 2) % 3;
        if (f->opt.cpu)
            f->displaced_lod = fl_sim_grid_step(f->grid, &f->opt.sim, h, f->sim_tol, f->E, f->Dbuf[cur], f->Dbuf[prev], f->Dbuf[next], f->pool) ? -1 : f->displaced_lod;
        else
            st = fl_sim_step_gl(f->w, f->h, &f->opt.sim, h, f->chart_tex, f->E_tex, f->sim_tex[cur], f->sim_tex[prev],
                                f->sim_tex[next]);
        f->sim_cur = next;   /* old prev becomes the next target: three buffers rotate */
    }
    fl_stats_end(&f->stats);
    return st;
}

static fl_status update(fl_face *f, float dt);
static float jaw_weight(const fl_face *f);
static GLuint final_tex(const fl_face *f) { return f->opt.simulate && f->sim_live ? f->sim_tex[f->sim_cur] : f->E_tex; }
static const float *final_px(const fl_face *f) { return f->opt.simulate && f->sim_live ? f->Dbuf[f->sim_cur] : f->E; }

static fl_status displace_cpu(fl_face *f)
{
    fl_mesh_view m;
    fl_status st = fl_package_lod(f->pkg, f->lod, &m);
    if (st) return st;
    face_lod *L = &f->lods[f->lod];
    fl_stats_begin(&f->stats, FL_STAGE_DISPLACE, 0);
    fl_displace_cpu_threads(&m, &L->rings, f->w, f->h, final_px(f), f->disp_pos, f->disp_nrm, f->ring_sum, f->pool);
    float turn[32];
    if (fl_face_parts_eye_turns(&f->parts, turn)) fl_eye_turn_cpu(L->nv, L->eye_side, turn, f->disp_pos, f->disp_nrm);
    size_t bytes = (size_t)L->nv * 3 * sizeof(float);
    flgl.BindBuffer(GL_ARRAY_BUFFER, L->vbo_cpu);
    flgl.BufferSubData(GL_ARRAY_BUFFER, 0, (GLsizeiptr)bytes, f->disp_pos);
    flgl.BufferSubData(GL_ARRAY_BUFFER, (GLintptr)bytes, (GLsizeiptr)bytes, f->disp_nrm);
    flgl.BindBuffer(GL_ARRAY_BUFFER, 0);
    fl_stats_end(&f->stats);
    f->displaced_lod = f->lod, f->displaced_gen = f->displaced_gen + 1 ? f->displaced_gen + 1 : 1;
    return fl_gl_check("upload displaced vertices");
}

fl_status fl_face_update(fl_face *f, float dt)
{
    if (!f || !(dt >= 0.0f) || !isfinite(dt)) return fl_fail(FL_E_ARGUMENT, "fl_face_update: bad face or dt");
    /* The texture-space passes draw into their own targets; the application's framebuffer
     * and viewport come back as they were. */
    GLint fbo = 0, vp[4] = {0, 0, 0, 0};
    flgl.GetIntegerv(GL_DRAW_FRAMEBUFFER_BINDING, &fbo);
    flgl.GetIntegerv(GL_VIEWPORT, vp);
    fl_status st = update(f, dt);
    flgl.BindFramebuffer(GL_FRAMEBUFFER, (GLuint)fbo);
    flgl.Viewport(vp[0], vp[1], vp[2], vp[3]);
    return st;
}

static fl_status update(fl_face *f, float dt)
{
    f->time += dt;
    fl_status st = FL_OK;
    if (f->key_count > 0) st = interpolate(f), f->displaced_lod = -1, f->composed = 0;
    else if (f->dirty) st = compose_into(f, f->weights, f->E_tex, f->E), f->E_changed = 1, f->displaced_lod = -1, f->composed = !st;
    f->dirty = 0;
    if (!st && f->opt.simulate) st = simulate(f, dt);   /* (a step that moved D: displaced_lod = -1) */
    if (!st && f->opt.cpu && f->displaced_lod != f->lod) st = displace_cpu(f);   /* the map held: the vertices did */
    return st;
}

/* ---- track playback (fl_track.c writes E itself, from key maps it composes here) -------- */
fl_face_private fl_face_internals(fl_face *f)
{
    fl_face_private p = {f->pkg, f->w, f->h, f->n, f->opt.cpu, f->target_fmt, f->E_tex, f->E, &f->stats, &f->player};
    return p;
}

fl_status fl_face_compose_key(fl_face *f, const float *weights, unsigned tex, float *px)
{
    return compose_into(f, weights, tex, px);
}

fl_status fl_face_advance_played(fl_face *f, float dt, const float *weights_now)
{
    fl_status st = fl_face_set_weights(f, weights_now);   /* drops keys; the weights drive the sim's sub-steps */
    f->dirty = 0, f->composed = 0;                        /* E is already written */
    f->E_changed = 1;                                     /* sleeping skin tiles look where it moved */
    if (!st && f->opt.simulate) st = simulate(f, dt);
    if (!st && f->opt.cpu) st = displace_cpu(f);
    return st;
}

fl_status fl_face_reset_sim(fl_face *f)
{
    if (!f) return fl_fail(FL_E_ARGUMENT, "fl_face_reset_sim: NULL face");
    f->sim_live = 0, f->displaced_lod = -1;   /* the map is E until the next update */
    return FL_OK;
}

fl_status fl_face_draw(fl_face *f, const fl_view *view)
{
    if (!f || !view) return fl_fail(FL_E_ARGUMENT, "fl_face_draw: NULL argument");
    if (f->dirty && f->key_count == 0) {   /* weights set but never updated: compose now */
        fl_status st = fl_face_update(f, 0.0f);
        if (st) return st;
    }
    if (f->opt.cpu && f->displaced_lod != f->lod) {
        fl_status st = displace_cpu(f);
        if (st) return st;
    }
    face_lod *L = &f->lods[f->lod];
    fl_frame fr = {0};
    fr.view = view, fr.vao = L->vao, fr.index_count = L->ni, fr.vertex_count = L->nv, fr.lod = f->lod;
    fr.map_tex = final_tex(f), fr.cpu_displaced = f->opt.cpu;
    fr.verts_tex = L->verts_tex, fr.ring_tex = L->ring_tex, fr.chart_tex = f->chart_tex;
    fr.displaced_vbo = f->opt.cpu ? L->vbo_cpu : 0, fr.ibo = L->ibo, fr.indices = L->indices;
    fr.displaced_px = f->opt.cpu ? f->disp_pos : NULL, fr.displaced_nrm = f->opt.cpu ? f->disp_nrm : NULL, fr.pool = f->pool;
    fr.displaced_gen = f->opt.cpu ? f->displaced_gen : 0;
    fr.map_px = f->opt.cpu ? final_px(f) : NULL, fr.chart_px = f->opt.cpu ? f->chart : NULL;
    fr.texel_spacing = f->texel_spacing;
    float mats[16 * FL_MAX_PARTS];
    fr.part_count = fl_face_parts_matrices(&f->parts, jaw_weight(f), mats);
    fr.part_matrices = mats;
    float turn[32];
    fr.eye_turn = L->eye_side && fl_face_parts_eye_turns(&f->parts, turn) ? turn : NULL;
    fr.ranges = L->ranges, fr.range_count = L->range_count;
    return fl_render_draw(f->render, &fr, &f->stats);   /* each pass times itself */
}

fl_status fl_face_set_render(fl_face *f, const fl_render_options *o)
{
    if (!f) return fl_fail(FL_E_ARGUMENT, "fl_face_set_render: NULL face");
    return fl_render_set_options(f->render, o);
}

/* ---- parts: forwarded to fl_parts.c -------------------------------------------------------- */
static float jaw_weight(const fl_face *f)
{
    fl_jaw jaw;
    fl_package_jaw(f->pkg, &jaw);
    if (!jaw.has) return 0.0f;
    if (f->key_count == 0) return f->weights[jaw.map];   /* held weights (tracks set them too) */
    float w = 0.0f;                                       /* the key blend's, as interpolated last */
    for (int k = 0; k < 4; k++) w += f->interp_c[k] * f->key_w[f->interp_idx[k]][jaw.map];
    return w;
}

/* A new gaze moves the own eyeballs (the CPU path's vertex buffer is stale) and the lids
 * (the held weights are composed again). */
static fl_status gaze_moved(fl_face *f, const float was[2][2], fl_status st)
{
    if (!st && memcmp(was, f->parts.gaze, sizeof f->parts.gaze))
        f->displaced_lod = -1, f->dirty |= fl_gaze_lids_active(&f->lids);
    return st;
}

fl_status fl_face_set_gaze(fl_face *f, int eye, float yaw, float pitch)
{
    if (!f) return fl_fail(FL_E_ARGUMENT, "fl_face_set_gaze: NULL face");
    float was[2][2];
    memcpy(was, f->parts.gaze, sizeof was);
    return gaze_moved(f, was, fl_face_parts_gaze(&f->parts, eye, yaw, pitch));
}

fl_status fl_face_look_at(fl_face *f, const float p[3])
{
    if (!f || !p) return fl_fail(FL_E_ARGUMENT, "fl_face_look_at: NULL argument");
    float was[2][2];
    memcpy(was, f->parts.gaze, sizeof was);
    return gaze_moved(f, was, fl_face_parts_look_at(&f->parts, p));
}

fl_status fl_face_part_matrix(fl_face *f, int part, float out[16])
{
    if (!f || !out) return fl_fail(FL_E_ARGUMENT, "fl_face_part_matrix: NULL argument");
    return fl_face_parts_matrix(&f->parts, part, jaw_weight(f), out);
}

void fl_face_set_parts(fl_face *f, int on)
{
    if (f) f->parts.off = !on;
}

void fl_face_set_lids_follow_gaze(fl_face *f, int on)
{
    if (f && f->lids.on != !!on) f->lids.on = !!on, f->dirty = 1;
}

fl_status fl_face_set_lod(fl_face *f, int lod)
{
    if (!f || lod < 0 || lod >= f->lod_count)
        return fl_fail(FL_E_ARGUMENT, "fl_face_set_lod: level %d outside 0..%d", lod, f ? f->lod_count - 1 : -1);
    f->lod = lod;
    return FL_OK;
}

fl_status fl_face_read_map(fl_face *f, float *rgba)
{
    if (!f || !rgba) return fl_fail(FL_E_ARGUMENT, "fl_face_read_map: NULL argument");
    if (f->dirty && f->key_count == 0) {
        fl_status st = fl_face_update(f, 0.0f);
        if (st) return st;
    }
    if (f->opt.cpu) {
        memcpy(rgba, final_px(f), (size_t)f->w * (size_t)f->h * 16);
        return FL_OK;
    }
    return fl_gl_read_rgba32f(final_tex(f), f->w, f->h, rgba);
}

fl_status fl_face_displaced(fl_face *f, float *pos, float *nrm)
{
    if (!f || !pos || !nrm) return fl_fail(FL_E_ARGUMENT, "fl_face_displaced: NULL argument");
    if (f->dirty && f->key_count == 0) {
        fl_status st = fl_face_update(f, 0.0f);
        if (st) return st;
    }
    face_lod *L = &f->lods[f->lod];
    if (f->opt.cpu) {
        if (f->displaced_lod != f->lod) {
            fl_status st = displace_cpu(f);
            if (st) return st;
        }
        memcpy(pos, f->disp_pos, (size_t)L->nv * 12);
        memcpy(nrm, f->disp_nrm, (size_t)L->nv * 12);
        return FL_OK;
    }
    float turn[32];
    const float *eyes = L->eye_side && fl_face_parts_eye_turns(&f->parts, turn) ? turn : NULL;
    return fl_displace_gl_feedback(
        &(fl_displace_gl){L->vao, final_tex(f), L->verts_tex, L->ring_tex, L->nv, L->ni, f->w, f->h, eyes}, pos, nrm);
}

void fl_face_stats(const fl_face *f, fl_stats *out)
{
    if (!out) return;
    if (!f) {
        memset(out, 0, sizeof *out);
        return;
    }
    fl_stats_export((fl_stats_acc *)&f->stats, out);   /* (reads the GL's timer results still in flight) */
    int t = 0;
    out->gpu_bytes += fl_render_gpu_bytes(f->render, &t), out->textures += t;
    out->cpu_bytes += fl_package_cpu_bytes(f->pkg) + fl_render_cpu_bytes(f->render);
}

void fl_face_stats_reset(fl_face *f)
{
    if (f) fl_stats_init(&f->stats);
}

void fl_face_view_default(const fl_face *f, int w, int h, float yaw_degrees, fl_view *out)
{
    fl_view_orbit(f->pkg, w, h, yaw_degrees, 0.0f, 1.0f, NULL, out);
}
