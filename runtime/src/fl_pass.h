/* fl_pass.h: the render passes that draw a face (docs/DESIGN.md §4.5–4.9), private to
 * libfacelib.
 *
 * fl_face_draw runs a fixed list of passes in order (fl_render.c). Each pass is one .c file
 * (+ its shaders/NAME.{vert,frag,glsl}) that exports one `const fl_pass_ops`, owns its
 * programs, textures and framebuffers (made once in init, kept between frames, remade in
 * resize when a size changes) and publishes what later passes read through fl_frame. A
 * pass runs when it is enabled, the face's quality is at least its min_quality and the
 * caller did not skip its stage; each run is timed by fl_stats under its stage. A pass that
 * is skipped leaves its outputs 0 in fl_frame, and readers fall back (no shadow = lit, no
 * scatter = direct diffuse).
 *
 * Shading functions shared between passes live in shaders/NAME.glsl and are pulled in with
 * `#include "NAME.glsl"` (fl_shader.c); fl_pass_program builds variants with #defines.
 * To add a pass: write fl_pass_NAME.c with `const fl_pass_ops fl_pass_NAME = {...}`,
 * declare it below and put it in the list in fl_render.c. */
#ifndef FL_PASS_H
#define FL_PASS_H

#include "fl_gl.h"

/* The material a composition draw uses (issue 11 adds one per part: eyes, teeth, mouth). */
typedef struct fl_material {
    float albedo_tint[3];       /* multiplies the colour texture (1, 1, 1 for skin) */
    float roughness[2];         /* Beckmann m of the two specular lobes (skin: 0.25, 0.50) */
    float lobe_mix;             /* weight of the second lobe (skin: 0.25) */
    float specular;             /* specular intensity ρs (skin: 0.25, Kelemen/Szirmay-Kalos) */
    float f0;                   /* Fresnel reflectance at normal incidence (skin: 0.028) */
    int scatter;                /* 1: diffuse from the blurred irradiance when the scatter pass ran */
    float albedo_override[4];   /* issue 11: rgb (sRGB) replaces the colour texture by a; a = 0 for skin */
} fl_material;
/* One index range of the face drawn with one material (issue 11: a model's own parts). */
typedef struct fl_draw_range { uint32_t first, count; fl_material material; int hidden; } fl_draw_range;
/* The composition material of a model's own part (geometry.materials[i]; sRGB colour). */
void fl_part_composition_material(fl_part_material kind, const float colour[3], fl_material *out);
extern const fl_material fl_material_skin;

