/* facelib.h: the whole public API of libfacelib, one line per function.
 *
 * libfacelib loads a FaceLib package (docs/DESIGN.md §2), composes expression maps,
 * interpolates key frames, simulates the skin and displaces the face (docs/DESIGN.md §4), on
 * the CPU and in the OpenGL 3.3-core context the application made current.
 *
 * Conventions: every call that can fail returns an fl_status (FL_OK = 0); on failure
 * fl_last_error() gives a message naming the file and the problem (per thread). Objects are
 * opaque pointers created by *_load / *_create and freed by *_free / *_destroy (NULL is fine).
 */
#ifndef FACELIB_H
#define FACELIB_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ==== Errors and status codes ========================================================== */
/* Each failure has its own code; tests assert the exact one. Codes 1..99 belong to loading,
 * 100.. to GL / stages / face (R2 adds there). */
typedef enum fl_status {
    FL_OK = 0,
    /* generic */
    FL_E_ARGUMENT = 1,          /* NULL or out-of-range argument */
    FL_E_NOMEM = 2,             /* allocation failed */
    FL_E_IO = 3,                /* a file cannot be opened or read */
    FL_E_FILE_TOO_LARGE = 4,    /* a file is larger than FL_MAX_FILE_BYTES */
    /* paths */
    FL_E_PATH_INVALID = 10,     /* a manifest path is absolute, has '..', a backslash or odd characters */
    FL_E_PATH_ESCAPES = 11,     /* a path resolves (through a link) outside the package */
    /* manifest (package.json) and expressions.json */
    FL_E_JSON_SYNTAX = 20,      /* not valid JSON */
    FL_E_MANIFEST_MISSING = 21, /* a required field is missing */
    FL_E_MANIFEST_TYPE = 22,    /* a field has the wrong JSON type */
    FL_E_MANIFEST_VALUE = 23,   /* a field's value breaks the schema (enum, const, range, pattern) */
    FL_E_MANIFEST_UNKNOWN = 24, /* a field the schema does not allow (additionalProperties) */
    FL_E_EXPRESSIONS = 25,      /* expressions.json breaks its schema or names an unknown map */
    /* glb (docs/CONTRACTS.md subset) */
    FL_E_GLB_HEADER = 30,       /* bad magic, version or total length */
    FL_E_GLB_CHUNK = 31,        /* chunk length/type wrong or chunks overrun the file */
    FL_E_GLB_JSON = 32,         /* the JSON chunk is not the expected glTF structure */
    FL_E_GLB_UNSUPPORTED = 33,  /* valid glTF outside our subset (stride, sparse, extensions, …) */
    FL_E_GLB_RANGE = 34,        /* an accessor or bufferView runs past its buffer */
    FL_E_GLB_COMPONENT = 35,    /* wrong componentType or accessor type for an attribute */
    FL_E_GLB_INDEX = 36,        /* a triangle index is >= the vertex count */
    FL_E_GLB_TOO_LARGE = 37,    /* vertex or index count above FL_MAX_VERTICES / FL_MAX_INDICES */
    FL_E_LOD_MISMATCH = 38,     /* geometry contradicts the manifest (counts, TEXCOORD_1 missing) */
    FL_E_GLB_VALUE = 39,        /* attribute values break the contract (NaN, non-unit N/T, T not ⟂ N, w != ±1) */
    /* EXR deformation maps */
    FL_E_EXR_READ = 40,         /* truncated or corrupt EXR (header or pixel data) */
    FL_E_EXR_TOO_LARGE = 41,    /* the EXR claims a size above FL_MAX_MAP_SIZE */
    FL_E_EXR_SIZE = 42,         /* the EXR's size differs from map_resolution (mismatched maps) */
    FL_E_EXR_CHANNELS = 43,     /* channels are not exactly R, G, B, A */
    FL_E_EXR_PIXEL_TYPE = 44,   /* channels not all half / all float as map_precision says */
    FL_E_EXR_LAYOUT = 45,       /* tiled/deep/multi-part, or dataWindow != displayWindow */
    FL_E_MAP_VALUE = 46,        /* NaN/Inf texel, or region outside the map */
    FL_E_MAPS_TOO_LARGE = 47,   /* all maps together would need more than FL_MAX_MAP_BYTES */
    /* PNG textures */
    FL_E_IMAGE_READ = 50,       /* a texture cannot be decoded */
    FL_E_IMAGE_TOO_LARGE = 51,  /* a texture is above FL_MAX_TEXTURE_SIZE */
    /* GL, stages, face (R2) */
    FL_E_GL = 100,              /* a GL call failed (shader compile/link, incomplete FBO, …) */
    FL_E_CONTEXT = 101,         /* a GL context could not be created or made current */
    FL_E_UNSUPPORTED = 102,     /* the context lacks something required (version, extension) */
    FL_E_NAME = 103,            /* a weight/expression name is not in the package */
    FL_E_TRACK = 104,           /* a track file breaks schemas/track.schema.json (the message gives the JSON pointer) */
    FL_E_PART = 105             /* a part is unusable (its glb or texture is broken, too many parts) */
    /* R2: add further GL / stage / face codes here, >= 106 */
} fl_status;

