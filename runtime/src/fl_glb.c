/* fl_glb.c: the glb subset of docs/CONTRACTS.md, and nothing else. Every offset and count
 * from the JSON chunk is checked against the BIN chunk (64-bit arithmetic) before a copy. */
#include "fl_internal.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define GLB_MAGIC 0x46546C67u      /* "glTF" */
#define GLB_CHUNK_JSON 0x4E4F534Au /* "JSON" */
#define GLB_CHUNK_BIN 0x004E4942u  /* "BIN\0" */
#define GL_UNSIGNED_INT 5125
#define GL_FLOAT 5126
#define GL_TRIANGLES 4

static uint32_t rd32(const uint8_t *p) { return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24; }

typedef struct glb {
    const char *what;             /* file name for messages */
    const cJSON *accessors, *views;
    const uint8_t *bin;
    uint64_t bin_len;             /* buffers[0].byteLength (<= BIN chunk) */
} glb;

/* A non-negative integer member (JSON number with no fraction); absent -> def. */
static fl_status get_uint(const glb *g, const cJSON *obj, const char *key, int64_t def, int64_t max,
                          int64_t *out)
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, key);
    if (v == NULL) {
        if (def < 0)
            return fl_fail(FL_E_GLB_JSON, "%s: '%s' is missing", g->what, key);
        *out = def;
        return FL_OK;
    }
    if (!cJSON_IsNumber(v) || v->valuedouble < 0 || v->valuedouble > (double)max ||
        v->valuedouble != floor(v->valuedouble))
        return fl_fail(FL_E_GLB_JSON, "%s: '%s' must be an integer in 0..%lld", g->what, key, (long long)max);
    *out = (int64_t)v->valuedouble;
    return FL_OK;
}

/* Only these members are understood; anything else (byteStride, sparse, extensions, …)
 * would change the meaning of the bytes, so it is refused. */
static fl_status only_members(const glb *g, const cJSON *obj, const char *where, const char *const *allowed)
{
    for (const cJSON *m = obj->child; m; m = m->next) {
        bool ok = false;
        for (const char *const *a = allowed; *a; a++)
            ok = ok || strcmp(m->string, *a) == 0;
        if (!ok)
            return fl_fail(FL_E_GLB_UNSUPPORTED, "%s: %s has '%s', outside the FaceLib glb subset",
                           g->what, where, m->string);
    }
    return FL_OK;
}

/* Resolves accessor `index`, checks it is `comps` × componentType `ctype`, and returns a
 * pointer to its tightly packed bytes inside the BIN chunk. */
