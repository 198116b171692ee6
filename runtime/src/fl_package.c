/* fl_package.c: fl_package_load and the package's accessors. The manifest's rules live in
 * fl_manifest.c; here every path is resolved inside the package (realpath), then the glb
 * LODs, the EXR maps, the textures and expressions.json are read; a failure frees everything. */
#define _DEFAULT_SOURCE /* realpath */
#include "fl_internal.h"

#include <cjson/cJSON.h>
#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

/* ---- files and paths ------------------------------------------------------------------- */

fl_status fl_read_file(const char *path, size_t max_bytes, uint8_t **out, size_t *out_len)
{
    *out = NULL;
    *out_len = 0;
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return fl_fail(FL_E_IO, "%s: cannot be opened", path);
    struct stat sb;
    if (fstat(fileno(f), &sb) != 0 || !S_ISREG(sb.st_mode)) {
        fclose(f);
        return fl_fail(FL_E_IO, "%s: not a regular file", path);
    }
    if ((uint64_t)sb.st_size > max_bytes) {
        fclose(f);
        return fl_fail(FL_E_FILE_TOO_LARGE, "%s: %lld bytes, limit %zu", path, (long long)sb.st_size, max_bytes);
    }
    size_t n = (size_t)sb.st_size;
    uint8_t *buf = malloc(n + 1); /* +1: a NUL after JSON text */
    if (buf == NULL) {
        fclose(f);
        return fl_fail(FL_E_NOMEM, "%s: %zu bytes", path, n);
    }
    size_t got = fread(buf, 1, n, f);
    fclose(f);
    if (got != n) {
        free(buf);
        return fl_fail(FL_E_IO, "%s: read %zu of %zu bytes", path, got, n);
    }
    buf[n] = 0;
    *out = buf;
    *out_len = n;
    return FL_OK;
}
fl_status fl_resolve_path(const char *pkg_dir, const char *rel, char **out_abs)
{
    *out_abs = NULL;
    if (!fl_path_ok(rel))
        return fl_fail(FL_E_PATH_INVALID, "%s/package.json: path '%s' must be relative, inside the package, "
                       "without '..' or backslashes", pkg_dir, rel);
    size_t n = strlen(pkg_dir) + strlen(rel) + 2;
    char *joined = malloc(n);
    if (joined == NULL)
        return fl_fail(FL_E_NOMEM, "path");
    snprintf(joined, n, "%s/%s", pkg_dir, rel);
    char *real = realpath(joined, NULL);
    if (real == NULL) {
        fl_status st = fl_fail(FL_E_IO, "%s: missing (named in package.json)", joined);
        free(joined);
        return st;
    }
    size_t dl = strlen(pkg_dir);
    if (strcmp(real, pkg_dir) == 0) {
        fl_status st = fl_fail(FL_E_IO, "%s: names the package directory itself, not a file", joined);
        free(joined);
        free(real);
        return st;
    }
    if (strncmp(real, pkg_dir, dl) != 0 || real[dl] != '/') {
        fl_status st = fl_fail(FL_E_PATH_ESCAPES, "%s: resolves to %s, outside the package", joined, real);
        free(joined);
        free(real);
        return st;
    }
    free(joined);
    *out_abs = real;
    return FL_OK;
}

/* ---- map names: "eyeBlinkLeft" and "eyeBlink_L" are the same weight --------------------- */

static bool ends_with_ci(const char *s, size_t n, const char *suffix)
{
    size_t k = strlen(suffix);
    if (n <= k)
        return false;
    for (size_t i = 0; i < k; i++)
        if (tolower((unsigned char)s[n - k + i]) != suffix[i])
            return false;
    return true;
}

/* Canonical form: lower case, a side suffix "_L"/"Left" or "_R"/"Right" becomes "<l" / "<r". */
static void canon_name(const char *s, char *out, size_t cap)
{
    size_t n = strlen(s);
    char side = 0;
    if (ends_with_ci(s, n, "_l") || ends_with_ci(s, n, "_r")) {
        side = (char)tolower((unsigned char)s[n - 1]);
        n -= 2;
    } else if (ends_with_ci(s, n, "left")) {
        side = 'l';
        n -= 4;
    } else if (ends_with_ci(s, n, "right")) {
        side = 'r';
        n -= 5;
    }
    size_t o = 0;
    for (size_t i = 0; i < n && o + 3 < cap; i++)
        out[o++] = (char)tolower((unsigned char)s[i]);
    if (side && o + 3 < cap) {
        out[o++] = '<';
        out[o++] = side;
    }
    out[o] = 0;
}