/* Everything a frame's passes share: the face's inputs, then each pass's outputs. */
typedef struct fl_frame {
    /* set once, at fl_render_create (the package's pixels are still there during init) */
    const fl_package *pkg;
    float mm_per_unit;          /* from the manifest's units (1 = 'unit': see fl_render_mm_per_unit) */
    float bounds[6];            /* lod 0, model units, grown by the largest displacement */
    int map_w, map_h;
    GLuint color_tex;           /* the face's colour texture (sRGB values in RGBA8) */
    struct parts_state *parts;  /* the parts pass's meshes (its init publishes them; NULL = none) */
    struct fl_raster_scratch *raster_scratch;   /* the CPU rasters' per-triangle arrays, shared (fl_visible_raster.c; NULL: each its own) */
    /* set per draw by the face */
    const fl_view *view;
    const fl_render_options *opt;
    GLuint vao, map_tex;        /* current LOD; map_tex = the final deformation map */
    uint32_t index_count, vertex_count;
    int lod, cpu_displaced;     /* cpu_displaced: positions/normals in the VAO are already moved */
    GLuint verts_tex, ring_tex; /* displace.vert's vertex table and rings (fl_displace_gl_tables) */
    GLuint displaced_vbo, ibo;  /* cpu_displaced: positions then normals (3 floats each); the indices */
    const uint32_t *indices;    /* the IBO's contents on the CPU, in its order (triangles grouped by material) */
    const float *displaced_px, *displaced_nrm;   /* cpu_displaced: the positions and normals in displaced_vbo, on the CPU (else NULL) */
    unsigned displaced_gen;     /* cpu_displaced: a new number each time they (and so the final map) may have moved (0: not known) */
    fl_threads *pool;           /* the face's worker threads (NULL: the caller alone) */
    GLuint chart_tex;           /* R32F chart id per map texel (the skin springs' charts) */
    const float *map_px, *chart_px;   /* CPU path: the final map (RGBA) and the chart ids; else NULL */
    float texel_spacing;        /* model units per map texel (median over lod 0's edges) */
    GLint target_fbo, viewport[4];   /* the application's framebuffer and viewport */
    const fl_material *material;     /* per composition draw (default fl_material_skin) */
    const float *part_matrices;      /* issue 11: each part's current matrix (16 floats), NULL = parts off */
    const float *eye_turn;           /* a model's own eyeballs: right, left turn (2 × 16), NULL = none */
    int part_count;
    const fl_draw_range *ranges;     /* issue 11: the composition draws these (NULL: all indices, fr->material) */
    int range_count;
    uint32_t first_index;            /* fl_pass_draw_face draws index_count indices from here */
    /* outputs of earlier passes (0 when that pass did not run this frame) */
    GLuint shadow_tex;          /* RG32F moments (depth, depth²) from the key light, blurred */
    float light_vp[16];         /* model → light clip space (column-major) */
    unsigned shadow_gen, irradiance_gen;   /* a new number each time the map / the irradiance is drawn (0: not known) */
    const float *shadow_px;     /* CPU path (llvmpipe): the blurred moments of shadow_box (x0, y0, x1, y1 inclusive), its rows side by side, RG; NULL: not on the CPU */
    int shadow_box[4];
    GLuint irradiance_tex;      /* texture space (deformation UV): RGB irradiance × shadow × √albedo, A coverage */
    GLuint stretch_tex;         /* texture space: mm per texel along u, v; B chart id; A coverage */
    GLuint coverage_depth;      /* texture space, 24-bit depth: < 1 where the surface is (the blur's early-z mask) */
    GLuint scatter_tex;         /* texture space: irradiance blurred by the skin profile, premultiplied by A */
    const float *irradiance_px, *stretch_px;   /* the C irradiance's (tex_w × tex_h RGBA, as the textures hold them), else NULL */
    int tex_w, tex_h;           /* size of the texture-space targets */
    /* the shading normal's inputs (skin_surface.glsl, issue 9 wt-9s): their passes fill them */
    GLuint normal_tex;          /* tangent-space normal map on TEXCOORD_0 (OpenGL +Y), 0 = none */
    GLuint wrinkle_compress_tex, wrinkle_stretch_tex;   /* wrinkle normal maps (deformation UV) */
    GLuint wrinkle_s_tex;       /* R32F compression s per deformation-map texel, this frame */
    const float *wrinkle_s_px;  /* the same on the CPU (map_w × map_h, row 0 = the texture's first row), else NULL */
    float wrinkle_gain;
    unsigned surface_flags;     /* which of the above are present (skin_surface.glsl decides) */
} fl_frame;

typedef struct fl_pass fl_pass;
typedef struct fl_pass_ops {
    const char *name;           /* "shadow", "irradiance", … (logs, errors) */
    fl_stage stage;             /* the fl_stats slot its run is timed under */
    int min_quality;            /* runs when opt->quality >= this */
    size_t state_size;          /* bytes of private state, zeroed, at p->state */
    fl_status (*init)(fl_pass *p, fl_frame *fr);     /* programs, textures, FBOs: once */
    fl_status (*resize)(fl_pass *p, fl_frame *fr);   /* a target size in opt changed (may be NULL) */
    fl_status (*run)(fl_pass *p, fl_frame *fr);      /* draw; publish outputs into fr */
    void (*release)(fl_pass *p);                     /* free GL objects (GL context current) */
} fl_pass_ops;

struct fl_pass {
    const fl_pass_ops *ops;
    void *state;
    int enabled;                /* 0: never runs (e.g. the package lacks what it needs) */
    size_t gpu_bytes;           /* what it allocated: fl_pass_texture counts it */
    int textures;
    size_t cpu_bytes;           /* its system-memory arrays (the visibility buffer's CPU raster, …) */
};

