/* fl_internal.h: the package as loaded, shared by the loading files (R1) and the GL,
 * stage and face files (R2). Every array is owned by the fl_package and freed by
 * fl_package_free; pixel arrays may be NULL after fl_package_release_pixels. */
#ifndef FL_INTERNAL_H
#define FL_INTERNAL_H

#include "facelib.h"

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

typedef struct fl_lod {
    char *file;                 /* manifest path, relative to the package */
    uint32_t vertex_count;
    uint32_t index_count;       /* 3 × triangle count */
    float *positions;           /* 3 per vertex, model units */
    float *normals;             /* 3 per vertex, unit */
    float *tangents;            /* 4 per vertex: xyz unit ⟂ N, w = ±1; B = w·(N × T) */
    float *tangents0;           /* _TANGENT0: the TEXCOORD_0 frame when TANGENT follows the atlas; else NULL */
    float *dnormals, *dtangents; /* _DNORMAL, _DTANGENT: the frame the maps displace in where it is not NORMAL,
                                    TANGENT (rigid parts in the model axes); else NULL */
    float *uv0;                 /* 2 per vertex, v up (converted from glTF's v_gltf = 1 − v) */
    float *uv1;                 /* 2 per vertex, v up, or NULL when the glb has no TEXCOORD_1 */
    float *deform_uv;           /* alias of uv0 or uv1 (geometry.deformation_uv); not freed */
    float *deform;              /* 1 per vertex: 1 = deformed by maps, 0 = static (all 1 if absent) */
    float *material;            /* 1 per vertex: index into geometry.materials, or NULL (_MATERIAL absent) */
    uint32_t *indices;          /* index_count, each < vertex_count */
    float bounds[6];            /* POSITION min xyz, max xyz */
} fl_lod;

typedef struct fl_map {
    char *name;                 /* weight name */
    char *file;                 /* manifest path */
    fl_map_source source;
    char *arkit;                /* or NULL */
    int facs_count;
    char **facs;
    int region[4];              /* x0, y0, x1, y1 inclusive, y = 0 top row; inside the map */
    float max_displacement;
    float *rgba;                /* W×H×4 float, row 0 top (EXR order); A·RGB = displacement; NULL once released */
} fl_map;

typedef struct fl_texture {
    char *file;                 /* manifest path, NULL when the package has no such texture */
    int w, h;
    uint8_t *rgba;              /* w×h×4, row 0 top (PNG order); NULL once released or absent */
} fl_texture;

enum { FL_TEX_COLOR, FL_TEX_NORMAL, FL_TEX_WRINKLE_STRETCH, FL_TEX_WRINKLE_COMPRESS, FL_TEX_COUNT };

typedef struct fl_expression {
    char *name;
    float *weights;             /* map_count weights, by map index (0 for maps it does not name) */
} fl_expression;

typedef struct fl_part {      /* manifest parts[i] with its geometry and texture */
    char *name, *file, *texture_file;
    fl_part_kind kind;
    fl_part_material material;
    fl_part_follows follows;
    float matrix[16];           /* column-major, part space -> model space */
    fl_lod mesh;                /* the part's glb (same subset as the face's) */
    fl_texture texture;         /* rgba NULL when the part names none (or released) */
} fl_part;

typedef struct fl_model_material {  /* geometry.materials[i]: what _MATERIAL = i is */
    fl_part_material material;
    int side;                   /* eyes: 0 right, 1 left, -1 none */
    float centre[3];            /* eyes: centre of rotation (has_centre) */
    float axis[3];              /* eyes: unit rest gaze direction (has_axis; else the package's forward) */
    float radius;
    int has_centre, has_axis;
    float colour[3];            /* sRGB albedo (the colour texture does not hold these parts) */
} fl_model_material;

struct fl_package {
    char *dir;                  /* package directory, as resolved by realpath */
    /* manifest */
    float mm_per_unit;          /* manifest scale.mm_per_unit (0 = not recorded: from units) */
    char *name, *units, *up, *forward, *generator;
    int deformation_uv;         /* 0 = TEXCOORD_0, 1 = TEXCOORD_1 */
    int map_w, map_h;           /* map_resolution */
    bool map_half;              /* map_precision == "half" (pixels are float in memory either way) */
    char *expressions_file, *muscles_file, *report_file; /* manifest paths; muscles NULL if absent */
    /* contents */
    int lod_count;
    fl_lod lods[FL_MAX_LODS];
    int map_count;
    fl_map *maps;
    fl_texture textures[FL_TEX_COUNT];
    int expression_count;
    fl_expression *expressions;
    int part_count;
    fl_part *parts;
    fl_jaw jaw;                 /* has = 0 when the manifest has no jaw */
    int material_count;
    fl_model_material *materials;
};