/* `list` ('+'-separated ARKit names) holds a name whose canonical form is `want`. */
static bool arkit_lists(const char *list, const char *want)
{
    char part[160], have[160];
    while (list && *list) {
        const char *end = strchr(list, '+');
        size_t n = end ? (size_t)(end - list) : strlen(list);
        if (n > 0 && n < sizeof part) {
            memcpy(part, list, n);
            part[n] = 0;
            canon_name(part, have, sizeof have);
            if (strcmp(want, have) == 0)
                return true;
        }
        list = end ? end + 1 : NULL;
    }
    return false;
}

/* The one name rule, shared with Python (authoring/facelib_bake/names.py): exact map name;
 * a blend shape (any non-muscle map) by canonical name; any map by canonical name; a blend
 * shape's, then a muscle's `arkit` field. So in a package with both, eyeBlinkLeft drives
 * the blend shape eyeBlink_L, not the muscle whose arkit field names it. */
int fl_package_find_map(const fl_package *p, const char *name)
{
    if (p == NULL || name == NULL)
        return -1;
    for (int i = 0; i < p->map_count; i++)
        if (strcmp(p->maps[i].name, name) == 0)
            return i;
    char want[160], have[160];
    canon_name(name, want, sizeof want);
    for (int muscles_too = 0; muscles_too < 2; muscles_too++)
        for (int i = 0; i < p->map_count; i++) {
            if (!muscles_too && p->maps[i].source == FL_SOURCE_MUSCLE)
                continue;
            canon_name(p->maps[i].name, have, sizeof have);
            if (strcmp(want, have) == 0)
                return i;
        }
    for (int muscles = 0; muscles < 2; muscles++)
        for (int i = 0; i < p->map_count; i++)
            if ((p->maps[i].source == FL_SOURCE_MUSCLE) == muscles && arkit_lists(p->maps[i].arkit, want))
                return i;
    return -1;
}

/* ---- loading ----------------------------------------------------------------------------- */

static fl_status load_json(const char *path, cJSON **out)
{
    uint8_t *text = NULL;
    size_t len = 0;
    fl_status st = fl_read_file(path, FL_MAX_JSON_BYTES, &text, &len);
    if (st != FL_OK)
        return st;
    const char *end = NULL;
    *out = cJSON_ParseWithOpts((const char *)text, &end, true);
    const char *dup = NULL;
    if (*out == NULL) {
        size_t at = end ? (size_t)(end - (const char *)text) : 0;
        st = fl_fail(FL_E_JSON_SYNTAX, "%s: not valid JSON (near byte %zu)", path, at);
    } else if ((dup = fl_json_duplicate_key(*out)) != NULL) {
        st = fl_fail(FL_E_JSON_SYNTAX, "%s: key \"%s\" appears twice in one object", path, dup);
        cJSON_Delete(*out);
        *out = NULL;
    }
    free(text);
    return st;
}

static fl_status load_lod(fl_package *p, int i)
{
    fl_lod *lod = &p->lods[i];
    char *abs = NULL;
    uint8_t *bytes = NULL;
    size_t len = 0;
    fl_status st = fl_resolve_path(p->dir, lod->file, &abs);
    if (st == FL_OK)
        st = fl_read_file(abs, FL_MAX_FILE_BYTES, &bytes, &len);
    if (st == FL_OK)
        st = fl_glb_parse(bytes, len, abs, lod);
    if (st == FL_OK && p->deformation_uv == 1 && lod->uv1 == NULL)
        st = fl_fail(FL_E_LOD_MISMATCH, "%s: has no TEXCOORD_1, but geometry.deformation_uv says TEXCOORD_1", abs);
    if (st == FL_OK)
        lod->deform_uv = p->deformation_uv == 1 ? lod->uv1 : lod->uv0;
    free(bytes);
    free(abs);
    return st;
}