static fl_status accessor(const glb *g, const cJSON *index_item, const char *attr, int ctype, const char *type,
                          int comps, uint32_t *count, const uint8_t **bytes, const cJSON **acc_out)
{
    static const char *const acc_keys[] = {"bufferView", "byteOffset", "componentType", "count", "type",
                                           "min", "max", "name", "normalized", NULL};
    static const char *const view_keys[] = {"buffer", "byteOffset", "byteLength", "target", "name", NULL};
    fl_status st;
    if (!cJSON_IsNumber(index_item) || index_item->valuedouble < 0 ||
        index_item->valuedouble != floor(index_item->valuedouble) ||
        index_item->valuedouble >= cJSON_GetArraySize(g->accessors))
        return fl_fail(FL_E_GLB_RANGE, "%s: %s names a missing accessor", g->what, attr);
    const cJSON *acc = cJSON_GetArrayItem(g->accessors, (int)index_item->valuedouble);
    if (!cJSON_IsObject(acc))
        return fl_fail(FL_E_GLB_JSON, "%s: accessor of %s is not an object", g->what, attr);
    if ((st = only_members(g, acc, attr, acc_keys)) != FL_OK)
        return st;
    if (cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(acc, "normalized")))
        return fl_fail(FL_E_GLB_UNSUPPORTED, "%s: %s is normalized", g->what, attr);
    int64_t ct, n, view_i, acc_off;
    if ((st = get_uint(g, acc, "componentType", -1, 1 << 20, &ct)) != FL_OK ||
        (st = get_uint(g, acc, "count", -1, INT64_C(1) << 40, &n)) != FL_OK ||
        (st = get_uint(g, acc, "byteOffset", 0, INT64_C(1) << 40, &acc_off)) != FL_OK)
        return st;
    /* The count limit before the byte ranges: a huge mesh is "too large", not "corrupt". */
    uint64_t limit = ctype == GL_UNSIGNED_INT ? FL_MAX_INDICES : FL_MAX_VERTICES;
    if ((uint64_t)n > limit)
        return fl_fail(FL_E_GLB_TOO_LARGE, "%s: %s has %lld entries, limit %llu", g->what, attr, (long long)n,
                       (unsigned long long)limit);
    const cJSON *t = cJSON_GetObjectItemCaseSensitive(acc, "type");
    if (ct != ctype || !cJSON_IsString(t) || strcmp(t->valuestring, type) != 0)
        return fl_fail(FL_E_GLB_COMPONENT, "%s: %s is %s of componentType %lld, expected %s of %d", g->what,
                       attr, cJSON_IsString(t) ? t->valuestring : "?", (long long)ct, type, ctype);
    if (cJSON_GetObjectItemCaseSensitive(acc, "bufferView") == NULL)
        return fl_fail(FL_E_GLB_UNSUPPORTED, "%s: %s has no bufferView", g->what, attr);
    if ((st = get_uint(g, acc, "bufferView", -1, INT32_MAX, &view_i)) != FL_OK)
        return st;
    if (view_i >= cJSON_GetArraySize(g->views))
        return fl_fail(FL_E_GLB_RANGE, "%s: %s names bufferView %lld of %d", g->what, attr, (long long)view_i,
                       cJSON_GetArraySize(g->views));
    const cJSON *view = cJSON_GetArrayItem(g->views, (int)view_i);
    if (!cJSON_IsObject(view))
        return fl_fail(FL_E_GLB_JSON, "%s: bufferView %lld is not an object", g->what, (long long)view_i);
    if ((st = only_members(g, view, "a bufferView", view_keys)) != FL_OK)
        return st;
    int64_t buf, v_off, v_len;
    if ((st = get_uint(g, view, "buffer", -1, INT32_MAX, &buf)) != FL_OK ||
        (st = get_uint(g, view, "byteOffset", 0, INT64_C(1) << 40, &v_off)) != FL_OK ||
        (st = get_uint(g, view, "byteLength", -1, INT64_C(1) << 40, &v_len)) != FL_OK)
        return st;
    if (buf != 0)
        return fl_fail(FL_E_GLB_RANGE, "%s: bufferView of %s uses buffer %lld; the glb has one", g->what, attr,
                       (long long)buf);
    if (v_off % 4 != 0 || acc_off % 4 != 0)
        return fl_fail(FL_E_GLB_UNSUPPORTED, "%s: %s byteOffset is not a multiple of 4", g->what, attr);
    if ((uint64_t)v_off + (uint64_t)v_len > g->bin_len)
        return fl_fail(FL_E_GLB_RANGE, "%s: bufferView of %s (bytes %lld..%lld) runs past the %llu-byte buffer",
                       g->what, attr, (long long)v_off, (long long)(v_off + v_len),
                       (unsigned long long)g->bin_len);
    uint64_t need = (uint64_t)n * (uint64_t)comps * 4u;
    if ((uint64_t)acc_off + need > (uint64_t)v_len)
        return fl_fail(FL_E_GLB_RANGE, "%s: %s needs %llu bytes from offset %lld, its bufferView has %lld",
                       g->what, attr, (unsigned long long)need, (long long)acc_off, (long long)v_len);
    if (n < 1 || n > UINT32_MAX)
        return fl_fail(FL_E_GLB_RANGE, "%s: %s count %lld", g->what, attr, (long long)n);
    *count = (uint32_t)n;
    *bytes = g->bin + v_off + acc_off;
    if (acc_out)
        *acc_out = acc;
    return FL_OK;
}

