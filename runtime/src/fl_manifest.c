/* fl_manifest.c: the rules of schemas/package.schema.json and schemas/expressions.schema.json,
 * in C: required fields, JSON types, enums, ranges, patterns, additionalProperties, the path
 * rule; plus the few checks the runtime needs beyond the schema (region inside the map,
 * unique map names, counts that match the geometry). cJSON in, fl_package fields out. */
#include "fl_internal.h"

#include <cjson/cJSON.h>
#include <ctype.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The schema's $defs/path: 1..255 of [A-Za-z0-9_./-], not absolute, no '..' segment
 * (backslash and drive letters fall outside the character set). */
bool fl_path_ok(const char *p)
{
    size_t n = strlen(p);
    if (n < 1 || n > 255 || p[0] == '/')
        return false;
    for (size_t i = 0; i < n; i++)
        if (!isalnum((unsigned char)p[i]) && !strchr("_./-", p[i]))
            return false;
    for (const char *s = p; *s;) {
        const char *e = strchr(s, '/');
        size_t len = e ? (size_t)(e - s) : strlen(s);
        if (len == 2 && s[0] == '.' && s[1] == '.')
            return false;
        s += len + (e ? 1 : 0);
    }
    return true;
}

/* ---- JSON duplicate keys ---------------------------------------------------------------- */

static int cmp_str_ptr(const void *a, const void *b)
{
    return strcmp(*(const char *const *)a, *(const char *const *)b);
}

const char *fl_json_duplicate_key(const cJSON *node)
{
    if (node == NULL)
        return NULL;
    if (cJSON_IsObject(node)) {
        size_t n = 0;
        for (const cJSON *c = node->child; c; c = c->next)
            n++;
        if (n > 1) { /* sort the keys: O(n log n) even for a hostile object of a million keys */
            const char **keys = malloc(n * sizeof *keys);
            if (keys == NULL)
                return "(out of memory)";
            size_t i = 0;
            for (const cJSON *c = node->child; c; c = c->next)
                keys[i++] = c->string ? c->string : "";
            qsort(keys, n, sizeof *keys, cmp_str_ptr);
            const char *dup = NULL;
            for (i = 1; i < n && !dup; i++)
                if (strcmp(keys[i - 1], keys[i]) == 0)
                    dup = keys[i];
            free(keys);
            if (dup)
                return dup;
        }
    }
    for (const cJSON *c = node->child; c; c = c->next) { /* cJSON caps nesting at 1000 */
        const char *dup = fl_json_duplicate_key(c);
        if (dup)
            return dup;
    }
    return NULL;
}

/* ---- a small checker for the schema's rules --------------------------------------------- */

typedef struct chk {
    const char *file; /* "…/package.json", for messages */
} chk;

static char *dup_str(const char *s)
{
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    if (d)
        memcpy(d, s, n);
    return d;
}

/* additionalProperties: false */
static fl_status only_keys(const chk *c, const cJSON *obj, const char *where, const char *const *keys)
{
    for (const cJSON *m = obj->child; m; m = m->next) {
        bool ok = false;
        for (const char *const *k = keys; *k; k++)
            ok = ok || strcmp(m->string, *k) == 0;
        if (!ok)
            return fl_fail(FL_E_MANIFEST_UNKNOWN, "%s: %s has '%s', which the schema does not allow", c->file, where,
                           m->string);
    }
    return FL_OK;
}

/* Fetches obj[key] of JSON type `type` (cJSON_String, …); required -> MISSING if absent. */
static fl_status member(const chk *c, const cJSON *obj, const char *where, const char *key, int type, bool required,
                        const cJSON **out)
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, key);
    *out = v;
    if (v == NULL)
        return required ? fl_fail(FL_E_MANIFEST_MISSING, "%s: %s needs '%s'", c->file, where, key) : FL_OK;
    static const char *names[] = {[cJSON_String] = "a string", [cJSON_Number] = "a number",
                                  [cJSON_Array] = "an array", [cJSON_Object] = "an object"};
    if ((v->type & 0xFF) != type)
        return fl_fail(FL_E_MANIFEST_TYPE, "%s: %s.%s must be %s", c->file, where, key, names[type]);
    return FL_OK;
}

static bool is_integer(const cJSON *v) { return cJSON_IsNumber(v) && isfinite(v->valuedouble) && v->valuedouble == floor(v->valuedouble); }

static fl_status int_in(const chk *c, const cJSON *v, const char *what, double lo, double hi)
{
    if (!cJSON_IsNumber(v))
        return fl_fail(FL_E_MANIFEST_TYPE, "%s: %s must be an integer", c->file, what);
    if (!is_integer(v))
        return fl_fail(FL_E_MANIFEST_TYPE, "%s: %s must be an integer, is %g", c->file, what, v->valuedouble);
    if (v->valuedouble < lo || v->valuedouble > hi)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: %s = %g, allowed %g..%g", c->file, what, v->valuedouble, lo, hi);
    return FL_OK;
}

static fl_status enum_of(const chk *c, const cJSON *v, const char *what, const char *const *options, int *index)
{
    for (int i = 0; options[i]; i++)
        if (strcmp(v->valuestring, options[i]) == 0) {
            if (index)
                *index = i;
            return FL_OK;
        }
    return fl_fail(FL_E_MANIFEST_VALUE, "%s: %s = \"%s\" is not one the schema allows", c->file, what, v->valuestring);
}