const char *fl_status_name(fl_status s);   /* "FL_E_EXR_SIZE" etc.; "FL_E_UNKNOWN" for unknown codes */
const char *fl_last_error(void);           /* message of this thread's last failure ("" if none) */
void fl_clear_error(void);                 /* reset this thread's last error */

/* ==== Limits (loading checks every size against these before allocating) ============= */
#define FL_MAX_FILE_BYTES   (1024u * 1024u * 1024u) /* any single package file, 1 GiB */
#define FL_MAX_JSON_BYTES   (16u * 1024u * 1024u)   /* package.json, expressions.json, glb JSON chunk */
#define FL_MAX_MAP_SIZE     8192                    /* EXR width/height (schema's map_resolution max) */
#define FL_MAX_TEXTURE_SIZE 8192                    /* PNG width/height (stb_image refuses > 1 GiB) */
#define FL_MAX_VERTICES     (16u * 1024u * 1024u)   /* per LOD */
#define FL_MAX_INDICES      (3u * 32u * 1024u * 1024u) /* per LOD (32 M triangles) */
#define FL_MAX_MAPS         1024                    /* schema's maps maxItems */
#define FL_MAX_LODS         8                       /* schema's lods maxItems */
#define FL_MAX_EXPRESSIONS  4096
#define FL_MAX_MAP_BYTES    (UINT64_C(4) << 30)     /* all maps' float RGBA pixels together, 4 GiB */

/* ==== Package loading ================================================================== */
typedef struct fl_package fl_package;

typedef enum fl_map_source { FL_SOURCE_MUSCLE = 1, FL_SOURCE_BLENDSHAPE, FL_SOURCE_VDM, FL_SOURCE_EXPRESSION } fl_map_source;

typedef struct fl_map_info {        /* one deformation map, as the manifest describes it */
    const char *name;               /* map name (weight name) */
    const char *arkit;              /* ARKit name or NULL */
    fl_map_source source;
    int facs_count;                 /* number of FACS action units */
    const char *const *facs;        /* "AU26", … */
    int region[4];                  /* x0, y0, x1, y1 texels inclusive, y = 0 top row */
    float max_displacement;         /* model units */
} fl_map_info;

typedef struct fl_mesh_view {       /* one level of detail, arrays owned by the package */
    uint32_t vertex_count, index_count;          /* index_count = 3 × triangles */
    const float *positions, *normals;            /* 3 floats per vertex */
    const float *tangents;                       /* 4 floats per vertex, w = handedness */
    const float *uv0, *uv1;                      /* 2 floats per vertex, v up (OBJ convention); uv1 NULL if absent */
    const float *deform_uv;                      /* uv0 or uv1, as geometry.deformation_uv says */
    const float *deform;                         /* 1 float per vertex, 1 = the maps move it */
    const uint32_t *indices;
    const float *tangents_uv0;                   /* 4 per vertex: the TEXCOORD_0 frame normal maps use (_TANGENT0
                                                    in atlas packages, else = tangents) */
    const float *material;                       /* 1 float per vertex: index into geometry.materials, or NULL */
    const float *disp_normals, *disp_tangents;   /* 3 and 4 per vertex: the frame the maps displace in (_DNORMAL,
                                                    _DTANGENT: rigid parts in the model axes), else = normals, tangents;
                                                    NULL in a view filled by hand = normals, tangents */
} fl_mesh_view;

fl_status fl_package_load(const char *dir, fl_package **out);   /* read and check a whole package directory */
void fl_package_free(fl_package *pkg);                          /* free everything the package holds */
const char *fl_package_name(const fl_package *pkg);             /* manifest "name" */
const char *fl_package_units(const fl_package *pkg);            /* manifest "units" ("cm", …) */
void fl_package_map_size(const fl_package *pkg, int *w, int *h);/* map_resolution shared by every map */
int fl_package_map_is_half(const fl_package *pkg);              /* 1 when map_precision is "half" */
int fl_package_map_count(const fl_package *pkg);                /* number of deformation maps */
fl_status fl_package_map_info(const fl_package *pkg, int i, fl_map_info *out);   /* manifest entry of map i */
const float *fl_package_map_pixels(const fl_package *pkg, int i);/* W×H RGBA float, row 0 top; NULL once released */
int fl_package_find_map(const fl_package *pkg, const char *name);/* index by map or ARKit name, one rule (docs/CONTRACTS.md): exact name, blend shape (eyeBlinkLeft = eyeBlink_L), then a muscle's arkit field; -1 */
int fl_package_lod_count(const fl_package *pkg);                /* levels of detail, finest first */
fl_status fl_package_lod(const fl_package *pkg, int lod, fl_mesh_view *out);     /* arrays of one LOD */
int fl_package_expression_count(const fl_package *pkg);         /* entries of expressions.json (0 if none) */
const char *fl_package_expression_name(const fl_package *pkg, int i);            /* name of expression i */
int fl_package_find_expression(const fl_package *pkg, const char *name);         /* index or -1 */
const float *fl_package_expression_weights(const fl_package *pkg, int i);        /* map_count weights, by map index */
fl_status fl_package_texture(const fl_package *pkg, const char *which, int *w, int *h, const uint8_t **rgba); /* "color"/"normal"/"wrinkle_stretch"/"wrinkle_compress"; FL_E_NAME if absent */
void fl_package_release_pixels(fl_package *pkg);                /* free map and texture pixels (after GPU upload) */
size_t fl_package_cpu_bytes(const fl_package *pkg);             /* system memory the package holds now */