/* Copies a float attribute; flip_v turns glTF's v_gltf = 1 − v into our v-up convention. */
static fl_status float_attr(const glb *g, const cJSON *attrs, const char *name, const char *type, int comps,
                            uint32_t want_count, bool flip_v, float **out, const cJSON **acc)
{
    uint32_t n = 0;
    const uint8_t *src = NULL;
    fl_status st = accessor(g, cJSON_GetObjectItemCaseSensitive(attrs, name), name, GL_FLOAT, type, comps, &n,
                            &src, acc);
    if (st != FL_OK)
        return st;
    if (n != want_count)
        return fl_fail(FL_E_GLB_RANGE, "%s: %s has %u entries, POSITION has %u", g->what, name, n, want_count);
    size_t k = (size_t)n * (size_t)comps;
    float *f = malloc(k * sizeof(float));
    if (f == NULL)
        return fl_fail(FL_E_NOMEM, "%s: %s", g->what, name);
    memcpy(f, src, k * sizeof(float)); /* glb is little-endian, as is every target we build for */
    for (size_t i = 0; i < k; i++)
        if (!isfinite(f[i])) {
            free(f);
            return fl_fail(FL_E_GLB_VALUE, "%s: %s value %zu is not finite", g->what, name, i);
        }
    if (flip_v)
        for (size_t i = 1; i < k; i += 2)
            f[i] = 1.0f - f[i];
    *out = f;
    return FL_OK;
}

void fl_lod_clear(fl_lod *lod)
{
    free(lod->positions); free(lod->normals); free(lod->tangents); free(lod->uv0); free(lod->uv1);
    free(lod->deform); free(lod->indices); free(lod->tangents0); free(lod->material);
    free(lod->dnormals); free(lod->dtangents);
    char *file = lod->file;
    memset(lod, 0, sizeof *lod);
    lod->file = file;
}