/* Name patterns: ^[A-Za-z0-9_.-]{1,max}$, optionally first char alphanumeric. */
static bool name_ok(const char *s, size_t max, bool alnum_first)
{
    size_t n = strlen(s);
    if (n < 1 || n > max || (alnum_first && !isalnum((unsigned char)s[0])))
        return false;
    for (size_t i = 0; i < n; i++)
        if (!isalnum((unsigned char)s[i]) && !strchr("_.-", s[i]))
            return false;
    return true;
}

static bool facs_ok(const char *s) /* ^AU[0-9]{1,2}[LR]?$ */
{
    if (strncmp(s, "AU", 2) != 0 || !isdigit((unsigned char)s[2]))
        return false;
    const char *p = s + 3;
    if (isdigit((unsigned char)*p))
        p++;
    if (*p == 'L' || *p == 'R')
        p++;
    return *p == 0;
}

static fl_status path_member(const chk *c, const cJSON *obj, const char *where, const char *key, bool required,
                             char **out)
{
    const cJSON *v;
    fl_status st = member(c, obj, where, key, cJSON_String, required, &v);
    if (st != FL_OK || v == NULL)
        return st;
    if (!fl_path_ok(v->valuestring))
        return fl_fail(FL_E_PATH_INVALID, "%s: %s.%s = '%s': paths are relative, inside the package, without '..' "
                       "or backslashes", c->file, where, key, v->valuestring);
    if ((*out = dup_str(v->valuestring)) == NULL)
        return fl_fail(FL_E_NOMEM, "manifest");
    return FL_OK;
}

static fl_status number_array(const chk *c, const cJSON *a, const char *what, int min_items, int max_items,
                              bool integer, double lo)
{
    int n = cJSON_GetArraySize(a);
    if (n < min_items || n > max_items)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: %s has %d items, allowed %d..%d", c->file, what, n, min_items,
                       max_items);
    for (const cJSON *v = a->child; v; v = v->next) {
        if (!cJSON_IsNumber(v) || (integer && !is_integer(v)))
            return fl_fail(FL_E_MANIFEST_TYPE, "%s: %s items must be %s", c->file, what, integer ? "integers" : "numbers");
        if (v->valuedouble < lo)
            return fl_fail(FL_E_MANIFEST_VALUE, "%s: %s item %g is below %g", c->file, what, v->valuedouble, lo);
    }
    return FL_OK;
}

/* ---- manifest sections ------------------------------------------------------------------ */

static fl_status parse_materials(const chk *c, const cJSON *mats, fl_package *p);

static fl_status parse_geometry(const chk *c, const cJSON *geo, fl_package *p)
{
    static const char *const keys[] = {"lods", "deformation_uv", "vertex_counts", "triangle_counts", "skin_parts",
                                       "bounds", "materials", NULL};
    static const char *const uvs[] = {"TEXCOORD_0", "TEXCOORD_1", NULL};
    const cJSON *v;
    fl_status st;
    if ((st = only_keys(c, geo, "geometry", keys)) != FL_OK)
        return st;
    if ((st = member(c, geo, "geometry", "lods", cJSON_Array, true, &v)) != FL_OK)
        return st;
    int n = cJSON_GetArraySize(v);
    if (n < 1 || n > FL_MAX_LODS)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: geometry.lods has %d entries, allowed 1..%d", c->file, n, FL_MAX_LODS);
    for (int i = 0; i < n; i++) {
        const cJSON *e = cJSON_GetArrayItem(v, i);
        if (!cJSON_IsString(e))
            return fl_fail(FL_E_MANIFEST_TYPE, "%s: geometry.lods[%d] must be a string", c->file, i);
        if (!fl_path_ok(e->valuestring))
            return fl_fail(FL_E_PATH_INVALID, "%s: geometry.lods[%d] = '%s': paths are relative, inside the "
                           "package, without '..' or backslashes", c->file, i, e->valuestring);
        if ((p->lods[i].file = dup_str(e->valuestring)) == NULL)
            return fl_fail(FL_E_NOMEM, "manifest");
        p->lod_count = i + 1;
    }
    if ((st = member(c, geo, "geometry", "deformation_uv", cJSON_String, true, &v)) != FL_OK ||
        (st = enum_of(c, v, "geometry.deformation_uv", uvs, &p->deformation_uv)) != FL_OK)
        return st;
    static const char *const counts[] = {"vertex_counts", "triangle_counts"};
    for (int k = 0; k < 2; k++) {
        if ((st = member(c, geo, "geometry", counts[k], cJSON_Array, false, &v)) != FL_OK)
            return st;
        if (v && (st = number_array(c, v, counts[k], 0, INT_MAX, true, 1)) != FL_OK)
            return st;
    }
    if ((st = member(c, geo, "geometry", "skin_parts", cJSON_Array, false, &v)) != FL_OK)
        return st;
    for (const cJSON *e = v ? v->child : NULL; e; e = e->next)
        if (!cJSON_IsString(e))
            return fl_fail(FL_E_MANIFEST_TYPE, "%s: geometry.skin_parts items must be strings", c->file);
    if ((st = member(c, geo, "geometry", "bounds", cJSON_Array, false, &v)) != FL_OK)
        return st;
    if (v && (st = number_array(c, v, "geometry.bounds", 6, 6, false, -HUGE_VAL)) != FL_OK)
        return st;
    if ((st = member(c, geo, "geometry", "materials", cJSON_Array, false, &v)) != FL_OK ||
        (v && (st = parse_materials(c, v, p)) != FL_OK))
        return st;
    return FL_OK;
}