/* ==== Parts: eyes, teeth, gums, tongue, mouth cavity (docs/DESIGN.md §4.11) ============ */
/* The manifest's `parts` (generated by the baker, or the model's own by material through
 * geometry.materials and lod0's _MATERIAL) and `jaw`. A part is a static mesh (the glb
 * subset) placed by a column-major 4x4 matrix; what moves it is `follows`: nothing, the jaw
 * (by the jaw map's weight × jaw.angle_deg about jaw.axis through jaw.pivot) or the gaze
 * (a rotation about the part's origin, the eyeball's centre). Gaze angles: yaw > 0 turns
 * the eye toward the subject's left (+X), pitch > 0 up (+Y); 0, 0 = along the part's +Z. */
typedef enum fl_part_kind { FL_PART_EYE = 1, FL_PART_TEETH_UPPER, FL_PART_TEETH_LOWER, FL_PART_GUMS_UPPER,
                            FL_PART_GUMS_LOWER, FL_PART_TONGUE, FL_PART_MOUTH, FL_PART_MOUTH_LOWER,
                            FL_PART_OTHER } fl_part_kind;
typedef enum fl_part_material { FL_MAT_SKIN = 0, FL_MAT_EYE, FL_MAT_TEETH, FL_MAT_GUMS, FL_MAT_TONGUE, FL_MAT_MOUTH,
                           FL_MAT_LASHES, FL_MAT_HIDDEN, FL_MAT_COUNT } fl_part_material;
typedef enum fl_part_follows { FL_FOLLOW_SKULL = 0, FL_FOLLOW_JAW, FL_FOLLOW_GAZE } fl_part_follows;
#define FL_MAX_PARTS     32                         /* manifest parts */
#define FL_MAX_MATERIALS 64                         /* geometry.materials */
typedef struct fl_jaw {
    int has;                /* 0: the package has no jaw */
    int map;                /* index of the jaw map (its weight drives the rotation) */
    float pivot[3], axis[3];/* model space; axis unit */
    float angle_deg;        /* rotation at weight 1 */
} fl_jaw;
typedef struct fl_part_info {
    const char *name;
    fl_part_kind kind;
    fl_part_material material;
    fl_part_follows follows;
    int side;               /* eyes: 0 the subject's right, 1 left (from the placement's x); else -1 */
    float matrix[16];       /* rest placement, column-major */
} fl_part_info;
int fl_package_part_count(const fl_package *pkg);                                   /* parts in the manifest */
fl_status fl_package_part_info(const fl_package *pkg, int i, fl_part_info *out);    /* manifest entry of part i */
fl_status fl_package_part_mesh(const fl_package *pkg, int i, fl_mesh_view *out);    /* part i's own geometry (part space) */
fl_status fl_package_jaw(const fl_package *pkg, fl_jaw *out);                       /* the fitted jaw; out->has = 0 if none */
int fl_package_material_count(const fl_package *pkg);                               /* geometry.materials (0 = all skin) */
fl_part_material fl_package_material(const fl_package *pkg, int i, int *side, float centre[3], float colour[3]); /* entry i (NULLs ok): eyes' side and centre, sRGB colour */
/* A model's own eyeball (ICT-FaceKit's sclera and iris by material): the bake's sphere fit of
 * its sclera and its rest gaze axis (geometry.materials' centre and axis). The gaze turns its
 * vertices rigidly about the centre, in the frame z = axis, x = up × z (the package's up),
 * y = z × x: yaw and pitch mean what they mean for a generated eye's part frame. */
typedef struct fl_own_eye {
    int has;                /* 0: the package has no own eyeball on this side */
    float centre[3], radius;
    float frame[9];         /* column-major x, y, z (z = the rest gaze axis), model space */
} fl_own_eye;
fl_status fl_package_own_eye(const fl_package *pkg, int side, fl_own_eye *out);     /* side 0 right, 1 left */
void fl_own_eye_matrix(const fl_own_eye *eye, float yaw_deg, float pitch_deg, float out[16]); /* CPU reference of the turn */
void fl_gaze_rotation(float yaw_deg, float pitch_deg, float out3x3[9]);             /* column-major R: R·(0,0,1) = the gaze direction */
void fl_part_matrix(const fl_part_info *part, const fl_jaw *jaw, float jaw_weight, float yaw_deg, float pitch_deg,
                    float out[16]);                                                 /* CPU reference of a part's current matrix */

/* ==== GL contexts (programs and tests) ================================================= */
/* Helpers that make a GL 3.3-core context for programs and tests. One context is current at
 * a time (the library's GL entry-point table follows the last make_current). Headless
 * contexts own an offscreen w×h RGBA8 + depth target; GLFW draws into its window. */