/* Helpers for passes. */
/* A texture the pass owns (counted in p->gpu_bytes); linear filtering, clamp to edge. */
fl_status fl_pass_texture(fl_pass *p, GLenum ifmt, int w, int h, int linear, GLuint *out);
void fl_pass_texture_free(fl_pass *p, GLenum ifmt, int w, int h, GLuint *tex);
/* An FBO on colour textures (n ≤ 4) and an optional depth renderbuffer of w×h. */
fl_status fl_pass_fbo(const GLuint *color, int n, int w, int h, GLuint *depth_rb, GLuint *out);
/* Draw the displaced face with `prog` (built from displace.vert or, cpu_displaced, shade.vert
 * through fl_pass_face_program) and uniform u_mvp; binds the map on unit 15. */
fl_status fl_pass_draw_face(const fl_frame *fr, GLuint prog, const float mvp[16]);
/* The face program of a pass: displace.vert / shade.vert (per fr->cpu_displaced) + frag,
 * with defines (e.g. "FL_TEXSPACE": gl_Position at the deformation UV). Two cache slots. */
fl_status fl_pass_face_program(const fl_frame *fr, fl_gl_cached_program slot[2], const char *name, const char *frag,
                               const char *defines, GLuint *out);
/* The face program of a pass for one shading state. llvmpipe runs both sides of every branch
 * for every fragment, so the state a draw shades with (shadow on, surface maps, scatter,
 * debug view) is compiled in as #defines, not read from uniforms: one program per defines
 * string and vertex path, the last FL_PASS_VARIANTS kept (the oldest deleted). */
#define FL_PASS_VARIANTS 6
typedef struct fl_pass_variants {
    fl_gl_cached_program prog[FL_PASS_VARIANTS];
    char defines[FL_PASS_VARIANTS][160];
    int cpu[FL_PASS_VARIANTS], next;   /* cpu: the key (the face's vertex path) */
} fl_pass_variants;
fl_status fl_pass_face_variant(const fl_frame *fr, fl_pass_variants *v, const char *name, const char *frag,
                               const char *defines, GLuint *out);
/* The same cache for any pair of shaders: one program per (key, defines). */
fl_status fl_pass_program_variant(fl_pass_variants *v, int key, const char *name, const char *vert, const char *frag,
                                  const char *defines, GLuint *out);
/* shadow.glsl's and skin_surface.glsl's state as defines (FL_SHADOW_ON, FL_SURFACE_FLAGS) after `head`. */
void fl_pass_state_defines(const fl_frame *fr, const char *head, char *buf, size_t size);
/* Bind tex on `unit` to sampler `name` of prog (no-op for an unknown uniform). */
void fl_pass_bind(GLuint prog, const char *name, int unit, GLuint tex);

/* lights.glsl's uniforms (key = fr->view->light, fill and rim placed from the camera). */
void fl_pass_lights(GLuint prog, const fl_frame *fr);
/* their values (u_light_dir, u_light_rgb, u_sky, u_ground, u_up), for C that shades as lights.glsl */
typedef struct fl_lights { float dir[9], rgb[9], sky[3], ground[3], up[3]; } fl_lights;
void fl_pass_light_values(const fl_frame *fr, fl_lights *out);
/* skin_surface.glsl's uniforms from fr (u_normal_map, u_wrinkle_*, u_surface_flags), units from `unit` on (4). */
void fl_pass_surface_uniforms(GLuint prog, const fl_frame *fr, int unit);
#define FL_SURFACE_UNITS 4
/* material slots of the visibility buffer (fl_pass_visible.c): one per index range (≤ FL_MAX_MATERIALS), or 0;
 * its ids encode triangle · FL_VISIBLE_SLOTS + slot, so writer and readers must agree */