static fl_status parse_error_obj(const chk *c, const cJSON *e, const char *where)
{
    static const char *const keys[] = {"rms", "max", "rel_rms", "rel_max", "vertices", "uncovered", NULL};
    fl_status st;
    const cJSON *v;
    if ((st = only_keys(c, e, where, keys)) != FL_OK)
        return st;
    for (int i = 0; i < 6; i++) {
        if ((st = member(c, e, where, keys[i], cJSON_Number, i < 4, &v)) != FL_OK)
            return st;
        if (v && i >= 4 && !is_integer(v))
            return fl_fail(FL_E_MANIFEST_TYPE, "%s: %s.%s must be an integer", c->file, where, keys[i]);
        if (v && v->valuedouble < 0)
            return fl_fail(FL_E_MANIFEST_VALUE, "%s: %s.%s must be >= 0", c->file, where, keys[i]);
    }
    return FL_OK;
}

/* maps[i].lod_errors: the map's bake error on each coarser level; read to be checked, not kept
 * (the runtime does not need it: `facelib-bake check` gates it). */
static fl_status parse_lod_errors(const chk *c, const cJSON *m, const char *where, const fl_package *p)
{
    static const char *const keys[] = {"lod", "error", "bound", NULL};
    static const char *const bkeys[] = {"rel_rms", "rel_max", NULL};
    const cJSON *a, *v;
    fl_status st;
    char sub[96];
    if ((st = member(c, m, where, "lod_errors", cJSON_Array, false, &a)) != FL_OK || a == NULL)
        return st;
    int k = 0;
    for (const cJSON *e = a->child; e; e = e->next, k++) {
        snprintf(sub, sizeof sub, "%s.lod_errors[%d]", where, k);
        if (!cJSON_IsObject(e))
            return fl_fail(FL_E_MANIFEST_TYPE, "%s: %s must be an object", c->file, sub);
        if ((st = only_keys(c, e, sub, keys)) != FL_OK ||
            (st = member(c, e, sub, "lod", cJSON_Number, true, &v)) != FL_OK)
            return st;
        if (!is_integer(v) || v->valuedouble < 1 || v->valuedouble >= p->lod_count)
            return fl_fail(FL_E_MANIFEST_VALUE, "%s: %s.lod must be an integer in 1..%d (geometry.lods)", c->file, sub,
                           p->lod_count - 1);
        if ((st = member(c, e, sub, "error", cJSON_Object, true, &v)) != FL_OK)
            return st;
        char esub[112];
        snprintf(esub, sizeof esub, "%s.error", sub);
        if ((st = parse_error_obj(c, v, esub)) != FL_OK ||
            (st = member(c, e, sub, "bound", cJSON_Object, false, &v)) != FL_OK)
            return st;
        snprintf(esub, sizeof esub, "%s.bound", sub);
        if (v && (st = only_keys(c, v, esub, bkeys)) != FL_OK)
            return st;
    }
    return FL_OK;
}

static fl_status parse_map(const chk *c, const cJSON *m, int i, fl_package *p)
{
    static const char *const keys[] = {"name", "file", "source", "arkit", "facs", "region", "max_displacement",
                                       "bake_error", "bake_error_bound", "lod_errors", NULL};
    static const char *const sources[] = {"muscle", "blendshape", "vdm", "expression", NULL};
    char where[48];
    snprintf(where, sizeof where, "maps[%d]", i);
    fl_map *map = &p->maps[i];
    const cJSON *v;
    fl_status st;
    if (!cJSON_IsObject(m))
        return fl_fail(FL_E_MANIFEST_TYPE, "%s: %s must be an object", c->file, where);
    if ((st = only_keys(c, m, where, keys)) != FL_OK)
        return st;
    if ((st = member(c, m, where, "name", cJSON_String, true, &v)) != FL_OK)
        return st;
    if (!name_ok(v->valuestring, 128, false))
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: %s.name '%s' must match [A-Za-z0-9_.-]{1,128}", c->file, where,
                       v->valuestring);
    for (int j = 0; j < i; j++)
        if (strcmp(p->maps[j].name, v->valuestring) == 0)
            return fl_fail(FL_E_MANIFEST_VALUE, "%s: map name '%s' appears twice", c->file, v->valuestring);
    if ((map->name = dup_str(v->valuestring)) == NULL)
        return fl_fail(FL_E_NOMEM, "manifest");
    if ((st = path_member(c, m, where, "file", true, &map->file)) != FL_OK)
        return st;
    int src = 0;
    if ((st = member(c, m, where, "source", cJSON_String, true, &v)) != FL_OK ||
        (st = enum_of(c, v, "source", sources, &src)) != FL_OK)
        return st;
    map->source = (fl_map_source)(FL_SOURCE_MUSCLE + src);
    if ((st = member(c, m, where, "arkit", cJSON_String, false, &v)) != FL_OK)
        return st;
    if (v && (map->arkit = dup_str(v->valuestring)) == NULL)
        return fl_fail(FL_E_NOMEM, "manifest");
    if ((st = member(c, m, where, "facs", cJSON_Array, false, &v)) != FL_OK)
        return st;
    if (v) {
        int n = cJSON_GetArraySize(v);
        if ((map->facs = calloc((size_t)n + 1, sizeof(char *))) == NULL)
            return fl_fail(FL_E_NOMEM, "manifest");
        for (const cJSON *e = v->child; e; e = e->next) {
            if (!cJSON_IsString(e))
                return fl_fail(FL_E_MANIFEST_TYPE, "%s: %s.facs items must be strings", c->file, where);
            if (!facs_ok(e->valuestring))
                return fl_fail(FL_E_MANIFEST_VALUE, "%s: %s.facs '%s' must look like AU12 or AU12L", c->file, where,
                               e->valuestring);
            if ((map->facs[map->facs_count++] = dup_str(e->valuestring)) == NULL)
                return fl_fail(FL_E_NOMEM, "manifest");
        }
    }
    if ((st = member(c, m, where, "region", cJSON_Array, true, &v)) != FL_OK ||
        (st = number_array(c, v, "region", 4, 4, true, 0)) != FL_OK)
        return st;
    for (int k = 0; k < 4; k++)
        map->region[k] = (int)fmin(cJSON_GetArrayItem(v, k)->valuedouble, (double)INT_MAX);
    /* Beyond the schema, what the compose stage relies on: the region lies inside the map. */
    if (map->region[0] > map->region[2] || map->region[1] > map->region[3] || map->region[2] >= p->map_w ||
        map->region[3] >= p->map_h)
        return fl_fail(FL_E_MAP_VALUE, "%s: %s.region [%d, %d, %d, %d] is not inside the %d x %d map", c->file,
                       where, map->region[0], map->region[1], map->region[2], map->region[3], p->map_w, p->map_h);
    if ((st = member(c, m, where, "max_displacement", cJSON_Number, true, &v)) != FL_OK)
        return st;
    if (v->valuedouble < 0)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: %s.max_displacement must be >= 0", c->file, where);
    map->max_displacement = (float)v->valuedouble;
    char sub[96];
    snprintf(sub, sizeof sub, "%s.bake_error", where);
    if ((st = member(c, m, where, "bake_error", cJSON_Object, true, &v)) != FL_OK ||
        (st = parse_error_obj(c, v, sub)) != FL_OK)
        return st;
    if ((st = member(c, m, where, "bake_error_bound", cJSON_Object, false, &v)) != FL_OK)
        return st;
    if (v) {
        static const char *const bkeys[] = {"rel_rms", "rel_max", NULL};
        const cJSON *b;
        snprintf(sub, sizeof sub, "%s.bake_error_bound", where);
        if ((st = only_keys(c, v, sub, bkeys)) != FL_OK ||
            (st = member(c, v, sub, "rel_rms", cJSON_Number, false, &b)) != FL_OK ||
            (st = member(c, v, sub, "rel_max", cJSON_Number, false, &b)) != FL_OK)
            return st;
    }
    return parse_lod_errors(c, m, where, p);
}