typedef struct fl_gl_context fl_gl_context;
enum { FL_GL_OSMESA = 1, FL_GL_EGL = 2, FL_GL_GLFW = 4 };  /* backends; OR them to allow several */
fl_status fl_gl_context_create(int backends, int w, int h, fl_gl_context **out); /* tries GLFW, then EGL (GPU device, else Mesa surfaceless), then OSMesa, among those allowed; current on success */
fl_status fl_gl_context_make_current(fl_gl_context *ctx);        /* make current and reload the GL entry points */
void fl_gl_context_destroy(fl_gl_context *ctx);                  /* free the context (NULL is fine) */
int fl_gl_context_backend(const fl_gl_context *ctx);             /* FL_GL_OSMESA / FL_GL_EGL / FL_GL_GLFW */
const char *fl_gl_context_description(const fl_gl_context *ctx); /* "EGL surfaceless: llvmpipe (…), GL 4.5 (Core Profile) Mesa 22.3.6" */
fl_status fl_gl_context_bind_target(fl_gl_context *ctx);         /* bind its offscreen target (window for GLFW) and viewport */
fl_status fl_gl_context_read_rgba(fl_gl_context *ctx, uint8_t *rgba); /* w×h×4 bytes of the target, row 0 top */
/* Pipelined readback, one frame late: starts copying the target into a pixel buffer (the GL finishes
 * the frame meanwhile) and returns in rgba the frame the previous call started, *got = 1 (0: none
 * yet). A fl_gl_context_read_rgba in between drops the read in flight. */
fl_status fl_gl_context_read_rgba_late(fl_gl_context *ctx, uint8_t *rgba, int *got);
void fl_gl_context_swap(fl_gl_context *ctx);                     /* GLFW: present and poll events; others: nothing */
int fl_gl_context_should_close(fl_gl_context *ctx);              /* GLFW: the window was closed */
void fl_gl_clear(float r, float g, float b);                      /* clear colour (to r,g,b) and depth of the bound framebuffer */

/* ==== Stages (CPU reference + GL pass each) =========================================== */
/* Each stage: a CPU reference on plain arrays and a GL pass on textures that match it
 * (tests/runtime/test_stages.c). Maps are W×H RGBA floats, row 0 = the top texel row (EXR
 * order, also GL texture row 0); texel (x, y) lies at u = (x+0.5)/W, v = 1 − (y+0.5)/H.
 * GL passes take texture names (GLuint) of the current context and draw into `out_tex`
 * (GL_RGBA32F or GL_RGBA16F, W×H); they leave framebuffer 0 bound. */

/* 1. Expression map (eq. 7; docs/DESIGN.md §4.1):
 *    E.rgb = Σ_i a_i · A_i · RGB_i over each map's region only;
 *    E.a = 1 where an active map has A > 0, else 0 — so E is itself a deformation map. */
void fl_compose_cpu(int w, int h, int n, const float *const *maps, const int *regions /* 4 per map */,
                    const float *weights, float *out_rgba);                  /* maps with a_i = 0 are skipped */
fl_status fl_compose_gl(unsigned maps_array /* GL_TEXTURE_2D_ARRAY, layer per map */, int w, int h, int n,
                        const int *layers, const int *regions, const float *weights, unsigned out_tex);

/* 1b. The same on the CPU in time proportional to the texels that move (issue 7): each map
 *    keeps only its 8×8 tiles holding a texel with A ≠ 0 inside its region, as RGBA half
 *    floats (exact for half packages). fl_compose_sparse writes every tile some map touches
 *    and leaves the others as they are: give it a zeroed out_rgba once. Same arithmetic and
 *    order as fl_compose_cpu, so the results match it (tests/runtime/test_fast_paths.c). */
typedef struct fl_threads fl_threads;   /* worker pool for the CPU stages (NULL = the calling thread) */
fl_status fl_threads_create(int n /* 0 = all cores */, fl_threads **out);
void fl_threads_destroy(fl_threads *t);                              /* NULL is fine */
int fl_threads_count(const fl_threads *t);                           /* threads that work, the caller included (1 for NULL) */
typedef struct fl_sparse_maps fl_sparse_maps;
fl_status fl_sparse_maps_build(int w, int h, int n, const float *const *maps, const int *regions /* 4 per map */,
                               fl_sparse_maps **out);
void fl_sparse_maps_free(fl_sparse_maps *s);
size_t fl_sparse_maps_bytes(const fl_sparse_maps *s);               /* system memory it holds */
void fl_sparse_maps_counts(const fl_sparse_maps *s, size_t *map_tiles, size_t *tiles); /* stored map tiles; output tiles touched */
void fl_compose_sparse(const fl_sparse_maps *s, const float *weights, fl_threads *threads, float *out_rgba);
/* 1c. Fewer bytes per frame: as fl_sparse_maps_build, but each map tile stores A·RGB per
 *    channel as lo + s·q with q 8-bit (s = the tile's range / 255) where that keeps every
 *    texel within tolerance[i] (model units) of A·RGB, else 16-bit. fl_compose_sparse then
 *    gives fl_compose_cpu's E within Σ_i |a_i|·fl_sparse_maps_error(s, i) plus float rounding
 *    (tests/runtime/test_fast_paths.c); the face's CPU path uses it where asked
 *    (fl_face_options.compose_quantised). */