static fl_status load_contents(fl_package *p, const cJSON *manifest, const char *manifest_path)
{
    fl_status st = FL_OK;
    char *abs = NULL;
    for (int i = 0; st == FL_OK && i < p->lod_count; i++)
        st = load_lod(p, i);
    if (st == FL_OK)
        st = fl_manifest_counts(manifest, manifest_path, p);
    /* The sum before any map is read: a manifest cannot make us allocate without bound. */
    uint64_t map_bytes = (uint64_t)p->map_count * (uint64_t)p->map_w * (uint64_t)p->map_h * 4u * sizeof(float);
    if (st == FL_OK && map_bytes > FL_MAX_MAP_BYTES)
        st = fl_fail(FL_E_MAPS_TOO_LARGE, "%s: %d maps of %d x %d need %.1f GiB as float RGBA, limit %.1f GiB",
                     manifest_path, p->map_count, p->map_w, p->map_h, (double)map_bytes / (1 << 30),
                     (double)FL_MAX_MAP_BYTES / (1 << 30));
    for (int i = 0; st == FL_OK && i < p->map_count; i++) {
        if ((st = fl_resolve_path(p->dir, p->maps[i].file, &abs)) == FL_OK)
            st = fl_exr_read(abs, p->map_w, p->map_h, p->map_half, &p->maps[i].rgba);
        free(abs);
        abs = NULL;
    }
    for (int i = 0; st == FL_OK && i < FL_TEX_COUNT; i++) {
        fl_texture *t = &p->textures[i];
        if (t->file == NULL)
            continue;
        if ((st = fl_resolve_path(p->dir, t->file, &abs)) == FL_OK)
            st = fl_image_read(abs, &t->w, &t->h, &t->rgba);
        free(abs);
        abs = NULL;
    }
    if (st == FL_OK)
        st = fl_parts_load(p);
    const char *const others[] = {p->report_file, p->muscles_file};
    for (int i = 0; st == FL_OK && i < 2; i++) { /* read by other tools; here they must exist inside */
        if (others[i] && (st = fl_resolve_path(p->dir, others[i], &abs)) == FL_OK)
            free(abs);
        abs = NULL;
    }
    if (st == FL_OK && (st = fl_resolve_path(p->dir, p->expressions_file, &abs)) == FL_OK) {
        cJSON *ex = NULL;
        if ((st = load_json(abs, &ex)) == FL_OK)
            st = fl_expressions_parse(ex, abs, p);
        cJSON_Delete(ex);
        free(abs);
    }
    return st;
}

fl_status fl_package_load(const char *dir, fl_package **out)
{
    if (out == NULL)
        return fl_fail(FL_E_ARGUMENT, "fl_package_load: out is NULL");
    *out = NULL;
    if (dir == NULL)
        return fl_fail(FL_E_ARGUMENT, "fl_package_load: dir is NULL");
    fl_package *p = calloc(1, sizeof *p);
    if (p == NULL)
        return fl_fail(FL_E_NOMEM, "package");
    if ((p->dir = realpath(dir, NULL)) == NULL) {
        free(p);
        return fl_fail(FL_E_IO, "%s: no such package directory", dir);
    }
    size_t n = strlen(p->dir) + sizeof "/package.json";
    char *mpath = malloc(n);
    if (mpath == NULL) {
        fl_package_free(p);
        return fl_fail(FL_E_NOMEM, "package");
    }
    snprintf(mpath, n, "%s/package.json", p->dir);
    cJSON *root = NULL;
    fl_status st = load_json(mpath, &root);
    if (st == FL_OK)
        st = fl_manifest_parse(root, mpath, p);
    if (st == FL_OK)
        st = load_contents(p, root, mpath);
    cJSON_Delete(root);
    free(mpath);
    if (st != FL_OK) {
        fl_package_free(p);
        return st;
    }
    fl_clear_error();
    *out = p;
    return FL_OK;
}

void fl_package_free(fl_package *p)
{
    if (p == NULL)
        return;
    for (int i = 0; i < p->lod_count; i++) {
        fl_lod_clear(&p->lods[i]);
        free(p->lods[i].file);
    }
    for (int i = 0; i < p->map_count; i++) {
        fl_map *m = &p->maps[i];
        free(m->name); free(m->file); free(m->arkit); free(m->rgba);
        for (int k = 0; k < m->facs_count; k++)
            free(m->facs[k]);
        free(m->facs);
    }
    free(p->maps);
    for (int i = 0; i < FL_TEX_COUNT; i++) {
        free(p->textures[i].file);
        free(p->textures[i].rgba);
    }
    for (int i = 0; i < p->expression_count; i++) {
        free(p->expressions[i].name);
        free(p->expressions[i].weights);
    }
    free(p->expressions);
    fl_parts_free(p);
    free(p->dir); free(p->name); free(p->units); free(p->up); free(p->forward); free(p->generator);
    free(p->expressions_file); free(p->muscles_file); free(p->report_file);
    free(p);
}

/* ---- accessors ----------------------------------------------------------------------------- */

const char *fl_package_name(const fl_package *p) { return p ? p->name : NULL; }
const char *fl_package_units(const fl_package *p) { return p ? p->units : NULL; }
int fl_package_map_is_half(const fl_package *p) { return p && p->map_half; }
int fl_package_map_count(const fl_package *p) { return p ? p->map_count : 0; }
int fl_package_lod_count(const fl_package *p) { return p ? p->lod_count : 0; }
int fl_package_expression_count(const fl_package *p) { return p ? p->expression_count : 0; }