static fl_status parse_textures(const chk *c, const cJSON *t, fl_package *p)
{
    static const char *const keys[] = {"color", "normal", "wrinkle_stretch", "wrinkle_compress", NULL};
    fl_status st = only_keys(c, t, "textures", keys);
    for (int i = 0; st == FL_OK && i < FL_TEX_COUNT; i++)
        st = path_member(c, t, "textures", keys[i], i == FL_TEX_COLOR, &p->textures[i].file);
    return st;
}

static const char *const material_names[] = {"skin", "eye", "teeth", "gums", "tongue", "mouth", "lashes", "hidden", NULL};

/* parts[i]: the entry's fields into p->parts[i]; its files must exist inside the package
 * (fl_part_load.c reads them). */
static fl_status parse_parts(const chk *c, const cJSON *parts, fl_package *p)
{
    static const char *const keys[] = {"name", "kind", "file", "matrix", "material", "texture", "follows", NULL};
    static const char *const kinds[] = {"eye", "teeth_upper", "teeth_lower", "gums_upper", "gums_lower", "tongue",
                                        "mouth", "mouth_lower", "other", NULL};
    static const char *const follows[] = {"skull", "jaw", "gaze", NULL};
    /* the material and motion a kind has when the entry does not say */
    static const fl_part_material kind_material[] = {FL_MAT_EYE, FL_MAT_TEETH, FL_MAT_TEETH, FL_MAT_GUMS, FL_MAT_GUMS,
                                                FL_MAT_TONGUE, FL_MAT_MOUTH, FL_MAT_MOUTH, FL_MAT_SKIN};
    static const fl_part_follows kind_follows[] = {FL_FOLLOW_GAZE, FL_FOLLOW_SKULL, FL_FOLLOW_JAW, FL_FOLLOW_SKULL,
                                                   FL_FOLLOW_JAW, FL_FOLLOW_JAW, FL_FOLLOW_SKULL, FL_FOLLOW_JAW,
                                                   FL_FOLLOW_SKULL};
    int n = cJSON_GetArraySize(parts);
    if (n > FL_MAX_PARTS)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: %d parts, this library draws at most %d", c->file, n, FL_MAX_PARTS);
    if (n > 0 && (p->parts = calloc((size_t)n, sizeof(fl_part))) == NULL)
        return fl_fail(FL_E_NOMEM, "parts");
    int i = 0;
    for (const cJSON *e = parts->child; e; e = e->next, i++) {
        char where[32];
        snprintf(where, sizeof where, "parts[%d]", i);
        fl_part *q = &p->parts[i];
        p->part_count = i + 1;
        const cJSON *v;
        char *abs = NULL;
        fl_status st;
        int kind = 0, idx = 0;
        if (!cJSON_IsObject(e))
            return fl_fail(FL_E_MANIFEST_TYPE, "%s: %s must be an object", c->file, where);
        if ((st = only_keys(c, e, where, keys)) != FL_OK ||
            (st = member(c, e, where, "name", cJSON_String, true, &v)) != FL_OK)
            return st;
        if ((q->name = dup_str(v->valuestring)) == NULL)
            return fl_fail(FL_E_NOMEM, "parts");
        if ((st = member(c, e, where, "kind", cJSON_String, true, &v)) != FL_OK ||
            (st = enum_of(c, v, "kind", kinds, &kind)) != FL_OK ||
            (st = member(c, e, where, "matrix", cJSON_Array, true, &v)) != FL_OK ||
            (st = number_array(c, v, "matrix", 16, 16, false, -HUGE_VAL)) != FL_OK)
            return st;
        q->kind = (fl_part_kind)(kind + 1);
        for (int k = 0; k < 16; k++)
            q->matrix[k] = (float)cJSON_GetArrayItem(v, k)->valuedouble;
        q->material = kind_material[kind];
        q->follows = kind_follows[kind];
        if ((st = member(c, e, where, "material", cJSON_String, false, &v)) != FL_OK ||
            (v && (st = enum_of(c, v, "material", material_names, &idx)) != FL_OK))
            return st;
        if (v)
            q->material = (fl_part_material)idx;
        if ((st = member(c, e, where, "follows", cJSON_String, false, &v)) != FL_OK ||
            (v && (st = enum_of(c, v, "follows", follows, &idx)) != FL_OK))
            return st;
        if (v)
            q->follows = (fl_part_follows)idx;
        if ((st = path_member(c, e, where, "file", true, &q->file)) != FL_OK ||
            (st = path_member(c, e, where, "texture", false, &q->texture_file)) != FL_OK)
            return st;
        const char *files[2] = {q->file, q->texture_file};
        for (int k = 0; k < 2; k++) {
            if (!files[k])
                continue;
            if ((st = fl_resolve_path(p->dir, files[k], &abs)) != FL_OK)
                return st;
            free(abs);
            abs = NULL;
        }
    }
    return FL_OK;
}