fl_status fl_sparse_maps_build_quantised(int w, int h, int n, const float *const *maps, const int *regions,
                                         const float *tolerance /* n, >= 0 */, fl_sparse_maps **out);
float fl_sparse_maps_error(const fl_sparse_maps *s, int map);       /* worst |stored − A·RGB| of map i (0: exact halves) */

/* 2. Key-frame interpolation (eq. 8; docs/DESIGN.md §4.2) between keys K1 (t1) and K2 (t2),
 *    with neighbours K0
 *    (t0) and K3 (t3) for Catmull-Rom (pass t0 = t1 / t3 = t2 when there is none):
 *    E = c0·K0 + c1·K1 + c2·K2 + c3·K3, s = (t − t1)/(t2 − t1) clamped to [0, 1]. */
typedef enum fl_interp_mode { FL_INTERP_LINEAR = 1, FL_INTERP_HERMITE, FL_INTERP_CATMULL_ROM } fl_interp_mode;
void fl_interp_coefficients(fl_interp_mode mode, const float key_times[4], float t, float c[4]); /* linear: s; hermite: 3s²−2s³; catmull-rom: Hermite, tangents (K2−K0)/(t2−t0), (K3−K1)/(t3−t1) */
void fl_interp_cpu(size_t texels, const float *const keys[4], const float c[4], float *out_rgba); /* A = max of the keys' A */
fl_status fl_interp_gl(int w, int h, const unsigned keys[4], const float c[4], unsigned out_tex);

/* 3. Skin simulation (docs/DESIGN.md §4.3), one Verlet sub-step of a texel mass-spring grid:
 *    D' = D + γ_h(D − D_prev) + e_h(E − D) + (h²/m)·F,  F_i = Σ_j k_j((D_j − D_i) − (E_j − E_i))
 *    over 4 structural, 4 shear and 4 flexion (2 texels apart) springs joining texels of
 *    the same chart (chart id > 0); texels outside every chart take E. D = E is the rest state.
 *    e and c are per reference sub-step of 1/rate s; a sub-step of h = r/rate > 1/rate
 *    integrates the pull toward E in closed form (γ_h = (1 − c)^r, e_h = 1 + γ_h − (z1^r + z2^r),
 *    z the roots of the reference's uniform mode: with E held, r reference sub-steps exactly);
 *    finer sub-steps use e_h = e·r². r = 1: §4.3's formula exactly. The springs are explicit.
 *    Sub-steps are for stability only (issue 7): fl_sim_substeps gives 1 at 60 Hz with the
 *    defaults (r = 4). Each move is
 *    clamped to max_move, a safety net only (the face's default: twice the largest |E|
 *    weights in [0, 1] make); fl_sim_substeps_for, kept for callers that want a tight clamp
 *    idle, cuts a frame finely enough that the expected move stays under it.
 *    Documented (and tested) ranges: e in [0.02, 1], c in [0.02, 1], each k in [0, 100],
 *    m in [0.1, 10], frame Δt in [1/240, 1/10] s. fl_sim_substeps picks n so that with
 *    h = Δt/n: e_h + (h²/m)·λmax ≤ 1.5·(1 + γ_h), λmax = 2·4·(k_s + k_h + k_f), which
 *    makes every eigenmode of the held-expression error decay (tests/runtime/test_skin_sim.c:
 *    a held expression settles to max |D − E| ≤ 1e-5 within 2500 sub-steps over the whole
 *    range). With the defaults a step of expression settles to 1% of its size within
 *    12 frames at 60 fps (test_face.c: jawOpen 0 → 1 on the default face, CPU and GL). */
typedef struct fl_sim_params {
    float elasticity;   /* e, pull toward the expression per reference sub-step (default 0.2) */
    float damping;      /* c, velocity loss per reference sub-step (default 0.3) */
    float k_struct, k_shear, k_flex; /* spring stiffnesses (defaults 20, 10, 5) */
    float mass;         /* m (default 1) */
    float max_move;     /* clamp per sub-step, model units (0 = the face's safety bound: 2 × Σ max |map|) */
    int min_substeps;   /* at least this many sub-steps per update (default 1) */
    float rate;         /* reference sub-steps per second (default 240; 0 = e, c per sub-step as given) */
    int max_substeps;   /* cap on the sub-steps fl_sim_substeps_for adds for the clamp (default 32) */
} fl_sim_params;
void fl_sim_default_params(fl_sim_params *p);                        /* the defaults above */
int fl_sim_substeps(const fl_sim_params *p, float dt);                /* sub-steps for a frame of dt seconds: stability only */
int fl_sim_substeps_for(const fl_sim_params *p, float dt, float expected); /* ≥ fl_sim_substeps, and enough that an error of `expected` (model units) moves ≤ 0.9·max_move per sub-step, up to max_substeps */
float fl_sim_decay(const fl_sim_params *p, float dt);                /* factor by which an error's envelope (uniform mode) shrinks in dt seconds */
int fl_sim_chart_ids(int w, int h, const float *coverage, float *ids);/* label 4-connected texels with coverage > 0: ids 1..n (0 = outside); returns n */
void fl_sim_step_cpu(int w, int h, const fl_sim_params *p, float h_dt, const float *chart_ids,
                     const float *E, const float *D, const float *D_prev, float *D_next); /* RGBA arrays; D_next.a = E.a */