#define FL_VISIBLE_SLOTS (FL_MAX_MATERIALS + 1)
/* shadow.glsl's uniforms: the moments on `unit`, or u_shadow_on = 0 when no shadow ran. */
void fl_pass_shadow_uniforms(GLuint prog, const fl_frame *fr, int unit);
#define FL_VSM_MIN_VARIANCE 1e-6f   /* light depth is in [0, 1] over the face's bounds */
#define FL_VSM_BLEED 0.3f           /* light-bleeding reduction: p_max below this is shadow */
#define FL_VSM_BIAS 0.0015f         /* light depth (of the bounds' diameter): receivers this close to the mean are lit */
void fl_pass_up(const fl_frame *fr, float up[3]);   /* the package's up axis */
void fl_pass_unbind(int units);      /* unbind 2D texture units 0..units-1 and the program */
/* A full-target quad drawn between these runs only where the attached depth is < 1 (the covered
 * pixels or texels: a visibility buffer's, the irradiance pass's coverage): the quad at depth 1
 * passes GL_GREATER, read-only, and llvmpipe skips the other blocks before shading. End: GL_LESS,
 * writes on, depth test off. */
void fl_pass_covered_begin(void);
void fl_pass_covered_end(void);

/* The passes, in the order fl_render.c runs them. */
extern const fl_pass_ops fl_pass_surface;     /* fl_pass_surface.c: normal map + wrinkle factor s (quality ≥ 1) */
extern const fl_pass_ops fl_pass_shadow;      /* fl_pass_shadow.c: variance shadow map (quality ≥ 2) */
extern const fl_pass_ops fl_pass_irradiance;  /* fl_pass_irradiance.c: texture-space irradiance + stretch (≥ 3) */
extern const fl_pass_ops fl_pass_scatter;     /* fl_pass_scatter.c: six-Gaussian skin-profile blur (≥ 3) */
extern const fl_pass_ops fl_pass_final;       /* fl_pass_final.c: composition into the application's target (always) */
extern const fl_pass_ops fl_pass_parts;       /* fl_pass_parts.c: eyes, teeth, tongue, mouth cavity (always, when the package has parts) */

/* Draw every visible part at fr->part_matrices with prog (built from parts.vert), whose
 * u_mvp the caller set: the shadow pass's occluders. No-op when the parts are off. */
fl_status fl_pass_parts_draw(const fl_frame *fr, GLuint prog);

/* fl_pass_visible.c: the composition through a visibility buffer (fr->displaced_vbo set). */
typedef struct fl_visible fl_visible;
fl_status fl_visible_compose(fl_pass *p, fl_visible **v, fl_frame *fr);
/* The irradiance pass's draw for such a face: prog (quad.vert + irradiance.frag under FL_VISIBLE,
 * its uniforms set, its textures on units ≥ 4) over the covered texels of fbo (size²), whose
 * depth attachment becomes the static coverage (*coverage). */
fl_status fl_visible_irradiance(fl_pass *p, fl_visible **v, fl_frame *fr, GLuint prog, GLuint fbo, int size, GLuint *coverage);
void fl_visible_release(fl_pass *p, fl_visible **v);
/* fl_visible_raster.c: that visibility buffer (w × h) drawn on the CPU by llvmpipe's rules from
 * fr->displaced_px and the draw's indices (the IBO's order). *drawn = 0: a vertex leaves the
 * clip volume, the GL must draw it; else fl_raster_id_px / fl_raster_depth_px hold it (rows from
 * the bottom; depth as GL_UNSIGNED_INT) and dirty[4] (x0, y0, x1, y1, inclusive) what changed
 * since the last draw (or fl_raster_invalidate); fl_raster_box what this one covers (x0 > x1: nothing). */
typedef struct fl_raster fl_raster;
fl_status fl_raster_ids(fl_raster **r, const fl_frame *fr, const uint32_t *indices, int w, int h, int *drawn, int dirty[4]);
const uint32_t *fl_raster_id_px(const fl_raster *r);
const uint32_t *fl_raster_depth_px(const fl_raster *r);
void fl_raster_box(const fl_raster *r, int box[4]);
void fl_raster_invalidate(fl_raster *r);   /* the GL drew the buffer: the next draw uploads all of it */
int fl_raster_set_scalar(int on);   /* tests: 1 = the plain C rows only (no SIMD), 2 = AVX2 rows (not AVX-512's); returns the last setting */
/* Tests: 0 = the GL draws the visibility buffer under llvmpipe too (as before fl_visible_raster.c), 1 = the
 * default; returns how many buffers the CPU drew since the last call. */
int fl_visible_set_cpu_raster(int on);
/* Tests: 0 = a face at rest is shaded again every draw (1, the default: its picture copied from the last
 * shading with the same inputs); returns how many draws copied it since the last call. */