static fl_status vec3_of(const chk *c, const cJSON *obj, const char *where, const char *key, bool required, float out[3])
{
    const cJSON *v;
    fl_status st;
    if ((st = member(c, obj, where, key, cJSON_Array, required, &v)) != FL_OK || !v)
        return st;
    char what[64];
    snprintf(what, sizeof what, "%s.%s", where, key);
    if ((st = number_array(c, v, what, 3, 3, false, -HUGE_VAL)) != FL_OK)
        return st;
    for (int k = 0; k < 3; k++)
        out[k] = (float)cJSON_GetArrayItem(v, k)->valuedouble;
    return FL_OK;
}

/* jaw: after the maps (it names one) */
static fl_status parse_jaw(const chk *c, const cJSON *jaw, fl_package *p)
{
    static const char *const keys[] = {"map", "pivot", "axis", "angle_deg", "fit_rel_rms", NULL};
    const cJSON *v;
    fl_status st;
    if ((st = only_keys(c, jaw, "jaw", keys)) != FL_OK ||
        (st = member(c, jaw, "jaw", "map", cJSON_String, true, &v)) != FL_OK)
        return st;
    p->jaw.map = -1;
    for (int i = 0; i < p->map_count; i++)
        if (strcmp(p->maps[i].name, v->valuestring) == 0)
            p->jaw.map = i;
    if (p->jaw.map < 0)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: jaw.map '%s' is not one of the package's maps", c->file, v->valuestring);
    if ((st = vec3_of(c, jaw, "jaw", "pivot", true, p->jaw.pivot)) != FL_OK ||
        (st = vec3_of(c, jaw, "jaw", "axis", true, p->jaw.axis)) != FL_OK ||
        (st = member(c, jaw, "jaw", "angle_deg", cJSON_Number, true, &v)) != FL_OK)
        return st;
    if (!(v->valuedouble >= -90 && v->valuedouble <= 90))
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: jaw.angle_deg = %g, allowed -90..90", c->file, v->valuedouble);
    p->jaw.angle_deg = (float)v->valuedouble;
    if ((st = member(c, jaw, "jaw", "fit_rel_rms", cJSON_Number, false, &v)) != FL_OK)
        return st;
    if (v && v->valuedouble < 0)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: jaw.fit_rel_rms must be >= 0", c->file);
    float *a = p->jaw.axis, len = sqrtf(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    if (!(len > 1e-6f))
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: jaw.axis has no length", c->file);
    for (int k = 0; k < 3; k++)
        a[k] /= len;
    p->jaw.has = 1;
    return FL_OK;
}

/* geometry.materials: what each _MATERIAL value of lod0 is */
static fl_status parse_materials(const chk *c, const cJSON *mats, fl_package *p)
{
    static const char *const keys[] = {"part", "material", "side", "centre", "axis", "radius", "colour", NULL};
    static const char *const sides[] = {"right", "left", NULL};
    int n = cJSON_GetArraySize(mats);
    if (n > FL_MAX_MATERIALS)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: geometry.materials has %d entries, the schema allows %d", c->file, n,
                       FL_MAX_MATERIALS);
    if (n > 0 && (p->materials = calloc((size_t)n, sizeof(fl_model_material))) == NULL)
        return fl_fail(FL_E_NOMEM, "materials");
    p->material_count = n;
    int i = 0;
    for (const cJSON *e = mats->child; e; e = e->next, i++) {
        char where[48];
        snprintf(where, sizeof where, "geometry.materials[%d]", i);
        const cJSON *v;
        fl_status st;
        int idx = 0;
        fl_model_material *m = &p->materials[i];
        m->side = -1;
        m->colour[0] = m->colour[1] = m->colour[2] = 0.5f;
        if (!cJSON_IsObject(e))
            return fl_fail(FL_E_MANIFEST_TYPE, "%s: %s must be an object", c->file, where);
        if ((st = only_keys(c, e, where, keys)) != FL_OK ||
            (st = member(c, e, where, "part", cJSON_String, true, &v)) != FL_OK ||
            (st = member(c, e, where, "material", cJSON_String, true, &v)) != FL_OK ||
            (st = enum_of(c, v, "material", material_names, &idx)) != FL_OK)
            return st;
        m->material = (fl_part_material)idx;
        if ((st = member(c, e, where, "side", cJSON_String, false, &v)) != FL_OK ||
            (v && (st = enum_of(c, v, "side", sides, &m->side)) != FL_OK) ||
            (st = vec3_of(c, e, where, "centre", false, m->centre)) != FL_OK ||
            (st = vec3_of(c, e, where, "colour", false, m->colour)) != FL_OK ||
            (st = member(c, e, where, "centre", cJSON_Array, false, &v)) != FL_OK)
            return st;
        m->has_centre = v != NULL;
        if ((st = vec3_of(c, e, where, "axis", false, m->axis)) != FL_OK ||
            (st = member(c, e, where, "axis", cJSON_Array, false, &v)) != FL_OK)
            return st;
        m->has_axis = v != NULL;
        float len = sqrtf(m->axis[0] * m->axis[0] + m->axis[1] * m->axis[1] + m->axis[2] * m->axis[2]);
        if (m->has_axis && !(fabsf(len - 1.0f) < 1e-3f))
            return fl_fail(FL_E_MANIFEST_VALUE, "%s: %s.axis must be a unit vector (length %g)", c->file, where, len);
        if ((st = member(c, e, where, "radius", cJSON_Number, false, &v)) != FL_OK) return st;
        if (v && v->valuedouble < 0)
            return fl_fail(FL_E_MANIFEST_VALUE, "%s: %s.radius must be >= 0", c->file, where);
        m->radius = v ? (float)v->valuedouble : 0.0f;
        for (int k = 0; k < 3; k++)
            if (!(m->colour[k] >= 0.0f && m->colour[k] <= 1.0f))
                return fl_fail(FL_E_MANIFEST_VALUE, "%s: %s.colour must be 3 numbers in 0..1 (sRGB)", c->file, where);
    }
    return FL_OK;
}