fl_status fl_sim_step_gl(int w, int h, const fl_sim_params *p, float h_dt, unsigned chart_tex /* GL_R32F */,
                         unsigned E_tex, unsigned D_tex, unsigned D_prev_tex, unsigned out_tex);

/* 3b. The same sub-step on the CPU at real-time cost (issue 7): only 8×8 tiles holding chart
 *    texels, threaded (plain C: fl_sim_step_cpu's bits where a tile is stepped; AVX-512: the
 *    spring force through D − E, within a few float ulps), and tiles at rest asleep: after a sub-step a tile whose texels have
 *    |D − E| ≤ tol and moved ≤ tol, with its 8 neighbouring tiles at rest too, is set to
 *    D = D_prev = D_next = E and skipped until a neighbour wakes or E changes under it
 *    (call fl_sim_grid_wake after E changed). Buffers start equal (seeded with E); texels of
 *    tiles without chart texels are never written (E is 0 there: no map covers them). */
typedef struct fl_sim_grid fl_sim_grid;
fl_status fl_sim_grid_create(int w, int h, const float *chart_ids, fl_sim_grid **out); /* every tile awake */
void fl_sim_grid_free(fl_sim_grid *g);
void fl_sim_grid_wake(fl_sim_grid *g, const float *E, const float *D); /* sleeping tiles where E ≠ D wake (all if E or D is NULL) */
int fl_sim_grid_step(fl_sim_grid *g, const fl_sim_params *p, float h_dt, float tol, const float *E, float *D,
                     float *D_prev, float *D_next, fl_threads *threads);   /* one sub-step; returns the tiles stepped */
int fl_sim_grid_tiles(const fl_sim_grid *g);                          /* tiles holding chart texels */
int fl_sim_grid_awake(const fl_sim_grid *g);                          /* of them, awake now */
size_t fl_sim_grid_bytes(const fl_sim_grid *g);                       /* system memory it holds */

/* 4. Displacement (paper §7; docs/DESIGN.md §4.4): p' = p + TBN·bilinear(D)(deformation UV) (B = w·(N × T)); static
 *    vertices (deform = 0) stay. The normal follows the displaced surface: N turns by the
 *    rotation taking the area-weighted normal of the vertex's ring of triangles at rest to
 *    that of the same triangles displaced (each corner moved by D at its own UV in its own
 *    frame, so never across a chart border or a slit). Copies of a vertex split at UV seams
 *    (same position, normals within 25°) share one ring, so seams shade as one surface;
 *    copies on a fold (a hard edge in NORMAL) keep their own. */
typedef struct fl_displace_rings {
    uint32_t vertex_count, entry_count;
    uint32_t *first, *count;        /* per vertex: its ring's entries [first, first + count) */
    uint32_t *tri;                  /* 3 per entry: a ring triangle's corners, the vertex's own copy first, winding kept */
    float *rest_normal;             /* per vertex: its ring's unit normal at rest (0, 0, 0: degenerate), built once */
    uint32_t *group, group_count;   /* per vertex: its ring's index (copies that share a ring share it) */
} fl_displace_rings;
fl_status fl_displace_rings_build(const fl_mesh_view *mesh, fl_displace_rings *out);
void fl_displace_rings_free(fl_displace_rings *r);
void fl_displace_cpu(const fl_mesh_view *mesh, const fl_displace_rings *rings, int w, int h,
                     const float *map_rgba, float *out_pos, float *out_nrm);   /* the CPU path's vertex buffer */

/* 5. Wrinkles (paper §7; docs/DESIGN.md §4.10): the skin's compression per texel of the final map (RGBA, row 0 top),
 *    s = −(∂D_T/∂u + ∂D_B/∂v)/2 per unit surface length (inv_spacing = texels per model
 *    unit), a strain: s > 0 compressed, s < 0 stretched. Differences stay inside each texel's
 *    chart (ids as fl_sim_chart_ids; one-sided at a border, 0 outside every chart). */
void fl_wrinkle_cpu(int w, int h, const float *chart_ids, const float *D_rgba, float inv_spacing, float *s_out);
fl_status fl_wrinkle_gl(int w, int h, unsigned chart_tex /* GL_R32F */, unsigned D_tex, float inv_spacing,
                        unsigned s_tex /* GL_R32F, w×h */);

/* ==== Face object ====================================================================== */
/* The face: a package on the GPU (or on the CPU reference path), animated and drawn into the
 * GL context current at creation (the library keeps one GL entry-point table: one context
 * at a time, one thread). The package must outlive the face; fl_face_create frees the
 * package's map and texture pixels once uploaded (the CPU path keeps its own sparse copy of
 * the maps) unless keep_pixels is set (a second face of the same package needs them: keep_pixels on the
 * first). fl_face_update leaves the bound framebuffer and viewport as it found them.
 * Per update: key interpolation (or the set weights) → expression map → skin simulation →
 * displacement at draw time. Weight vectors hold one weight per map, by map index. */
