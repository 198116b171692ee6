/* facelib.h: the whole public API of libfacelib, one line per function.
 *
 * libfacelib loads a FaceLib package (DESIGN.md §2), composes expression maps, interpolates
 * key frames, simulates the skin and displaces the face (DESIGN.md §4), on the CPU and in the
 * OpenGL 3.3-core context the application made current.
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
    /* EXR deformation maps */
    FL_E_EXR_READ = 40,         /* truncated or corrupt EXR (header or pixel data) */
    FL_E_EXR_TOO_LARGE = 41,    /* the EXR claims a size above FL_MAX_MAP_SIZE */
    FL_E_EXR_SIZE = 42,         /* the EXR's size differs from map_resolution (mismatched maps) */
    FL_E_EXR_CHANNELS = 43,     /* channels are not exactly R, G, B, A */
    FL_E_EXR_PIXEL_TYPE = 44,   /* channels not all half / all float as map_precision says */
    FL_E_EXR_LAYOUT = 45,       /* tiled/deep/multi-part, or dataWindow != displayWindow */
    FL_E_MAP_VALUE = 46,        /* NaN/Inf texel, or region outside the map */
    /* PNG textures */
    FL_E_IMAGE_READ = 50,       /* a texture cannot be decoded */
    FL_E_IMAGE_TOO_LARGE = 51,  /* a texture is above FL_MAX_TEXTURE_SIZE */
    /* GL, stages, face (R2) */
    FL_E_GL = 100,              /* a GL call failed (shader compile/link, incomplete FBO, …) */
    FL_E_CONTEXT = 101,         /* a GL context could not be created or made current */
    FL_E_UNSUPPORTED = 102,     /* the context lacks something required (version, extension) */
    FL_E_NAME = 103             /* a weight/expression name is not in the package */
    /* R2: add further GL / stage / face codes here, >= 104 */
} fl_status;

const char *fl_status_name(fl_status s);   /* "FL_E_EXR_SIZE" etc.; "FL_E_UNKNOWN" for unknown codes */
const char *fl_last_error(void);           /* message of this thread's last failure ("" if none) */
void fl_clear_error(void);                 /* reset this thread's last error */

/* ==== Limits (loading checks every size against these before allocating) ============= */
#define FL_MAX_FILE_BYTES   (1024u * 1024u * 1024u) /* any single package file, 1 GiB */
#define FL_MAX_JSON_BYTES   (16u * 1024u * 1024u)   /* package.json, expressions.json, glb JSON chunk */
#define FL_MAX_MAP_SIZE     8192                    /* EXR width/height (schema's map_resolution max) */
#define FL_MAX_TEXTURE_SIZE 16384                   /* PNG width/height */
#define FL_MAX_VERTICES     (16u * 1024u * 1024u)   /* per LOD */
#define FL_MAX_INDICES      (3u * 32u * 1024u * 1024u) /* per LOD (32 M triangles) */
#define FL_MAX_MAPS         1024                    /* schema's maps maxItems */
#define FL_MAX_LODS         8                       /* schema's lods maxItems */
#define FL_MAX_EXPRESSIONS  4096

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
int fl_package_find_map(const fl_package *pkg, const char *name);/* index by name or ARKit name (eyeBlinkLeft = eyeBlink_L); -1 */
int fl_package_lod_count(const fl_package *pkg);                /* levels of detail, finest first */
fl_status fl_package_lod(const fl_package *pkg, int lod, fl_mesh_view *out);     /* arrays of one LOD */
int fl_package_expression_count(const fl_package *pkg);         /* entries of expressions.json (0 if none) */
const char *fl_package_expression_name(const fl_package *pkg, int i);            /* name of expression i */
int fl_package_find_expression(const fl_package *pkg, const char *name);         /* index or -1 */
const float *fl_package_expression_weights(const fl_package *pkg, int i);        /* map_count weights, by map index */
fl_status fl_package_texture(const fl_package *pkg, const char *which, int *w, int *h, const uint8_t **rgba); /* "color"/"normal"/"wrinkle_stretch"/"wrinkle_compress"; FL_E_NAME if absent */
void fl_package_release_pixels(fl_package *pkg);                /* free map and texture pixels (after GPU upload) */
size_t fl_package_cpu_bytes(const fl_package *pkg);             /* system memory the package holds now */

/* ==== GL contexts (programs and tests) ================================================= */
/* R2: fl_gl_context_create(FL_GL_OSMESA | FL_GL_EGL | FL_GL_GLFW, w, h), make_current, destroy, loader */

/* ==== Stages (CPU reference + GL pass each) =========================================== */
/* R2: compose (expression map), interpolate (linear / hermite / catmull-rom), skin simulation, displacement */

/* ==== Face object ====================================================================== */
/* R2: fl_face_create, fl_face_set_weights, fl_face_key, fl_face_update, fl_face_draw, fl_face_set_lod, fl_face_destroy */

/* ==== Stats ============================================================================ */
/* R2: fl_face_stats: average/min/max per stage (GL timer queries and CPU clocks), CPU and GPU bytes */

#ifdef __cplusplus
}
#endif
#endif /* FACELIB_H */