/* JSON Schema's maxLength counts characters (code points), not bytes. */
static size_t utf8_length(const char *s)
{
    size_t n = 0;
    for (; *s; s++)
        n += ((unsigned char)*s & 0xC0) != 0x80;
    return n;
}

/* "scale": millimetres per unit where the units do not say (estimated at bake). */
static fl_status parse_scale(const chk *c, const cJSON *sc, fl_package *p)
{
    static const char *const keys[] = {"mm_per_unit", "source", NULL};
    const cJSON *v;
    fl_status st;
    if ((st = only_keys(c, sc, "scale", keys)) != FL_OK) return st;
    if ((st = member(c, sc, "scale", "source", cJSON_String, true, &v)) != FL_OK) return st;
    if (utf8_length(v->valuestring) > 256)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: scale.source is longer than 256 characters", c->file);
    if ((st = member(c, sc, "scale", "mm_per_unit", cJSON_Number, true, &v)) != FL_OK) return st;
    if (!(v->valuedouble > 0.0) || !isfinite(v->valuedouble))
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: scale.mm_per_unit must be > 0", c->file);
    p->mm_per_unit = (float)v->valuedouble;
    return FL_OK;
}

static fl_status parse_manifest(const chk *c, const cJSON *root, fl_package *p)
{
    static const char *const keys[] = {"format", "version", "name", "units", "up", "forward", "generator",
                                       "geometry", "map_resolution", "map_precision", "maps", "textures", "parts",
                                       "jaw", "expressions", "muscles", "report", "scale", NULL};
    static const char *const required[] = {"format", "version", "name", "units", "up", "forward", "geometry",
                                           "map_resolution", "map_precision", "maps", "textures", "expressions",
                                           "report", NULL};
    static const char *const units[] = {"mm", "cm", "dm", "m", "in", "unit", NULL};
    static const char *const axes[] = {"+X", "-X", "+Y", "-Y", "+Z", "-Z", NULL};
    static const char *const precisions[] = {"half", "float", NULL};
    const cJSON *v;
    fl_status st;
    if (!cJSON_IsObject(root))
        return fl_fail(FL_E_MANIFEST_TYPE, "%s: the manifest must be a JSON object", c->file);
    for (int i = 0; required[i]; i++)
        if (cJSON_GetObjectItemCaseSensitive(root, required[i]) == NULL)
            return fl_fail(FL_E_MANIFEST_MISSING, "%s: required field '%s' is missing", c->file, required[i]);
    if ((st = only_keys(c, root, "the manifest", keys)) != FL_OK)
        return st;
    if ((st = member(c, root, "manifest", "format", cJSON_String, true, &v)) != FL_OK)
        return st;
    if (strcmp(v->valuestring, "facelib-package") != 0)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: format is \"%s\", expected \"facelib-package\"", c->file, v->valuestring);
    if ((st = member(c, root, "manifest", "version", cJSON_Number, true, &v)) != FL_OK)
        return st;
    if (v->valuedouble != 1)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: format version %g, this library reads version 1", c->file,
                       v->valuedouble);
    if ((st = member(c, root, "manifest", "name", cJSON_String, true, &v)) != FL_OK)
        return st;
    if (!name_ok(v->valuestring, 128, true))
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: name '%s' must match [A-Za-z0-9][A-Za-z0-9_.-]{0,127}", c->file,
                       v->valuestring);
    p->name = dup_str(v->valuestring);
    if ((st = member(c, root, "manifest", "units", cJSON_String, true, &v)) != FL_OK ||
        (st = enum_of(c, v, "units", units, NULL)) != FL_OK)
        return st;
    p->units = dup_str(v->valuestring);
    if ((st = member(c, root, "manifest", "up", cJSON_String, true, &v)) != FL_OK ||
        (st = enum_of(c, v, "up", axes, NULL)) != FL_OK)
        return st;
    p->up = dup_str(v->valuestring);
    if ((st = member(c, root, "manifest", "forward", cJSON_String, true, &v)) != FL_OK ||
        (st = enum_of(c, v, "forward", axes, NULL)) != FL_OK)
        return st;
    p->forward = dup_str(v->valuestring);
    if ((st = member(c, root, "manifest", "generator", cJSON_String, false, &v)) != FL_OK)
        return st;
    if (v && utf8_length(v->valuestring) > 256)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: generator is longer than 256 characters", c->file);
    if (v)
        p->generator = dup_str(v->valuestring);
    if (!p->name || !p->units || !p->up || !p->forward || (v && !p->generator))
        return fl_fail(FL_E_NOMEM, "manifest");
    if ((st = member(c, root, "manifest", "scale", cJSON_Object, false, &v)) != FL_OK ||
        (v && (st = parse_scale(c, v, p)) != FL_OK))
        return st;

    if ((st = member(c, root, "manifest", "geometry", cJSON_Object, true, &v)) != FL_OK ||
        (st = parse_geometry(c, v, p)) != FL_OK)
        return st;
    if ((st = member(c, root, "manifest", "map_resolution", cJSON_Array, true, &v)) != FL_OK ||
        (st = number_array(c, v, "map_resolution", 2, 2, true, -HUGE_VAL)) != FL_OK ||
        (st = int_in(c, cJSON_GetArrayItem(v, 0), "map_resolution[0]", 4, FL_MAX_MAP_SIZE)) != FL_OK ||
        (st = int_in(c, cJSON_GetArrayItem(v, 1), "map_resolution[1]", 4, FL_MAX_MAP_SIZE)) != FL_OK)
        return st;
    p->map_w = (int)cJSON_GetArrayItem(v, 0)->valuedouble;
    p->map_h = (int)cJSON_GetArrayItem(v, 1)->valuedouble;
    int prec = 0;
    if ((st = member(c, root, "manifest", "map_precision", cJSON_String, true, &v)) != FL_OK ||
        (st = enum_of(c, v, "map_precision", precisions, &prec)) != FL_OK)
        return st;
    p->map_half = prec == 0;

    if ((st = member(c, root, "manifest", "maps", cJSON_Array, true, &v)) != FL_OK)
        return st;
    int n = cJSON_GetArraySize(v);
    if (n > FL_MAX_MAPS)
        return fl_fail(FL_E_MANIFEST_VALUE, "%s: %d maps, the schema allows %d", c->file, n, FL_MAX_MAPS);
    if (n > 0 && (p->maps = calloc((size_t)n, sizeof(fl_map))) == NULL)
        return fl_fail(FL_E_NOMEM, "maps");
    for (int i = 0; i < n; i++) {
        p->map_count = i + 1;
        if ((st = parse_map(c, cJSON_GetArrayItem(v, i), i, p)) != FL_OK)
            return st;
    }
    if ((st = member(c, root, "manifest", "textures", cJSON_Object, true, &v)) != FL_OK ||
        (st = parse_textures(c, v, p)) != FL_OK)
        return st;
    if ((st = member(c, root, "manifest", "parts", cJSON_Array, false, &v)) != FL_OK ||
        (v && (st = parse_parts(c, v, p)) != FL_OK))
        return st;
    if ((st = member(c, root, "manifest", "jaw", cJSON_Object, false, &v)) != FL_OK ||
        (v && (st = parse_jaw(c, v, p)) != FL_OK))
        return st;
    if ((st = path_member(c, root, "manifest", "expressions", true, &p->expressions_file)) != FL_OK ||
        (st = path_member(c, root, "manifest", "muscles", false, &p->muscles_file)) != FL_OK ||
        (st = path_member(c, root, "manifest", "report", true, &p->report_file)) != FL_OK)
        return st;
    return FL_OK;
}