typedef struct fl_face fl_face;
typedef struct fl_face_options {
    int cpu;                /* 1: every animation/simulation stage on its CPU reference, drawing through GL */
    int half;               /* 1: expression and simulation targets RGBA16F (default RGBA32F) */
    int simulate;           /* 1: skin simulation on (default 0: the map is E itself) */
    fl_interp_mode interp;  /* key interpolation (default hermite) */
    fl_sim_params sim;      /* zero = fl_sim_default_params */
    int keep_pixels;        /* 1: keep the package's CPU pixel copies after upload */
    int threads;            /* CPU path: worker threads for compose, interp, sim, displace (0 = all cores) */
    int compose_quantised;  /* CPU path: 1 = maps quantised within FL_COMPOSE_TOLERANCE of each map's
                               max_displacement where the CPU has that kernel (AVX-512): fewer bytes per frame,
                               positions off by up to ~0.06% of the peak and normals by up to ~2° (ICT); default
                               0 = half floats, fl_compose_cpu's bits (docs/DESIGN.md §4.1) */
} fl_face_options;
#define FL_COMPOSE_TOLERANCE (1.0f / 2048)   /* share of a map's peak: half-float rounding at the peak */
typedef struct fl_view {
    float mvp[16];          /* column-major model-view-projection */
    float eye[3];           /* camera position, model space */
    float light[3];         /* unit vector toward the key light, model space */
} fl_view;
fl_status fl_face_create(fl_package *pkg, const fl_face_options *opt /* NULL = defaults */, fl_face **out); /* upload geometry and maps, build the passes */
void fl_face_destroy(fl_face *face);                                 /* free GL objects and memory (NULL is fine) */
int fl_face_weight_count(const fl_face *face);                       /* = map count */
fl_status fl_face_parse_weights(const fl_face *face, const char *spec, float *weights); /* "jawOpen=1,eyeBlinkLeft=0.5" (map, ARKit or expression names; expressions add their weights × W) */
fl_status fl_face_expression_weights(const fl_face *face, const char *name, float *weights); /* weights of a named expression */
fl_status fl_face_set_weights(fl_face *face, const float *weights);  /* hold this expression from now on (drops keys) */
fl_status fl_face_set_weight(fl_face *face, const char *name, float w); /* change one weight by name (FL_E_NAME if unknown) */
fl_status fl_face_key(fl_face *face, float t, const float *weights); /* add a key expression at time t (seconds, increasing) */
fl_status fl_face_update(fl_face *face, float dt);                   /* advance dt seconds: interpolate, compose, simulate */
fl_status fl_face_reset_sim(fl_face *face);                         /* the skin comes to rest on the expression at the next update */
fl_status fl_face_draw(fl_face *face, const fl_view *view);          /* draw the displaced face into the bound framebuffer */
fl_status fl_face_set_lod(fl_face *face, int lod);                   /* level of detail 0..count−1; all share the maps */
void fl_face_view_default(const fl_face *face, int w, int h, float yaw_degrees, fl_view *out); /* frame lod0's bounds from the manifest's forward/up */
void fl_view_orbit(const fl_package *pkg, int w, int h, float yaw_degrees, float pitch_degrees, float distance /* × the framing distance; 0 = 1 */,
                   const float *light /* key light in the camera's frame (x right, y up, z toward the camera), NULL = upper left */,
                   fl_view *out);                                     /* fl_face_view_default = (yaw, 0, 1, NULL) */
fl_status fl_face_read_map(fl_face *face, float *rgba);              /* W×H×4 floats of the final map (row 0 top) */
fl_status fl_face_displaced(fl_face *face, float *pos, float *nrm);  /* current LOD's displaced vertices (GL: transform feedback) */

/* ==== Rendering (docs/DESIGN.md §4.5–4.9) ============================================== */
/* fl_face_draw runs render passes, each skippable: variance shadow map from the key light,
 * irradiance in texture space, its blur by the skin's diffusion profile (subsurface
 * scattering), then the composition (two-lobe skin specular, key/fill/rim + ambient, filmic
 * tone mapping, sRGB) into the bound framebuffer. Lights follow fl_view.light (the key);
 * fill and rim are placed from the camera. */
typedef enum fl_debug_view { FL_DEBUG_NONE = 0, FL_DEBUG_WRINKLES, FL_DEBUG_IRRADIANCE, FL_DEBUG_SHADOW, FL_DEBUG_NORMALS } fl_debug_view;
typedef struct fl_render_options {
    int quality;            /* 0 colour + normals, 1 + normal map and wrinkles, 2 + shadows, 3 + subsurface scattering */
    fl_debug_view debug;    /* draw one intermediate instead of the picture */
    int shadow_size;        /* shadow map texels per side (default 1024) */
    int texture_size;       /* irradiance and scatter texels per side (default: map size, 256..1024) */
    float exposure;         /* scene-linear multiplier before tone mapping (default 1) */
    unsigned skip;          /* passes to skip whatever the quality: bits (1u << FL_STAGE_SHADOW) etc. */
} fl_render_options;
void fl_render_default_options(fl_render_options *o);                /* quality 3, the defaults above */
fl_status fl_face_set_render(fl_face *face, const fl_render_options *o); /* from the next draw on (FL_E_ARGUMENT if out of range) */