void fl_package_map_size(const fl_package *p, int *w, int *h)
{
    if (w)
        *w = p ? p->map_w : 0;
    if (h)
        *h = p ? p->map_h : 0;
}

fl_status fl_package_map_info(const fl_package *p, int i, fl_map_info *out)
{
    if (p == NULL || out == NULL || i < 0 || i >= p->map_count)
        return fl_fail(FL_E_ARGUMENT, "fl_package_map_info: no map %d", i);
    const fl_map *m = &p->maps[i];
    *out = (fl_map_info){.name = m->name, .arkit = m->arkit, .source = m->source, .facs_count = m->facs_count,
                         .facs = (const char *const *)m->facs, .max_displacement = m->max_displacement};
    memcpy(out->region, m->region, sizeof out->region);
    return FL_OK;
}

const float *fl_package_map_pixels(const fl_package *p, int i)
{
    return p && i >= 0 && i < p->map_count ? p->maps[i].rgba : NULL;
}

fl_status fl_package_lod(const fl_package *p, int lod, fl_mesh_view *out)
{
    if (p == NULL || out == NULL || lod < 0 || lod >= p->lod_count)
        return fl_fail(FL_E_ARGUMENT, "fl_package_lod: no LOD %d", lod);
    const fl_lod *l = &p->lods[lod];
    *out = (fl_mesh_view){l->vertex_count, l->index_count, l->positions, l->normals, l->tangents,
                          l->uv0, l->uv1, l->deform_uv, l->deform, l->indices,
                          l->tangents0 ? l->tangents0 : l->tangents, l->material,
                          l->dnormals ? l->dnormals : l->normals, l->dtangents ? l->dtangents : l->tangents};
    return FL_OK;
}

const char *fl_package_expression_name(const fl_package *p, int i)
{
    return p && i >= 0 && i < p->expression_count ? p->expressions[i].name : NULL;
}

int fl_package_find_expression(const fl_package *p, const char *name)
{
    for (int i = 0; p && name && i < p->expression_count; i++)
        if (strcmp(p->expressions[i].name, name) == 0)
            return i;
    return -1;
}

const float *fl_package_expression_weights(const fl_package *p, int i)
{
    return p && i >= 0 && i < p->expression_count ? p->expressions[i].weights : NULL;
}

fl_status fl_package_texture(const fl_package *p, const char *which, int *w, int *h, const uint8_t **rgba)
{
    static const char *const names[FL_TEX_COUNT] = {"color", "normal", "wrinkle_stretch", "wrinkle_compress"};
    if (p == NULL || which == NULL)
        return fl_fail(FL_E_ARGUMENT, "fl_package_texture: NULL argument");
    for (int i = 0; i < FL_TEX_COUNT; i++)
        if (strcmp(which, names[i]) == 0) {
            const fl_texture *t = &p->textures[i];
            if (t->file == NULL)
                return fl_fail(FL_E_NAME, "%s: the package has no %s texture", p->dir, which);
            if (w)
                *w = t->w;
            if (h)
                *h = t->h;
            if (rgba)
                *rgba = t->rgba;
            return FL_OK;
        }
    return fl_fail(FL_E_NAME, "fl_package_texture: no texture kind '%s'", which);
}

void fl_package_release_pixels(fl_package *p)
{
    if (p == NULL)
        return;
    for (int i = 0; i < p->map_count; i++) {
        free(p->maps[i].rgba);
        p->maps[i].rgba = NULL;
    }
    for (int i = 0; i < FL_TEX_COUNT; i++) {
        free(p->textures[i].rgba);
        p->textures[i].rgba = NULL;
    }
}

size_t fl_package_cpu_bytes(const fl_package *p)
{
    if (p == NULL)
        return 0;
    size_t b = sizeof *p;
    for (int i = 0; i < p->lod_count; i++) {
        const fl_lod *l = &p->lods[i];
        b += (size_t)l->vertex_count * sizeof(float) * (3 + 3 + 4 + 2 + (l->uv1 ? 2 : 0) + 1);
        b += (size_t)l->index_count * sizeof(uint32_t);
    }
    b += (size_t)p->map_count * sizeof(fl_map);
    for (int i = 0; i < p->map_count; i++)
        if (p->maps[i].rgba)
            b += (size_t)p->map_w * (size_t)p->map_h * 4 * sizeof(float);
    for (int i = 0; i < FL_TEX_COUNT; i++)
        if (p->textures[i].rgba)
            b += (size_t)p->textures[i].w * (size_t)p->textures[i].h * 4;
    b += (size_t)p->expression_count * (sizeof(fl_expression) + ((size_t)p->map_count + 1) * sizeof(float));
    return b;
}