/* Manifest counts, when given, must agree with the geometry actually read. */
static fl_status check_counts(const chk *c, const cJSON *root, const fl_package *p)
{
    const cJSON *geo = cJSON_GetObjectItemCaseSensitive(root, "geometry");
    static const char *const keys[] = {"vertex_counts", "triangle_counts"};
    for (int k = 0; k < 2; k++) {
        const cJSON *a = cJSON_GetObjectItemCaseSensitive(geo, keys[k]);
        if (a == NULL)
            continue;
        if (cJSON_GetArraySize(a) != p->lod_count)
            return fl_fail(FL_E_LOD_MISMATCH, "%s: geometry.%s has %d entries for %d LODs", c->file, keys[k],
                           cJSON_GetArraySize(a), p->lod_count);
        for (int i = 0; i < p->lod_count; i++) {
            double want = cJSON_GetArrayItem(a, i)->valuedouble;
            double got = k == 0 ? p->lods[i].vertex_count : p->lods[i].index_count / 3;
            if (want != got)
                return fl_fail(FL_E_LOD_MISMATCH, "%s: geometry.%s[%d] = %g, %s has %g", c->file, keys[k], i, want,
                               p->lods[i].file, got);
        }
    }
    return FL_OK;
}

/* ---- expressions.json (schemas/expressions.schema.json) --------------------------------- */