int fl_visible_set_keep(int on);
/* The shadow pass's face and parts (fl_pass_shadow.c): every triangle of the face's index range, then
 * each part's (its vertices placed by its matrix, as parts.vert), under the light's mvp into a size²
 * viewport (its buffer only over the triangles' boxes: outside them nothing is drawn), as the GL's draws of them into a DEPTH24 target would give (*drawn = 0: the GL must draw
 * them); fl_raster_moments then writes vsm_depth.frag's RG moments of the texels of box (x0, y0, x1,
 * y1 inclusive, in the buffer; rows `pitch` RG texels apart), as llvmpipe's draw gives them bit for bit. */
typedef struct fl_raster_part {
    const float *pos;       /* its vertices, part space */
    uint32_t nv;
    const uint32_t *idx;    /* its triangles */
    uint32_t ni;
    const float *model;     /* part → model space (parts.vert's u_model) */
} fl_raster_part;
fl_status fl_raster_depths(fl_raster **r, const fl_frame *fr, const float mvp[16], const uint32_t *indices, const fl_raster_part *parts,
                           int np, int size, int *drawn);
void fl_raster_moments(const fl_raster *r, const int box[4], size_t pitch, fl_threads *pool, float *out);
int fl_raster_moments_set_scalar(int on);   /* tests: 1 = fl_raster_moments' plain C rows alone (not AVX-512's); returns the last setting */
void fl_raster_free(fl_raster **r);
/* tests: 0 = the shadow pass's face drawn by the GL under llvmpipe too; returns the CPU's face draws since the last call */
int fl_shadow_set_cpu_raster(int on);
size_t fl_raster_bytes(const fl_raster *r);   /* its arrays' system memory (a shared scratch not included) */
/* The per-triangle scratch a face's rasters (the visibility's, the shadow's) share: they draw one after
 * the other. fl_render owns it (fr->raster_scratch). */
typedef struct fl_raster_scratch fl_raster_scratch;
fl_raster_scratch *fl_raster_scratch_new(void);
void fl_raster_scratch_free(fl_raster_scratch **s);
size_t fl_raster_scratch_bytes(const fl_raster_scratch *s);

/* fl_render.c: the list. */
typedef struct fl_render fl_render;
fl_status fl_render_create(const fl_package *pkg, GLuint color_tex, fl_render **out);
void fl_render_destroy(fl_render *r);
fl_status fl_render_set_options(fl_render *r, const fl_render_options *o);
/* Run the passes for one draw; fr's per-draw fields are set by the caller. */
fl_status fl_render_draw(fl_render *r, fl_frame *fr, fl_stats_acc *stats);
size_t fl_render_gpu_bytes(const fl_render *r, int *textures);
size_t fl_render_cpu_bytes(const fl_render *r);   /* the passes' system memory (fl_face_stats adds it to cpu_bytes) */
float fl_render_mm_per_unit(const fl_package *pkg);   /* manifest units → mm (mm_per_unit if recorded, 'unit' = 1) */

/* CPU references (tests/runtime/test_passes.c compares the GL passes with them). */
/* Chebyshev upper bound with light-bleeding reduction: P(depth ≤ t) from moments (m1, m2). */
float fl_vsm_visibility(float m1, float m2, float t, float min_variance, float bleed);
/* The shadow pass's light projection (orthographic along `light`, the bounds' sphere to the unit cube). */
void fl_shadow_light_matrix(const float bounds[6], const float light[3], const float up_hint[3], float out[16]);
/* The skin profile (d'Eon & Luebke): 6 Gaussians, variances in mm² and RGB weights. */
extern const float fl_skin_variance[6], fl_skin_weight[6][3];
/* The skin profile over a w×h RGBA image: out = Σ_i w_i · G(v_i) * in, each G by successive
 * separable blurs (scatter_blur.frag's taps, spaced by the stretch: mm per texel, RG), on the
 * texels whose A (the source's: the chart id on the surface, else 0) is this texel's chart
 * (stretch B); texels with stretch A < 0.5 are off the surface (0). */