/* ==== Animation tracks (schemas/track.schema.json) ====================================== */
/* A track is keys in layered channels that add (speech, emotion, blinks, gaze, head pose).
 * Loading resolves every weight name against the package once (map, ARKit or expression
 * name, the rule of fl_package_find_map); names the package lacks are skipped and listed.
 * fl_face_play composes an expression map only when a key enters a channel's window (at
 * most four keys per channel are held) and otherwise only interpolates the held key maps
 * (each channel with its own mode) and adds the channels: no per-frame composition while
 * keys hold (docs/DESIGN.md §4.1, §4.2). fl_track_weights is the same in weight space: the maps
 * are linear in the weights, so E(t) = Σ_i fl_track_weights(t)_i · A_i·D_i (the test). */
typedef struct fl_track fl_track;
fl_status fl_track_load(const char *path, const fl_package *pkg, fl_track **out); /* read, check and resolve a track.json */
fl_status fl_track_parse(const char *json, size_t len, const char *label, const fl_package *pkg, fl_track **out); /* the same on text in memory */
void fl_track_free(fl_track *track);                                 /* NULL is fine */
float fl_track_duration(const fl_track *track);                      /* seconds ("duration") */
int fl_track_key_count(const fl_track *track);                       /* keys of every channel together */
int fl_track_unresolved_count(const fl_track *track);                /* distinct names the package lacks (skipped) */
const char *fl_track_unresolved_name(const fl_track *track, int i);  /* one of them */
void fl_track_weights(const fl_track *track, float t, float *weights);/* Σ over channels of the interpolated key weights at t (map_count floats) */
void fl_track_pose(const fl_track *track, float t, float pose[3], float gaze[2]); /* head yaw, pitch, roll and gaze yaw, pitch (degrees) at t */
fl_status fl_face_play(fl_face *face, const fl_track *track, float t); /* show the track at time t (s): key maps, interpolation, skin sim over t − previous t */
void fl_view_pose(const fl_package *pkg, const float pose[3], fl_view *view); /* turn the head (yaw, pitch, roll in degrees) about its neck pivot */

/* Parts on the face (drawn by fl_face_draw after the skin, when on; default on). */
fl_status fl_face_set_gaze(fl_face *face, int eye /* -1 both, 0 right, 1 left */, float yaw_deg, float pitch_deg); /* |angles| <= 60 */
fl_status fl_face_look_at(fl_face *face, const float point[3]);      /* both eyes toward a model-space point */
fl_status fl_face_part_matrix(fl_face *face, int part, float out[16]); /* part's matrix now (jaw weight and gaze applied) */
void fl_face_set_parts(fl_face *face, int on);                       /* draw the parts (1) or not (0) */
/* The lids follow the gaze (default on): looking up adds the package's eyeLookUp (else
 * eyeWide, else a negative eyeBlink) per eye, looking down eyeLookDown (else eyeBlink), by
 * documented gains (runtime/src/fl_gaze_lids.c), to the weights the face composes. */
void fl_face_set_lids_follow_gaze(fl_face *face, int on);

/* ==== Stats ============================================================================ */
/* Every stage is timed with CPU clocks and (GL passes) GL timer queries; the CPU time of a
 * GL stage includes waiting for its result. Memory counts the bytes of every texture and
 * buffer the face allocated, on the CPU and on the GPU. */
typedef enum fl_stage { FL_STAGE_COMPOSE, FL_STAGE_INTERP, FL_STAGE_SIM, FL_STAGE_DISPLACE,
                        FL_STAGE_DRAW,        /* the final composition into the bound framebuffer */
                        FL_STAGE_SHADOW, FL_STAGE_IRRADIANCE, FL_STAGE_BLUR, FL_STAGE_WRINKLES,   /* render passes */
                        FL_STAGE_PARTS,       /* eyes, teeth, tongue, mouth cavity (after the composition) */
                        FL_STAGE_COUNT } fl_stage;
typedef struct fl_stage_stats {
    const char *name;       /* "compose", "interp", "sim", "displace", "draw", "shadow", "irradiance", "blur", "wrinkles" */
    long count;             /* times run */
    double cpu_avg_ms, cpu_min_ms, cpu_max_ms;
    double gpu_avg_ms, gpu_min_ms, gpu_max_ms;   /* 0 when the stage ran on the CPU */
    double proc_avg_ms;     /* process CPU time (all threads) per run: the work, where cpu_* (wall) waits for a busy machine */
} fl_stage_stats;
typedef struct fl_stats {
    fl_stage_stats stage[FL_STAGE_COUNT];
    size_t cpu_bytes;       /* face's own arrays + the package's remaining pixel copies */
    size_t gpu_bytes;       /* textures + buffers the face allocated */
    int textures, buffers;  /* how many */
} fl_stats;
void fl_face_stats(const fl_face *face, fl_stats *out);              /* per-stage avg/min/max and memory */
void fl_face_stats_reset(fl_face *face);                             /* forget the timings so far */

#ifdef __cplusplus
}
#endif
#endif /* FACELIB_H */