fl_status fl_expressions_parse(const cJSON *root, const char *file, fl_package *p)
{
    static const char *const keys[] = {"version", "expressions", NULL};
    static const char *const ekeys[] = {"name", "kind", "weights", NULL};
    static const char *const kinds[] = {"shape", "viseme", "emotion", "au", "other", NULL};
    chk c = {file};
    const cJSON *v;
    fl_status st;
    /* Errors in this file get FL_E_EXPRESSIONS, whatever rule they break. */
#define EXPR_TRY(call) do { if ((st = (call)) != FL_OK) return fl_fail(FL_E_EXPRESSIONS, "%s", fl_last_error()); } while (0)
    if (!cJSON_IsObject(root))
        return fl_fail(FL_E_EXPRESSIONS, "%s: must be a JSON object", file);
    EXPR_TRY(only_keys(&c, root, "expressions.json", keys));
    EXPR_TRY(member(&c, root, "expressions.json", "version", cJSON_Number, true, &v));
    if (v->valuedouble != 1)
        return fl_fail(FL_E_EXPRESSIONS, "%s: version %g, expected 1", file, v->valuedouble);
    EXPR_TRY(member(&c, root, "expressions.json", "expressions", cJSON_Array, true, &v));
    int n = cJSON_GetArraySize(v);
    if (n > FL_MAX_EXPRESSIONS)
        return fl_fail(FL_E_EXPRESSIONS, "%s: %d expressions, limit %d", file, n, FL_MAX_EXPRESSIONS);
    if (n > 0 && (p->expressions = calloc((size_t)n, sizeof(fl_expression))) == NULL)
        return fl_fail(FL_E_NOMEM, "expressions");
    int i = 0;
    for (const cJSON *e = v->child; e; e = e->next, i++) {
        char where[40];
        snprintf(where, sizeof where, "expressions[%d]", i);
        fl_expression *x = &p->expressions[i];
        p->expression_count = i + 1;
        const cJSON *f;
        if (!cJSON_IsObject(e))
            return fl_fail(FL_E_EXPRESSIONS, "%s: %s must be an object", file, where);
        EXPR_TRY(only_keys(&c, e, where, ekeys));
        EXPR_TRY(member(&c, e, where, "name", cJSON_String, true, &f));
        if (!name_ok(f->valuestring, 128, false))
            return fl_fail(FL_E_EXPRESSIONS, "%s: %s.name '%s' must match [A-Za-z0-9_.-]{1,128}", file, where,
                           f->valuestring);
        if ((x->name = dup_str(f->valuestring)) == NULL)
            return fl_fail(FL_E_NOMEM, "expressions");
        EXPR_TRY(member(&c, e, where, "kind", cJSON_String, false, &f));
        if (f)
            EXPR_TRY(enum_of(&c, f, "kind", kinds, NULL));
        EXPR_TRY(member(&c, e, where, "weights", cJSON_Object, true, &f));
        if ((x->weights = calloc((size_t)p->map_count + 1, sizeof(float))) == NULL)
            return fl_fail(FL_E_NOMEM, "expressions");
        for (const cJSON *w = f->child; w; w = w->next) {
            if (!name_ok(w->string, 128, false))
                return fl_fail(FL_E_EXPRESSIONS, "%s: %s weight name '%s' must match [A-Za-z0-9_.-]{1,128}",
                               file, where, w->string);
            if (!cJSON_IsNumber(w))
                return fl_fail(FL_E_EXPRESSIONS, "%s: %s weight '%s' must be a number", file, x->name, w->string);
            if (w->valuedouble < -4 || w->valuedouble > 4)
                return fl_fail(FL_E_EXPRESSIONS, "%s: %s weight '%s' = %g, allowed -4..4", file, x->name,
                               w->string, w->valuedouble);
            int m = fl_package_find_map(p, w->string);
            if (m < 0)
                return fl_fail(FL_E_EXPRESSIONS, "%s: expression '%s' names '%s', which is not a map of the package",
                               file, x->name, w->string);
            /* "eyeBlink_L" and "eyeBlinkLeft" in one expression: which would win is arbitrary */
            for (const cJSON *o = f->child; o != w; o = o->next)
                if (fl_package_find_map(p, o->string) == m)
                    return fl_fail(FL_E_EXPRESSIONS, "%s: expression '%s' names map '%s' twice ('%s', '%s')", file,
                                   x->name, p->maps[m].name, o->string, w->string);
            x->weights[m] = (float)w->valuedouble;
        }
    }
#undef EXPR_TRY
    return FL_OK;
}

fl_status fl_manifest_parse(const cJSON *root, const char *label, fl_package *p)
{
    chk c = {label};
    return parse_manifest(&c, root, p);
}

fl_status fl_manifest_counts(const cJSON *root, const char *label, const fl_package *p)
{
    chk c = {label};
    return check_counts(&c, root, p);
}

fl_status fl_manifest_check(const char *text, size_t len, const char *label)
{
    fl_package *p = calloc(1, sizeof *p);
    if (p == NULL)
        return fl_fail(FL_E_NOMEM, "package");
    fl_status st = FL_OK;
    cJSON *root = cJSON_ParseWithLength(text, len);
    const char *dup = NULL;
    if (root == NULL)
        st = fl_fail(FL_E_JSON_SYNTAX, "%s: not valid JSON", label);
    else if ((dup = fl_json_duplicate_key(root)) != NULL)
        st = fl_fail(FL_E_JSON_SYNTAX, "%s: key \"%s\" appears twice in one object", label, dup);
    if (st == FL_OK && (p->dir = dup_str("/nonexistent-package")) == NULL)
        st = fl_fail(FL_E_NOMEM, "package");
    if (st == FL_OK) {
        chk c = {label};
        st = parse_manifest(&c, root, p);
    }
    cJSON_Delete(root);
    fl_package_free(p);
    return st;
}