static fl_status parse_json(const glb *gin, const cJSON *root, fl_lod *lod)
{
    static const char *const top_keys[] = {"asset", "scene", "scenes", "nodes", "meshes", "accessors",
                                           "bufferViews", "buffers", "materials", NULL};
    static const char *const attr_keys[] = {"POSITION", "NORMAL", "TANGENT", "TEXCOORD_0", "TEXCOORD_1",
                                            "_DEFORM", "_TANGENT0", "_MATERIAL", "_DNORMAL", "_DTANGENT", NULL};
    static const char *const prim_keys[] = {"attributes", "indices", "mode", "material", NULL};
    glb g = *gin;
    fl_status st;
    if (!cJSON_IsObject(root))
        return fl_fail(FL_E_GLB_JSON, "%s: JSON chunk is not an object", g.what);
    if ((st = only_members(&g, root, "the glTF root", top_keys)) != FL_OK)
        return st;
    const cJSON *asset = cJSON_GetObjectItemCaseSensitive(root, "asset");
    const cJSON *ver = cJSON_GetObjectItemCaseSensitive(asset, "version");
    if (!cJSON_IsString(ver) || strcmp(ver->valuestring, "2.0") != 0)
        return fl_fail(FL_E_GLB_JSON, "%s: asset.version must be \"2.0\"", g.what);
    const cJSON *buffers = cJSON_GetObjectItemCaseSensitive(root, "buffers");
    if (!cJSON_IsArray(buffers) || cJSON_GetArraySize(buffers) != 1)
        return fl_fail(FL_E_GLB_UNSUPPORTED, "%s: expected exactly one buffer (the BIN chunk)", g.what);
    const cJSON *b0 = cJSON_GetArrayItem(buffers, 0);
    if (cJSON_GetObjectItemCaseSensitive(b0, "uri") != NULL)
        return fl_fail(FL_E_GLB_UNSUPPORTED, "%s: buffer has a uri; only the embedded BIN chunk is read", g.what);
    int64_t blen;
    if ((st = get_uint(&g, b0, "byteLength", -1, INT64_C(1) << 40, &blen)) != FL_OK)
        return st;
    if ((uint64_t)blen > g.bin_len)
        return fl_fail(FL_E_GLB_RANGE, "%s: buffer byteLength %lld exceeds the BIN chunk's %llu bytes", g.what,
                       (long long)blen, (unsigned long long)g.bin_len);
    g.bin_len = (uint64_t)blen;
    g.accessors = cJSON_GetObjectItemCaseSensitive(root, "accessors");
    g.views = cJSON_GetObjectItemCaseSensitive(root, "bufferViews");
    if (!cJSON_IsArray(g.accessors) || !cJSON_IsArray(g.views))
        return fl_fail(FL_E_GLB_JSON, "%s: accessors and bufferViews must be arrays", g.what);

    /* Nodes place the mesh; a transform would move it away from the positions we use. */
    static const char *const node_keys[] = {"mesh", "name", NULL};
    static const char *const mesh_keys[] = {"primitives", "name", NULL};
    const cJSON *nodes = cJSON_GetObjectItemCaseSensitive(root, "nodes");
    for (const cJSON *nd = cJSON_IsArray(nodes) ? nodes->child : NULL; nd; nd = nd->next)
        if (!cJSON_IsObject(nd) || (st = only_members(&g, nd, "a node", node_keys)) != FL_OK)
            return cJSON_IsObject(nd) ? st : fl_fail(FL_E_GLB_JSON, "%s: a node is not an object", g.what);
    const cJSON *meshes = cJSON_GetObjectItemCaseSensitive(root, "meshes");
    if (!cJSON_IsArray(meshes) || cJSON_GetArraySize(meshes) != 1)
        return fl_fail(FL_E_GLB_UNSUPPORTED, "%s: expected exactly one mesh", g.what);
    const cJSON *mesh0 = cJSON_GetArrayItem(meshes, 0);
    if (!cJSON_IsObject(mesh0))
        return fl_fail(FL_E_GLB_JSON, "%s: the mesh is not an object", g.what);
    if ((st = only_members(&g, mesh0, "the mesh", mesh_keys)) != FL_OK)
        return st;
    const cJSON *prims = cJSON_GetObjectItemCaseSensitive(mesh0, "primitives");
    if (!cJSON_IsArray(prims) || cJSON_GetArraySize(prims) != 1)
        return fl_fail(FL_E_GLB_UNSUPPORTED, "%s: expected exactly one primitive", g.what);
    const cJSON *prim = cJSON_GetArrayItem(prims, 0);
    if (!cJSON_IsObject(prim))
        return fl_fail(FL_E_GLB_JSON, "%s: primitive is not an object", g.what);
    if ((st = only_members(&g, prim, "the primitive", prim_keys)) != FL_OK)
        return st;
    int64_t mode;
    if ((st = get_uint(&g, prim, "mode", GL_TRIANGLES, 1 << 16, &mode)) != FL_OK)
        return st;
    if (mode != GL_TRIANGLES)
        return fl_fail(FL_E_GLB_UNSUPPORTED, "%s: primitive mode %lld, only triangles (4)", g.what, (long long)mode);
    const cJSON *attrs = cJSON_GetObjectItemCaseSensitive(prim, "attributes");
    if (!cJSON_IsObject(attrs))
        return fl_fail(FL_E_GLB_JSON, "%s: primitive has no attributes", g.what);
    if ((st = only_members(&g, attrs, "the attributes", attr_keys)) != FL_OK)
        return st;
    static const char *const required[] = {"POSITION", "NORMAL", "TANGENT", "TEXCOORD_0"};
    for (int i = 0; i < 4; i++)
        if (cJSON_GetObjectItemCaseSensitive(attrs, required[i]) == NULL)
            return fl_fail(FL_E_GLB_JSON, "%s: attribute %s is missing", g.what, required[i]);
    if (cJSON_GetObjectItemCaseSensitive(prim, "indices") == NULL)
        return fl_fail(FL_E_GLB_JSON, "%s: primitive has no indices", g.what);

    /* POSITION fixes the vertex count; every other attribute must match it. */
    uint32_t nv = 0;
    const uint8_t *src = NULL;
    const cJSON *pos_acc = NULL;
    if ((st = accessor(&g, cJSON_GetObjectItemCaseSensitive(attrs, "POSITION"), "POSITION", GL_FLOAT, "VEC3", 3,
                       &nv, &src, &pos_acc)) != FL_OK)
        return st;
    if (nv > FL_MAX_VERTICES)
        return fl_fail(FL_E_GLB_TOO_LARGE, "%s: %u vertices, limit %u", g.what, nv, FL_MAX_VERTICES);
    lod->vertex_count = nv;
    if ((st = float_attr(&g, attrs, "POSITION", "VEC3", 3, nv, false, &lod->positions, NULL)) != FL_OK ||
        (st = float_attr(&g, attrs, "NORMAL", "VEC3", 3, nv, false, &lod->normals, NULL)) != FL_OK ||
        (st = float_attr(&g, attrs, "TANGENT", "VEC4", 4, nv, false, &lod->tangents, NULL)) != FL_OK ||
        (st = float_attr(&g, attrs, "TEXCOORD_0", "VEC2", 2, nv, true, &lod->uv0, NULL)) != FL_OK)
        return st;
    if (cJSON_GetObjectItemCaseSensitive(attrs, "TEXCOORD_1") &&
        (st = float_attr(&g, attrs, "TEXCOORD_1", "VEC2", 2, nv, true, &lod->uv1, NULL)) != FL_OK)
        return st;
    /* _TANGENT0: the TEXCOORD_0 frame where TANGENT follows the atlas (normal maps use it) */
    if (cJSON_GetObjectItemCaseSensitive(attrs, "_TANGENT0") &&
        (st = float_attr(&g, attrs, "_TANGENT0", "VEC4", 4, nv, false, &lod->tangents0, NULL)) != FL_OK)
        return st;
    /* _DNORMAL + _DTANGENT: the frame the maps displace in, where it is not NORMAL, TANGENT */
    bool has_dn = cJSON_GetObjectItemCaseSensitive(attrs, "_DNORMAL") != NULL,
         has_dt = cJSON_GetObjectItemCaseSensitive(attrs, "_DTANGENT") != NULL;
    if (has_dn != has_dt)
        return fl_fail(FL_E_GLB_JSON, "%s: %s without %s (the displacement frame needs both)", g.what,
                       has_dn ? "_DNORMAL" : "_DTANGENT", has_dn ? "_DTANGENT" : "_DNORMAL");
    if (has_dn && ((st = float_attr(&g, attrs, "_DNORMAL", "VEC3", 3, nv, false, &lod->dnormals, NULL)) != FL_OK ||
                   (st = float_attr(&g, attrs, "_DTANGENT", "VEC4", 4, nv, false, &lod->dtangents, NULL)) != FL_OK))
        return st;
    if (cJSON_GetObjectItemCaseSensitive(attrs, "_DEFORM")) {
        if ((st = float_attr(&g, attrs, "_DEFORM", "SCALAR", 1, nv, false, &lod->deform, NULL)) != FL_OK)
            return st;
    } else {
        if ((lod->deform = malloc((size_t)nv * sizeof(float))) == NULL)
            return fl_fail(FL_E_NOMEM, "%s: _DEFORM", g.what);
        for (uint32_t i = 0; i < nv; i++)
            lod->deform[i] = 1.0f;
    }
    if (cJSON_GetObjectItemCaseSensitive(attrs, "_MATERIAL") &&
        (st = float_attr(&g, attrs, "_MATERIAL", "SCALAR", 1, nv, false, &lod->material, NULL)) != FL_OK)
        return st;
    for (uint32_t i = 0; lod->material && i < nv; i++)
        if (!(lod->material[i] >= 0 && lod->material[i] < FL_MAX_MATERIALS) || lod->material[i] != floorf(lod->material[i]))
            return fl_fail(FL_E_GLB_VALUE, "%s: _MATERIAL of vertex %u is %g, must be an integer 0..%d", g.what, i,
                           lod->material[i], FL_MAX_MATERIALS - 1);
    /* The frame the maps are baked in (CONTRACTS.md): N and T unit, T ⟂ N, w = ±1. The
     * runtime never recomputes it, so a broken one would silently bend every displacement. */
    const float tol = 1e-3f;
    for (uint32_t i = 0; i < nv; i++) {
        const float *n = lod->normals + 3 * i, *t = lod->tangents + 4 * i;
        float nn = n[0] * n[0] + n[1] * n[1] + n[2] * n[2], tt = t[0] * t[0] + t[1] * t[1] + t[2] * t[2];
        float nt = n[0] * t[0] + n[1] * t[1] + n[2] * t[2];
        if (fabsf(nn - 1) > tol || fabsf(tt - 1) > tol || fabsf(nt) > tol)
            return fl_fail(FL_E_GLB_VALUE, "%s: vertex %u has |N| = %g, |T| = %g, N.T = %g (unit and orthogonal wanted)",
                           g.what, i, sqrtf(nn), sqrtf(tt), nt);
        if (t[3] != 1.0f && t[3] != -1.0f)
            return fl_fail(FL_E_GLB_VALUE, "%s: TANGENT.w of vertex %u is %g, must be +1 or -1", g.what, i, t[3]);
        if (lod->dnormals) {
            const float *dn = lod->dnormals + 3 * i, *dt = lod->dtangents + 4 * i;
            float a = dn[0] * dn[0] + dn[1] * dn[1] + dn[2] * dn[2], b = dt[0] * dt[0] + dt[1] * dt[1] + dt[2] * dt[2];
            float c = dn[0] * dt[0] + dn[1] * dt[1] + dn[2] * dt[2];
            if (fabsf(a - 1) > tol || fabsf(b - 1) > tol || fabsf(c) > tol || (dt[3] != 1.0f && dt[3] != -1.0f))
                return fl_fail(FL_E_GLB_VALUE, "%s: _DNORMAL/_DTANGENT of vertex %u: |N| = %g, |T| = %g, N.T = %g, w = %g "
                               "(unit and orthogonal, w = ±1 wanted)", g.what, i, sqrtf(a), sqrtf(b), c, dt[3]);
        }
        const float *t0 = lod->tangents0 ? lod->tangents0 + 4 * i : NULL;
        if (t0) {
            float t0t0 = t0[0] * t0[0] + t0[1] * t0[1] + t0[2] * t0[2], nt0 = n[0] * t0[0] + n[1] * t0[1] + n[2] * t0[2];
            if (fabsf(t0t0 - 1) > tol || fabsf(nt0) > tol || (t0[3] != 1.0f && t0[3] != -1.0f))
                return fl_fail(FL_E_GLB_VALUE, "%s: _TANGENT0 of vertex %u: |T| = %g, N.T = %g, w = %g (unit, ⟂ N, w = ±1 wanted)",
                               g.what, i, sqrtf(t0t0), nt0, t0[3]);
        }
    }
    const cJSON *mn = cJSON_GetObjectItemCaseSensitive(pos_acc, "min"),
                *mx = cJSON_GetObjectItemCaseSensitive(pos_acc, "max");
    if (cJSON_GetArraySize(mn) != 3 || cJSON_GetArraySize(mx) != 3)
        return fl_fail(FL_E_GLB_JSON, "%s: POSITION needs min and max (3 numbers each)", g.what);
    for (int k = 0; k < 3; k++) {
        const cJSON *a = cJSON_GetArrayItem(mn, k), *b = cJSON_GetArrayItem(mx, k);
        if (!cJSON_IsNumber(a) || !cJSON_IsNumber(b))
            return fl_fail(FL_E_GLB_JSON, "%s: POSITION min/max must be numbers", g.what);
        lod->bounds[k] = (float)a->valuedouble;
        lod->bounds[3 + k] = (float)b->valuedouble;
    }

    /* The declared box must be the data's (glTF requires it; the manifest's bounds and the
     * programs' cameras come from it). */
    for (int k = 0; k < 3; k++) {
        float lo = INFINITY, hi = -INFINITY;
        for (uint32_t i = 0; i < nv; i++) {
            float v = lod->positions[3 * i + (uint32_t)k];
            lo = v < lo ? v : lo;
            hi = v > hi ? v : hi;
        }
        float tol = 1e-5f * fmaxf(1.0f, fmaxf(fabsf(lo), fabsf(hi)));
        if (fabsf(lo - lod->bounds[k]) > tol || fabsf(hi - lod->bounds[3 + k]) > tol)
            return fl_fail(FL_E_GLB_VALUE, "%s: POSITION min/max [%g, %g] on axis %d, the data spans [%g, %g]", g.what,
                           lod->bounds[k], lod->bounds[3 + k], k, lo, hi);
    }

    uint32_t ni = 0;
    if ((st = accessor(&g, cJSON_GetObjectItemCaseSensitive(prim, "indices"), "indices", GL_UNSIGNED_INT,
                       "SCALAR", 1, &ni, &src, NULL)) != FL_OK)
        return st;
    if (ni > FL_MAX_INDICES)
        return fl_fail(FL_E_GLB_TOO_LARGE, "%s: %u indices, limit %u", g.what, ni, FL_MAX_INDICES);
    if (ni % 3 != 0)
        return fl_fail(FL_E_GLB_JSON, "%s: %u indices is not a whole number of triangles", g.what, ni);
    if ((lod->indices = malloc((size_t)ni * sizeof(uint32_t))) == NULL)
        return fl_fail(FL_E_NOMEM, "%s: indices", g.what);
    memcpy(lod->indices, src, (size_t)ni * sizeof(uint32_t));
    lod->index_count = ni;
    for (uint32_t i = 0; i < ni; i++)
        if (lod->indices[i] >= nv)
            return fl_fail(FL_E_GLB_INDEX, "%s: index %u of triangle %u is %u, there are %u vertices", g.what, i % 3,
                           i / 3, lod->indices[i], nv);
    return FL_OK;
}