void fl_scatter_cpu(int w, int h, const float *stretch, const float *in, float *out);
/* The same on the worker threads (the covered texels of each step; the same bits on any count, NULL: the caller).
 * The scatter pass runs it where fl_pass_cpu_blurs(): cheaper than llvmpipe's 12 passes. */
void fl_scatter_cpu_threads(int w, int h, const float *stretch, const float *in, float *out, fl_threads *pool);
int fl_scatter_set_plain(int on);   /* tests: 1 = its plain C loop, not the AVX-512 lanes (4 texels; the same bits); returns the last setting */
int fl_scatter_set_avx2(int on);   /* tests: 1 = the AVX2 kernel even where AVX-512F is (not the plain loop's setting); returns the last */
int fl_scatter_have_avx2(void);     /* 1 where the CPU runs the AVX2 kernel */
/* Tests: 1 = the VSM blur's plain C rows alone (fl_pass_shadow.c; its AVX-512 rows give the same
 * bits); returns the last setting. */
int fl_vsm_set_scalar(int on);
/* 1: the scatter and VSM blurs run in C (read back, blurred, uploaded): the GL is llvmpipe, where
 * they cost far more as fragment passes (a GPU does them faster than a read-back), and no test
 * turned it off. fl_pass_set_cpu_blurs: tests, 0 = the GL's passes under llvmpipe too (returns
 * the last setting). */
int fl_pass_cpu_blurs(void);
int fl_pass_set_cpu_blurs(int on);
/* The GL side of fl_scatter_cpu on size×size RGBA32F textures (p: an fl_pass_scatter pass). The
 * irradiance's A is the texel's chart id where it is on the surface, else 0 (as irradiance.frag
 * writes it): each tap then needs the one fetch. */
fl_status fl_scatter_gl(fl_pass *p, GLuint irradiance, GLuint stretch, int size, GLuint *out);
/* The CPU path's irradiance in C (fl_irradiance_cpu.c, irradiance.frag's arithmetic): per covered
 * texel of the texture-space visibility buffer, what never changes there (read back once from
 * irradiance.frag under FL_IRR_STATIC), then per frame its point from the displaced vertices, the
 * shading normal, the key's VSM visibility (fr->shadow_px) and the lights, into irr and stretch
 * (size² RGBA each, the texels not listed left as they are). */
typedef struct fl_irr_texel {
    uint32_t texel, v[3];               /* y · size + x; its triangle's vertices */
    float w[3], wx[3], wy[3];           /* their barycentric weights at the texel centre, per texel along x and y */
    float tan[4], tan0[4], duv[2];      /* the interpolated TANGENT and TEXCOORD_0 frames, deformation UV */
    float alb[3], chart;                /* √albedo; the provoking vertex's chart */
    float nmap[3], wc[3], ws[3];        /* normal map, compressed and stretched wrinkle maps (×2 − 1) */
} fl_irr_texel;
/* the geometric part of t (v … duv) for texel `texel` of triangle tri of m, size² */
void fl_irr_texel_place(fl_irr_texel *t, const fl_mesh_view *m, const uint32_t *indices, uint32_t tri, uint32_t texel, int size);
void fl_irradiance_cpu(const fl_frame *fr, int size, const fl_irr_texel *t, int count, float *irr, float *stretch);
int fl_irradiance_set_plain(int on);   /* tests: 1 = its plain C loop, not the AVX2 lanes (returns the last setting) */
/* tests: 0 = the irradiance pass draws with the GL (FL_VISIBLE) under llvmpipe too, 2 = C, then the GL's drawn
 * too and compared (fl_irradiance_compared: the last comparison); returns the last setting */
int fl_irradiance_set_cpu(int on);
typedef struct fl_irr_compare {
    int texels, other;                 /* covered texels; texels whose chart or coverage (A, stretch B) differ */
    double irradiance, stretch;        /* max |C − GL| / max |GL| over RGB, over the stretch's RG */
    double irradiance_mean;            /* mean |C − GL| / max |GL| over the covered texels' RGB */
} fl_irr_compare;
fl_irr_compare fl_irradiance_compared(void);
/* Chart id per vertex (1..n): connected components of the triangles, split at UV seams. */
fl_status fl_chart_ids(uint32_t nv, const uint32_t *idx, uint32_t ni, float *ids);

#endif /* FL_PASS_H */