/* fl_error.c: record this thread's error; returns code so callers can `return fl_fail(...)` */
fl_status fl_fail(fl_status code, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;

/* fl_package.c: a path resolved inside the package (realpath) and a whole file read with a
 * size limit */
fl_status fl_resolve_path(const char *pkg_dir, const char *rel, char **out_abs);
fl_status fl_read_file(const char *path, size_t max_bytes, uint8_t **out, size_t *out_len);

/* fl_manifest.c: the schemas' rules on parsed JSON (label names the file in messages) */
struct cJSON;
bool fl_path_ok(const char *rel);   /* $defs/path: relative, no '..', no backslash, [A-Za-z0-9_./-] */
fl_status fl_manifest_parse(const struct cJSON *root, const char *label, fl_package *p);
fl_status fl_manifest_counts(const struct cJSON *root, const char *label, const fl_package *p); /* after the LODs */
fl_status fl_expressions_parse(const struct cJSON *root, const char *label, fl_package *p);     /* after the maps */
/* the first key that appears twice in one object anywhere under node, or NULL: readers
 * disagree on which copy wins (cJSON the first, Python the last), so such JSON is refused */
const char *fl_json_duplicate_key(const struct cJSON *node);
/* the manifest rules alone, on text in memory (fuzz target; nothing else is read) */
fl_status fl_manifest_check(const char *text, size_t len, const char *label);

/* fl_glb.c: parse one glb of the CONTRACTS.md subset into lod (fields except file) */
fl_status fl_glb_parse(const uint8_t *data, size_t len, const char *what, fl_lod *lod);
void fl_lod_clear(fl_lod *lod);

/* fl_exr.c: read one deformation map; expects exactly w×h and half/float as said */
fl_status fl_exr_read(const char *path, int w, int h, bool half, float **out_rgba);
/* the same on the file's bytes in memory (path names it in messages; fuzz target) */
fl_status fl_exr_decode(const uint8_t *data, size_t len, const char *path, int w, int h, bool half, float **out_rgba);

/* fl_view.c: the unit vector of a manifest axis ("+Y", "-Z"; anything else +Z) */
void fl_axis_vector(const char *s, float v[3]);

/* fl_eye_turn.c: a model's own eyeballs turned by the gaze (the CPU path's vertices; the GL
 * path does the same in displace.vert). side1: per vertex 0 = not an eye, 1 = the subject's
 * right eyeball, 2 = the left (geometry.materials' side of its _MATERIAL entry, where the
 * entry has a centre); *side1 = NULL when the level has no own eyes. turn: 2 column-major
 * 4x4 (fl_own_eye_matrix of the right eye, then the left). */
fl_status fl_eye_turn_sides(const fl_package *pkg, const fl_mesh_view *m, float **side1);
void fl_eye_turn_cpu(uint32_t n, const float *side1, const float turn[32], float *pos, float *nrm);

/* fl_part_load.c: read every part's glb and texture (after the manifest); free them */
fl_status fl_parts_load(fl_package *p);
void fl_parts_free(fl_package *p);

/* fl_image.c: decode a PNG (or anything stb_image reads) to RGBA8 */
fl_status fl_image_read(const char *path, int *w, int *h, uint8_t **out_rgba);

/* fl_face.c <-> fl_track.c: what track playback needs of a face (E is written by the player) */
struct fl_stats_acc;
struct fl_player;
typedef struct fl_face_private {
    fl_package *pkg;
    int w, h, n, cpu;
    unsigned target_fmt, E_tex;   /* GL path: expression map target and its format */
    float *E;                     /* CPU path: expression map */
    struct fl_stats_acc *stats;
    struct fl_player **player;
} fl_face_private;
fl_face_private fl_face_internals(fl_face *face);
fl_status fl_face_compose_key(fl_face *face, const float *weights, unsigned tex, float *px); /* one key's expression map */
fl_status fl_face_advance_played(fl_face *face, float dt, const float *weights_now);        /* sim + CPU displacement after E was written */
void fl_player_free(struct fl_player *player);
/* fl_skin_sim.c: e_h and γ_h of a sub-step of h seconds (shared by the tiled CPU step) */
void fl_sim_substep_coefficients(const fl_sim_params *p, float h, float *e_h, float *gamma_h);

#endif /* FL_INTERNAL_H */