fl_status fl_glb_parse(const uint8_t *data, size_t len, const char *what, fl_lod *lod)
{
    if (len < 12 || rd32(data) != GLB_MAGIC)
        return fl_fail(FL_E_GLB_HEADER, "%s: not a glb (magic 'glTF' missing)", what);
    if (rd32(data + 4) != 2)
        return fl_fail(FL_E_GLB_HEADER, "%s: glb version %u, expected 2", what, rd32(data + 4));
    if (rd32(data + 8) != len)
        return fl_fail(FL_E_GLB_HEADER, "%s: header says %u bytes, file has %zu (truncated?)", what, rd32(data + 8),
                       len);
    /* Chunks: JSON then BIN, each 8-byte header + padded body, exactly filling the file. */
    uint64_t off = 12;
    const uint8_t *chunk[2] = {NULL, NULL};
    uint64_t clen[2] = {0, 0};
    static const uint32_t ctype[2] = {GLB_CHUNK_JSON, GLB_CHUNK_BIN};
    for (int c = 0; c < 2; c++) {
        if (off + 8 > len)
            return fl_fail(FL_E_GLB_CHUNK, "%s: %s chunk header missing", what, c ? "BIN" : "JSON");
        clen[c] = rd32(data + off);
        if (rd32(data + off + 4) != ctype[c])
            return fl_fail(FL_E_GLB_CHUNK, "%s: chunk %d has type 0x%08x, expected %s", what, c,
                           rd32(data + off + 4), c ? "BIN" : "JSON");
        if (clen[c] % 4 != 0 || off + 8 + clen[c] > len)
            return fl_fail(FL_E_GLB_CHUNK, "%s: %s chunk of %llu bytes at %llu does not fit the %zu-byte file",
                           what, c ? "BIN" : "JSON", (unsigned long long)clen[c], (unsigned long long)off, len);
        chunk[c] = data + off + 8;
        off += 8 + clen[c];
    }
    if (off != len)
        return fl_fail(FL_E_GLB_CHUNK, "%s: %llu bytes after the BIN chunk", what, (unsigned long long)(len - off));
    if (clen[0] > FL_MAX_JSON_BYTES)
        return fl_fail(FL_E_GLB_TOO_LARGE, "%s: JSON chunk of %llu bytes, limit %u", what,
                       (unsigned long long)clen[0], FL_MAX_JSON_BYTES);

    cJSON *root = cJSON_ParseWithLength((const char *)chunk[0], (size_t)clen[0]);
    if (root == NULL)
        return fl_fail(FL_E_GLB_JSON, "%s: JSON chunk does not parse", what);
    glb g = {.what = what, .bin = chunk[1], .bin_len = clen[1]};
    const char *dup = fl_json_duplicate_key(root);
    fl_status st = dup ? fl_fail(FL_E_GLB_JSON, "%s: key \"%s\" appears twice in one object", what, dup)
                       : parse_json(&g, root, lod);
    cJSON_Delete(root);
    if (st != FL_OK)
        fl_lod_clear(lod);
    return st;
}
