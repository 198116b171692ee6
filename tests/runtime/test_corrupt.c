/* test_corrupt.c: bad packages. Each case copies a good package into build/test-data/corrupt/,
 * breaks one thing, and asserts fl_package_load returns that problem's own code, a message
 * naming the file, and no package. Built twice by make test-runtime: plain and ASan+UBSan. */
#define _DEFAULT_SOURCE /* symlink, realpath */
#include "fl_test.h"

#include "facelib.h"

#include <cjson/cJSON.h>
#include <stdint.h>
#include <sys/stat.h>
#include <unistd.h>

static int fl_test_half_base;
static uint32_t rd32le(const uint8_t *p) { uint32_t v; memcpy(&v, p, 4); return v; }
static char base_pkg[1024], extras[1024], work[1024], half_pkg[1024];

static void sh(const char *fmt, const char *a, const char *b)
{
    char cmd[4096];
    snprintf(cmd, sizeof cmd, fmt, a, b);
    if (system(cmd) != 0) {
        fprintf(stderr, "command failed: %s\n", cmd);
        exit(2);
    }
}

/* A fresh copy of the base package for one case; returns its directory. */
static const char *fresh(const char *name)
{
    static char dir[1200];
    snprintf(dir, sizeof dir, "%s/%s", work, name);
    sh("rm -rf '%s' && mkdir -p \"$(dirname '%s')\"", dir, dir);
    sh("cp -R '%s' '%s'", base_pkg, dir);
    return dir;
}

static char *path_in(const char *dir, const char *rel)
{
    static char p[1400];
    snprintf(p, sizeof p, "%s/%s", dir, rel);
    return p;
}

static uint8_t *slurp(const char *path, size_t *len)
{
    FILE *f = fopen(path, "rb");
    if (!f) { fprintf(stderr, "cannot open %s\n", path); exit(2); }
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    uint8_t *b = malloc((size_t)n + 1);
    if (!b || fread(b, 1, (size_t)n, f) != (size_t)n) { fprintf(stderr, "cannot read %s\n", path); exit(2); }
    fclose(f);
    b[n] = 0;
    *len = (size_t)n;
    return b;
}

static void spit(const char *path, const void *data, size_t len)
{
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(data, 1, len, f) != len) { fprintf(stderr, "cannot write %s\n", path); exit(2); }
    fclose(f);
}

/* Loads `dir` expecting failure `want`; the message must name `file_hint`. */
static int cases_run, codes_seen[128];

static void expect(const char *dir, fl_status want, const char *file_hint, const char *what)
{
    cases_run++;
    if ((int)want >= 0 && (int)want < 128)
        codes_seen[want] = 1;
    fl_package *p = (fl_package *)(uintptr_t)1;
    fl_status st = fl_package_load(dir, &p);
    CHECK_MSG(st == want, "%s: got %s, want %s (%s)", what, fl_status_name(st), fl_status_name(want),
              fl_last_error());
    CHECK_MSG(p == NULL, "%s: a failed load must leave no package", what);
    CHECK_MSG(strstr(fl_last_error(), fl_status_name(want)) != NULL, "%s: message '%s'", what, fl_last_error());
    if (file_hint)
        CHECK_MSG(strstr(fl_last_error(), file_hint) != NULL, "%s: message '%s' does not name %s", what,
                  fl_last_error(), file_hint);
    if (st == FL_OK)
        fl_package_free(p);
}

/* ---- manifest edits (cJSON on package.json) ---- */
typedef void (*edit_fn)(cJSON *root);

static void edit_manifest(const char *dir, edit_fn fn)
{
    size_t n;
    char *path = path_in(dir, "package.json");
    uint8_t *text = slurp(path, &n);
    cJSON *root = cJSON_Parse((char *)text);
    free(text);
    if (!root) { fprintf(stderr, "base manifest does not parse\n"); exit(2); }
    fn(root);
    char *out = cJSON_Print(root);
    spit(path, out, strlen(out));
    cJSON_free(out);
    cJSON_Delete(root);
}

static cJSON *map0(cJSON *root) { return cJSON_GetArrayItem(cJSON_GetObjectItem(root, "maps"), 0); }
static const char *map0_file(void)
{
    static char f[512];
    size_t n;
    char *path = path_in(base_pkg, "package.json");
    uint8_t *text = slurp(path, &n);
    cJSON *root = cJSON_Parse((char *)text);
    snprintf(f, sizeof f, "%s", cJSON_GetObjectItem(map0(root), "file")->valuestring);
    cJSON_Delete(root);
    free(text);
    return f;
}
static void set_item(cJSON *obj, const char *key, cJSON *v) { cJSON_DeleteItemFromObject(obj, key); cJSON_AddItemToObject(obj, key, v); }
static void set_str(cJSON *obj, const char *key, const char *v) { set_item(obj, key, cJSON_CreateString(v)); }

static void e_dotdot(cJSON *r) { set_str(map0(r), "file", "../escape/maps/x.exr"); }
static void e_dotdot_mid(cJSON *r) { set_str(map0(r), "file", "maps/../../x.exr"); }
static void e_absolute(cJSON *r) { set_str(map0(r), "file", "/etc/passwd"); }
static void e_backslash(cJSON *r) { set_str(map0(r), "file", "maps\\x.exr"); }
static void e_lod_dotdot(cJSON *r) { cJSON_ReplaceItemInArray(cJSON_GetObjectItem(cJSON_GetObjectItem(r, "geometry"), "lods"), 0, cJSON_CreateString("../lod0.glb")); }
static void e_link(cJSON *r) { set_str(map0(r), "file", "maps/link.exr"); }
static void e_no_res(cJSON *r) { cJSON_DeleteItemFromObject(r, "map_resolution"); }
static void e_no_region(cJSON *r) { cJSON_DeleteItemFromObject(map0(r), "region"); }
static void e_no_color(cJSON *r) { cJSON_DeleteItemFromObject(cJSON_GetObjectItem(r, "textures"), "color"); }
static void e_no_lods(cJSON *r) { cJSON_DeleteItemFromObject(cJSON_GetObjectItem(r, "geometry"), "lods"); }
static void e_version_str(cJSON *r) { set_str(r, "version", "1"); }
static void e_res_frac(cJSON *r) { cJSON_ReplaceItemInArray(cJSON_GetObjectItem(r, "map_resolution"), 0, cJSON_CreateNumber(16.5)); }
static void e_res_huge(cJSON *r) { cJSON_ReplaceItemInArray(cJSON_GetObjectItem(r, "map_resolution"), 0, cJSON_CreateNumber(100000)); }
static void e_units(cJSON *r) { set_str(r, "units", "furlong"); }
static void e_version2(cJSON *r) { cJSON_ReplaceItemInObject(r, "version", cJSON_CreateNumber(2)); }
static void e_unknown(cJSON *r) { cJSON_AddTrueToObject(r, "surprise"); }
static void e_source(cJSON *r) { set_str(map0(r), "source", "magic"); }
static void e_facs(cJSON *r) { cJSON *a = cJSON_CreateArray(); cJSON_AddItemToArray(a, cJSON_CreateString("AU999")); set_item(map0(r), "facs", a); }
static void e_region_out(cJSON *r)
{
    int w = (int)cJSON_GetArrayItem(cJSON_GetObjectItem(r, "map_resolution"), 0)->valuedouble;
    cJSON_ReplaceItemInArray(cJSON_GetObjectItem(map0(r), "region"), 2, cJSON_CreateNumber(w));
}
static void e_dup_name(cJSON *r)
{
    cJSON *maps = cJSON_GetObjectItem(r, "maps");
    cJSON_AddItemToArray(maps, cJSON_Duplicate(map0(r), 1));
}
static void e_counts(cJSON *r)
{
    cJSON *a = cJSON_CreateArray();
    cJSON_AddItemToArray(a, cJSON_CreateNumber(3));
    cJSON_ReplaceItemInObject(cJSON_GetObjectItem(r, "geometry"), "vertex_counts", a);
}
/* issue 11: the jaw must name one of the maps; a part's glb must exist inside the package */
static void e_jaw_map(cJSON *r)
{
    set_item(r, "jaw", cJSON_Parse("{\"map\": \"noSuchMap\", \"pivot\": [0, 0, 0], \"axis\": [1, 0, 0], \"angle_deg\": 10}"));
}
static void e_part_file(cJSON *r)
{
    set_item(r, "parts", cJSON_Parse("[{\"name\": \"eye_left\", \"kind\": \"eye\", \"file\": \"parts/missing.glb\", "
                                     "\"matrix\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}]"));
}
/* 17 maps of 8192² (all naming one file): over FL_MAX_MAP_BYTES before anything is read */
static void e_maps_too_large(cJSON *r)
{
    cJSON_DeleteItemFromObject(r, "jaw");   /* it names a map this case removes */
    cJSON *res = cJSON_CreateArray();
    cJSON_AddItemToArray(res, cJSON_CreateNumber(8192));
    cJSON_AddItemToArray(res, cJSON_CreateNumber(8192));
    set_item(r, "map_resolution", res);
    cJSON *maps = cJSON_GetObjectItem(r, "maps");
    while (cJSON_GetArraySize(maps) > 1)
        cJSON_DeleteItemFromArray(maps, 1);
    for (int i = 0; i < 16; i++) {
        cJSON *m = cJSON_Duplicate(map0(r), 1);
        char name[16];
        snprintf(name, sizeof name, "big%d", i);
        set_str(m, "name", name);
        cJSON_AddItemToArray(maps, m);
    }
}
static void e_dot_file(cJSON *r) { set_str(map0(r), "file", "."); }
static void e_missing_map_file(cJSON *r) { set_str(map0(r), "file", "maps/not-there.exr"); }

static void manifest_cases(void)
{
    static const struct { const char *name; edit_fn fn; fl_status want; } cases[] = {
        {"dotdot", e_dotdot, FL_E_PATH_INVALID},         {"dotdot_mid", e_dotdot_mid, FL_E_PATH_INVALID},
        {"absolute", e_absolute, FL_E_PATH_INVALID},     {"backslash", e_backslash, FL_E_PATH_INVALID},
        {"lod_dotdot", e_lod_dotdot, FL_E_PATH_INVALID}, {"no_map_resolution", e_no_res, FL_E_MANIFEST_MISSING},
        {"no_region", e_no_region, FL_E_MANIFEST_MISSING}, {"no_color", e_no_color, FL_E_MANIFEST_MISSING},
        {"no_lods", e_no_lods, FL_E_MANIFEST_MISSING},   {"version_string", e_version_str, FL_E_MANIFEST_TYPE},
        {"res_fraction", e_res_frac, FL_E_MANIFEST_TYPE}, {"res_huge", e_res_huge, FL_E_MANIFEST_VALUE},
        {"units", e_units, FL_E_MANIFEST_VALUE},         {"version2", e_version2, FL_E_MANIFEST_VALUE},
        {"source", e_source, FL_E_MANIFEST_VALUE},       {"facs", e_facs, FL_E_MANIFEST_VALUE},
        {"dup_name", e_dup_name, FL_E_MANIFEST_VALUE},   {"unknown_field", e_unknown, FL_E_MANIFEST_UNKNOWN},
        {"region_outside", e_region_out, FL_E_MAP_VALUE}, {"vertex_counts", e_counts, FL_E_LOD_MISMATCH},
        {"missing_map_file", e_missing_map_file, FL_E_IO},    {"maps_too_large", e_maps_too_large, FL_E_MAPS_TOO_LARGE},
        {"jaw_map", e_jaw_map, FL_E_MANIFEST_VALUE},          {"part_file", e_part_file, FL_E_IO},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        const char *dir = fresh(cases[i].name);
        edit_manifest(dir, cases[i].fn);
        expect(dir, cases[i].want, "package.json", cases[i].name);
    }
}

static void manifest_not_json(void)
{
    const char *dir = fresh("not_json");
    spit(path_in(dir, "package.json"), "{\"format\": \"facelib-package\", ", 30);
    expect(dir, FL_E_JSON_SYNTAX, "package.json", "not_json");
    /* {"units": "furlong", …, "units": "cm"}: which copy wins depends on the reader */
    dir = fresh("duplicate_key");
    size_t n;
    uint8_t *text = slurp(path_in(dir, "package.json"), &n);
    const char *brace = strchr((char *)text, '{');
    char *dup = malloc(n + 64);
    size_t head = (size_t)(brace - (char *)text) + 1;
    memcpy(dup, text, head);
    int k = snprintf(dup + head, 64, "\"units\": \"furlong\",");
    memcpy(dup + head + (size_t)k, text + head, n - head);
    spit(path_in(dir, "package.json"), dup, n + (size_t)k);
    free(dup);
    free(text);
    expect(dir, FL_E_JSON_SYNTAX, "package.json", "duplicate_key");

    dir = fresh("no_manifest");
    unlink(path_in(dir, "package.json"));
    expect(dir, FL_E_IO, "package.json", "no_manifest");
}

/* A link inside the package pointing out of it is refused even though the name is fine. */
static void symlink_escape(void)
{
    const char *dir = fresh("symlink");
    edit_manifest(dir, e_link);
    char target[1400];
    snprintf(target, sizeof target, "%s/size32.exr", extras);
    CHECK(symlink(target, path_in(dir, "maps/link.exr")) == 0);
    expect(dir, FL_E_PATH_ESCAPES, "link.exr", "symlink");
}

/* ---- EXR files ---- */
static void exr_truncated(void)
{
    const char *m = map0_file();
    size_t n;
    const char *dir = fresh("exr_truncated");
    uint8_t *b = slurp(path_in(dir, m), &n);
    spit(path_in(dir, m), b, n - n / 3); /* header intact, pixel chunks cut */
    expect(dir, FL_E_EXR_READ, m, "exr_truncated");
    dir = fresh("exr_truncated_header");
    spit(path_in(dir, m), b, 40);
    expect(dir, FL_E_EXR_READ, m, "exr_truncated_header");
    dir = fresh("exr_empty");
    spit(path_in(dir, m), b, 0);
    expect(dir, FL_E_EXR_READ, m, "exr_empty");
    free(b);
}

/* Patches a box2i attribute ("dataWindow"/"displayWindow") of the header in place. */
static int patch_box_at(uint8_t *b, size_t n, const char *attr, int32_t x0, int32_t y0, int32_t xmax, int32_t ymax)
{
    size_t al = strlen(attr) + 1;
    for (size_t i = 0; i + al + 6 + 4 + 16 <= n; i++)
        if (memcmp(b + i, attr, al) == 0 && memcmp(b + i + al, "box2i", 6) == 0) {
            int32_t vals[4] = {x0, y0, xmax, ymax};
            memcpy(b + i + al + 6 + 4, vals, 16);
            return 1;
        }
    return 0;
}

static int patch_box(uint8_t *b, size_t n, const char *attr, int32_t xmax, int32_t ymax)
{
    return patch_box_at(b, n, attr, 0, 0, xmax, ymax);
}


static void exr_huge(void)
{
    const char *m = map0_file();
    size_t n;
    const char *dir = fresh("exr_huge");
    uint8_t *b = slurp(path_in(dir, m), &n);
    CHECK(patch_box(b, n, "dataWindow", 99999, 99999) && patch_box(b, n, "displayWindow", 99999, 99999));
    spit(path_in(dir, m), b, n);
    expect(dir, FL_E_EXR_TOO_LARGE, m, "exr_100000x100000");
    free(b);
}

/* Patches the channel list: channel `name` gets pixel type `type` (0 uint, 1 half, 2 float)
 * or, with rename, the name `rename`. */
static int patch_chlist(uint8_t *b, size_t n, char name, int32_t type, char rename)
{
    static const char key[] = "channels\0chlist";
    for (size_t i = 0; i + sizeof key + 4 < n; i++)
        if (memcmp(b + i, key, sizeof key) == 0) {
            size_t q = i + sizeof key + 4, end = q + (size_t)rd32le(b + i + sizeof key);
            while (q < end && q < n && b[q]) {
                size_t nl = strlen((char *)b + q);
                if (nl == 1 && b[q] == (uint8_t)name) {
                    if (rename)
                        b[q] = (uint8_t)rename;
                    else
                        memcpy(b + q + 2, &type, 4);
                    return 1;
                }
                q += nl + 1 + 16;
            }
        }
    return 0;
}

static void exr_header_patches(void)
{
    const char *m = map0_file();
    size_t n;
    const char *dir = fresh("exr_alpha_uint");
    uint8_t *b = slurp(path_in(dir, m), &n);
    uint8_t *c = malloc(n);
    memcpy(c, b, n);
    CHECK(patch_chlist(c, n, 'A', 0, 0));
    spit(path_in(dir, m), c, n);
    expect(dir, FL_E_EXR_PIXEL_TYPE, m, "exr_alpha_uint");

    dir = fresh("exr_green_other_type");
    memcpy(c, b, n);
    int32_t other = fl_test_half_base ? 2 : 1; /* float in a half package, half in a float one */
    CHECK(patch_chlist(c, n, 'G', other, 0));
    spit(path_in(dir, m), c, n);
    expect(dir, FL_E_EXR_PIXEL_TYPE, m, "exr_green_other_type");

    dir = fresh("exr_channel_renamed");
    memcpy(c, b, n);
    CHECK(patch_chlist(c, n, 'R', 0, 'Z'));
    spit(path_in(dir, m), c, n);
    expect(dir, FL_E_EXR_CHANNELS, m, "exr_channel_renamed");

    dir = fresh("exr_smaller_than_manifest");
    memcpy(c, b, n);
    CHECK(patch_box(c, n, "dataWindow", 7, 7) && patch_box(c, n, "displayWindow", 7, 7));
    spit(path_in(dir, m), c, n);
    expect(dir, FL_E_EXR_SIZE, m, "exr_smaller_than_manifest");
    /* the same size, moved: dataWindow must start at (0, 0) and equal displayWindow */
    int w = 0, h = 0;
    {
        fl_package *p = NULL;
        char *base = strdup(base_pkg);
        if (fl_package_load(base, &p) == FL_OK)
            fl_package_map_size(p, &w, &h);
        fl_package_free(p);
        free(base);
    }
    dir = fresh("exr_window_moved");
    memcpy(c, b, n);
    CHECK(patch_box_at(c, n, "dataWindow", 1, 1, w, h) && patch_box_at(c, n, "displayWindow", 1, 1, w, h));
    spit(path_in(dir, m), c, n);
    expect(dir, FL_E_EXR_LAYOUT, m, "exr_window_moved");

    dir = fresh("exr_display_differs");
    memcpy(c, b, n);
    CHECK(patch_box(c, n, "displayWindow", w, h));
    spit(path_in(dir, m), c, n);
    expect(dir, FL_E_EXR_LAYOUT, m, "exr_display_differs");
    free(c);
    free(b);
}

static void copy_extra(const char *dir, const char *extra, const char *m)
{
    char src[1400];
    snprintf(src, sizeof src, "%s/%s", extras, extra);
    sh("cp '%s' '%s'", src, path_in(dir, m));
}

static void exr_kinds(void)
{
    const char *m = map0_file();
    static const struct { const char *extra; fl_status want; } cases[] = {
        {"uint.exr", FL_E_EXR_PIXEL_TYPE}, {"mixed.exr", FL_E_EXR_PIXEL_TYPE}, {"rgb.exr", FL_E_EXR_CHANNELS},
        {"size32.exr", FL_E_EXR_SIZE}, {"nan.exr", FL_E_MAP_VALUE},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        const char *dir = fresh(cases[i].extra);
        copy_extra(dir, cases[i].extra, m);
        expect(dir, cases[i].want, m, cases[i].extra);
    }
    /* A half map where the manifest says float: its own precision mismatch. */
    const char *dir = fresh("half_in_float");
    char src[1400];
    snprintf(src, sizeof src, "%s/maps/jawOpen.exr", half_pkg);
    sh("cp '%s' '%s'", src, path_in(dir, m));
    expect(dir, FL_E_EXR_PIXEL_TYPE, m, "half_in_float");
    dir = fresh("exr_not_exr");
    spit(path_in(dir, m), "P6 this is not an EXR file at all....", 36);
    expect(dir, FL_E_EXR_READ, m, "exr_not_exr");
}

/* ---- glb ---- */
static const char *lod0 = "geometry/lod0.glb";

static uint32_t rd32(const uint8_t *p) { uint32_t v; memcpy(&v, p, 4); return v; }
static void wr32(uint8_t *p, uint32_t v) { memcpy(p, &v, 4); }

/* Rewrites the glb's JSON chunk through fn, keeping the BIN chunk. */
static void edit_glb(const char *dir, edit_fn fn)
{
    size_t n;
    uint8_t *b = slurp(path_in(dir, lod0), &n);
    uint32_t jl = rd32(b + 12);
    char *js = malloc(jl + 1);
    memcpy(js, b + 20, jl);
    js[jl] = 0;
    cJSON *root = cJSON_Parse(js);
    free(js);
    fn(root);
    char *out = cJSON_PrintUnformatted(root);
    cJSON_Delete(root);
    size_t ol = strlen(out), pl = (ol + 3) & ~(size_t)3;
    const uint8_t *bin = b + 20 + jl;
    size_t binl = n - 20 - jl;
    size_t total = 20 + pl + binl;
    uint8_t *g = malloc(total);
    memcpy(g, b, 12);
    wr32(g + 8, (uint32_t)total);
    wr32(g + 12, (uint32_t)pl);
    wr32(g + 16, 0x4E4F534Au);
    memcpy(g + 20, out, ol);
    memset(g + 20 + ol, ' ', pl - ol);
    memcpy(g + 20 + pl, bin, binl);
    spit(path_in(dir, lod0), g, total);
    free(g);
    free(b);
    cJSON_free(out);
}

static cJSON *accessors(cJSON *r) { return cJSON_GetObjectItem(r, "accessors"); }
static cJSON *prim(cJSON *r) { return cJSON_GetArrayItem(cJSON_GetObjectItem(cJSON_GetArrayItem(cJSON_GetObjectItem(r, "meshes"), 0), "primitives"), 0); }
static cJSON *idx_acc(cJSON *r) { return cJSON_GetArrayItem(accessors(r), (int)cJSON_GetObjectItem(prim(r), "indices")->valuedouble); }
static cJSON *pos_acc(cJSON *r) { return cJSON_GetArrayItem(accessors(r), (int)cJSON_GetObjectItem(cJSON_GetObjectItem(prim(r), "attributes"), "POSITION")->valuedouble); }
static cJSON *view_of(cJSON *r, cJSON *acc) { return cJSON_GetArrayItem(cJSON_GetObjectItem(r, "bufferViews"), (int)cJSON_GetObjectItem(acc, "bufferView")->valuedouble); }

static void g_view_long(cJSON *r) { cJSON_ReplaceItemInObject(view_of(r, pos_acc(r)), "byteLength", cJSON_CreateNumber(1e9)); }
static void g_count_long(cJSON *r) { cJSON_ReplaceItemInObject(idx_acc(r), "count", cJSON_CreateNumber(cJSON_GetObjectItem(idx_acc(r), "count")->valuedouble + 3)); }
static void g_acc_missing(cJSON *r) { cJSON_ReplaceItemInObject(prim(r), "indices", cJSON_CreateNumber(999)); }
static void g_u16(cJSON *r) { cJSON_ReplaceItemInObject(idx_acc(r), "componentType", cJSON_CreateNumber(5123)); }
static void g_pos_vec2(cJSON *r) { set_str(pos_acc(r), "type", "VEC2"); }
static void g_stride(cJSON *r) { cJSON_AddNumberToObject(view_of(r, pos_acc(r)), "byteStride", 12); }
static void g_sparse(cJSON *r) { cJSON_AddObjectToObject(pos_acc(r), "sparse"); }
static void g_ext(cJSON *r) { cJSON *a = cJSON_AddArrayToObject(r, "extensionsUsed"); cJSON_AddItemToArray(a, cJSON_CreateString("KHR_draco_mesh_compression")); }
static void g_lines(cJSON *r) { cJSON_ReplaceItemInObject(prim(r), "mode", cJSON_CreateNumber(1)); }
static void g_uri(cJSON *r) { cJSON_AddStringToObject(cJSON_GetArrayItem(cJSON_GetObjectItem(r, "buffers"), 0), "uri", "data.bin"); }
static void g_no_normal(cJSON *r) { cJSON_DeleteItemFromObject(cJSON_GetObjectItem(prim(r), "attributes"), "NORMAL"); }
static void g_no_uv1(cJSON *r) { cJSON_DeleteItemFromObject(cJSON_GetObjectItem(prim(r), "attributes"), "TEXCOORD_1"); }
static void g_two_buffers(cJSON *r) { cJSON_AddItemToArray(cJSON_GetObjectItem(r, "buffers"), cJSON_CreateObject()); }

static void g_huge_count(cJSON *r) { cJSON_ReplaceItemInObject(pos_acc(r), "count", cJSON_CreateNumber(20e6)); }
static void g_node_scale(cJSON *r)
{
    cJSON *sc = cJSON_CreateArray();
    for (int i = 0; i < 3; i++)
        cJSON_AddItemToArray(sc, cJSON_CreateNumber(2));
    cJSON_AddItemToObject(cJSON_GetArrayItem(cJSON_GetObjectItem(r, "nodes"), 0), "scale", sc);
}
static void g_bad_max(cJSON *r) { cJSON_ReplaceItemInArray(cJSON_GetObjectItem(pos_acc(r), "max"), 1, cJSON_CreateNumber(1e3)); }
static void g_morph(cJSON *r) { cJSON_AddArrayToObject(prim(r), "targets"); }
static void g_dup_key(cJSON *r) { cJSON_AddNumberToObject(r, "accessors", 0); }
/* the displacement frame: _DNORMAL needs _DTANGENT; both unit and orthogonal (here _DNORMAL reads the positions) */
static cJSON *attr_of(cJSON *r, const char *name) { return cJSON_GetObjectItem(cJSON_GetObjectItem(prim(r), "attributes"), name); }
static void g_dnormal_alone(cJSON *r)
{
    cJSON_AddNumberToObject(cJSON_GetObjectItem(prim(r), "attributes"), "_DNORMAL", attr_of(r, "NORMAL")->valuedouble);
}
static void g_dframe_not_unit(cJSON *r)
{
    cJSON *a = cJSON_GetObjectItem(prim(r), "attributes");
    cJSON_AddNumberToObject(a, "_DNORMAL", attr_of(r, "POSITION")->valuedouble);
    cJSON_AddNumberToObject(a, "_DTANGENT", attr_of(r, "TANGENT")->valuedouble);
}

static void glb_json_cases(void)
{
    static const struct { const char *name; edit_fn fn; fl_status want; } cases[] = {
        {"glb_view_past_buffer", g_view_long, FL_E_GLB_RANGE}, {"glb_count_past_view", g_count_long, FL_E_GLB_RANGE},
        {"glb_missing_accessor", g_acc_missing, FL_E_GLB_RANGE}, {"glb_u16_indices", g_u16, FL_E_GLB_COMPONENT},
        {"glb_position_vec2", g_pos_vec2, FL_E_GLB_COMPONENT}, {"glb_stride", g_stride, FL_E_GLB_UNSUPPORTED},
        {"glb_sparse", g_sparse, FL_E_GLB_UNSUPPORTED},       {"glb_extension", g_ext, FL_E_GLB_UNSUPPORTED},
        {"glb_lines", g_lines, FL_E_GLB_UNSUPPORTED},         {"glb_uri", g_uri, FL_E_GLB_UNSUPPORTED},
        {"glb_two_buffers", g_two_buffers, FL_E_GLB_UNSUPPORTED}, {"glb_no_normal", g_no_normal, FL_E_GLB_JSON},
        {"glb_no_uv1", g_no_uv1, FL_E_LOD_MISMATCH},          {"glb_duplicate_key", g_dup_key, FL_E_GLB_JSON},
        {"glb_20M_vertices", g_huge_count, FL_E_GLB_TOO_LARGE}, {"glb_node_scale", g_node_scale, FL_E_GLB_UNSUPPORTED},
        {"glb_bad_max", g_bad_max, FL_E_GLB_VALUE},            {"glb_morph_targets", g_morph, FL_E_GLB_UNSUPPORTED},
        {"glb_dnormal_alone", g_dnormal_alone, FL_E_GLB_JSON}, {"glb_dframe_not_unit", g_dframe_not_unit, FL_E_GLB_VALUE},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        const char *dir = fresh(cases[i].name);
        edit_glb(dir, cases[i].fn);
        expect(dir, cases[i].want, lod0, cases[i].name);
    }
}

/* The index accessor's bytes, found through the JSON chunk, get an index past the vertices. */
static void glb_index_out_of_range(void)
{
    const char *dir = fresh("glb_index_out_of_range");
    size_t n;
    uint8_t *b = slurp(path_in(dir, lod0), &n);
    uint32_t jl = rd32(b + 12);
    char *js = malloc(jl + 1);
    memcpy(js, b + 20, jl);
    js[jl] = 0;
    cJSON *r = cJSON_Parse(js);
    cJSON *acc = idx_acc(r), *view = view_of(r, acc);
    cJSON *vo = cJSON_GetObjectItem(view, "byteOffset"), *ao = cJSON_GetObjectItem(acc, "byteOffset");
    size_t off = 20 + jl + 8 + (size_t)(vo ? vo->valuedouble : 0) + (size_t)(ao ? ao->valuedouble : 0);
    uint32_t nv = (uint32_t)cJSON_GetObjectItem(pos_acc(r), "count")->valuedouble;
    wr32(b + off + 4 * 4, nv); /* triangle 1, corner 1: one past the last vertex */
    spit(path_in(dir, lod0), b, n);
    cJSON_Delete(r);
    free(js);
    free(b);
    expect(dir, FL_E_GLB_INDEX, lod0, "glb_index_out_of_range");
}

/* Writes one float into attribute `attr` (component `comp` of vertex 1) inside the BIN chunk. */
static void patch_attr(const char *dir, const char *attr, int comps, int comp, float value)
{
    size_t n;
    uint8_t *b = slurp(path_in(dir, lod0), &n);
    uint32_t jl = rd32(b + 12);
    char *js = malloc(jl + 1);
    memcpy(js, b + 20, jl);
    js[jl] = 0;
    cJSON *r = cJSON_Parse(js);
    cJSON *acc = cJSON_GetArrayItem(accessors(r), (int)cJSON_GetObjectItem(cJSON_GetObjectItem(prim(r), "attributes"), attr)->valuedouble);
    cJSON *view = view_of(r, acc);
    cJSON *vo = cJSON_GetObjectItem(view, "byteOffset"), *ao = cJSON_GetObjectItem(acc, "byteOffset");
    size_t off = 20 + jl + 8 + (size_t)(vo ? vo->valuedouble : 0) + (size_t)(ao ? ao->valuedouble : 0);
    memcpy(b + off + (size_t)(comps + comp) * 4, &value, 4);
    spit(path_in(dir, lod0), b, n);
    cJSON_Delete(r);
    free(js);
    free(b);
}

static void glb_values(void)
{
    static const struct { const char *name, *attr; int comps, comp; float v; } cases[] = {
        {"glb_normal_long", "NORMAL", 3, 0, 2.0f},     {"glb_tangent_long", "TANGENT", 4, 1, 3.0f},
        {"glb_tangent_w", "TANGENT", 4, 3, 0.5f},      {"glb_position_nan", "POSITION", 3, 2, NAN},
        {"glb_uv_inf", "TEXCOORD_0", 2, 0, INFINITY},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        const char *dir = fresh(cases[i].name);
        patch_attr(dir, cases[i].attr, cases[i].comps, cases[i].comp, cases[i].v);
        expect(dir, FL_E_GLB_VALUE, lod0, cases[i].name);
    }
}

static void glb_bytes(void)
{
    size_t n;
    const char *dir = fresh("glb_magic");
    uint8_t *b = slurp(path_in(dir, lod0), &n);
    uint8_t *c = malloc(n);
    memcpy(c, b, n);
    c[0] = 'X';
    spit(path_in(dir, lod0), c, n);
    expect(dir, FL_E_GLB_HEADER, lod0, "glb_magic");

    dir = fresh("glb_truncated");
    spit(path_in(dir, lod0), b, n - 100);
    expect(dir, FL_E_GLB_HEADER, lod0, "glb_truncated");

    dir = fresh("glb_chunk_overrun");
    memcpy(c, b, n);
    wr32(c + 12, rd32(b + 12) + 0x1000); /* JSON chunk claims more than the file holds */
    spit(path_in(dir, lod0), c, n);
    expect(dir, FL_E_GLB_CHUNK, lod0, "glb_chunk_overrun");

    dir = fresh("glb_chunk_huge");
    memcpy(c, b, n);
    wr32(c + 12, 0xFFFFFFFCu);
    spit(path_in(dir, lod0), c, n);
    expect(dir, FL_E_GLB_CHUNK, lod0, "glb_chunk_huge");

    dir = fresh("glb_bin_type");
    memcpy(c, b, n);
    wr32(c + 20 + rd32(b + 12) + 4, 0x12345678u);
    spit(path_in(dir, lod0), c, n);
    expect(dir, FL_E_GLB_CHUNK, lod0, "glb_bin_type");
    free(c);
    free(b);
}

/* ---- other files ---- */
/* Files above FL_MAX_FILE_BYTES are refused from their size (sparse files: no disk used). */
static void huge_files(void)
{
    const char *dir = fresh("glb_over_1GiB");
    CHECK(truncate(path_in(dir, lod0), (off_t)FL_MAX_FILE_BYTES + 1) == 0);
    expect(dir, FL_E_FILE_TOO_LARGE, lod0, "glb_over_1GiB");
    const char *m = map0_file();
    dir = fresh("exr_over_1GiB");
    CHECK(truncate(path_in(dir, m), (off_t)FL_MAX_FILE_BYTES + 1) == 0);
    expect(dir, FL_E_FILE_TOO_LARGE, m, "exr_over_1GiB");
    dir = fresh("manifest_over_16MiB");
    CHECK(truncate(path_in(dir, "package.json"), (off_t)FL_MAX_JSON_BYTES + 1) == 0);
    expect(dir, FL_E_FILE_TOO_LARGE, "package.json", "manifest_over_16MiB");
    /* sparse, but a tool that copies build/ would not know: remove them */
    sh("cd '%s' && rm -rf glb_over_1GiB exr_over_1GiB manifest_over_16MiB%s", work, "");
}

static void other_files(void)
{
    const char *dir = fresh("png_garbage");
    spit(path_in(dir, "textures/color.png"), "\x89PNG\r\n\x1a\n garbage garbage", 24);
    expect(dir, FL_E_IMAGE_READ, "color.png", "png_garbage");

    /* a PNG header claiming 10000 x 10000: refused from the header, nothing decoded */
    dir = fresh("png_huge");
    static const uint8_t png[] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n', 0, 0, 0, 13, 'I', 'H', 'D', 'R',
                                  0, 0, 0x27, 0x10, 0, 0, 0x27, 0x10, 8, 2, 0, 0, 0, 0, 0, 0, 0};
    spit(path_in(dir, "textures/color.png"), png, sizeof png);
    expect(dir, FL_E_IMAGE_TOO_LARGE, "color.png", "png_huge");

    dir = fresh("expressions_unknown_map");
    const char *ex = "{\"version\": 1, \"expressions\": [{\"name\": \"x\", \"weights\": {\"noSuchMap\": 1}}]}";
    spit(path_in(dir, "expressions.json"), ex, strlen(ex));
    expect(dir, FL_E_EXPRESSIONS, "expressions.json", "expressions_unknown_map");

    dir = fresh("expressions_same_map_twice");
    ex = "{\"version\": 1, \"expressions\": [{\"name\": \"x\", \"weights\": {\"eyeBlink_L\": 1, \"eyeBlinkLeft\": 0.5}}]}";
    spit(path_in(dir, "expressions.json"), ex, strlen(ex));
    expect(dir, FL_E_EXPRESSIONS, "expressions.json", "expressions_same_map_twice");

    dir = fresh("path_is_package_dir");
    edit_manifest(dir, e_dot_file);
    expect(dir, FL_E_IO, "package", "path_is_package_dir");

    dir = fresh("expressions_range");
    ex = "{\"version\": 1, \"expressions\": [{\"name\": \"x\", \"weights\": {\"jawOpen\": 9}}]}";
    spit(path_in(dir, "expressions.json"), ex, strlen(ex));
    expect(dir, FL_E_EXPRESSIONS, "expressions.json", "expressions_range");
}

int main(void)
{
    snprintf(base_pkg, sizeof base_pkg, "%s/synth/synthetic.facepkg", fl_test_data());
    snprintf(half_pkg, sizeof half_pkg, "%s/synth/synthetic-half.facepkg", fl_test_data());
    snprintf(extras, sizeof extras, "%s/synth/extras", fl_test_data());
    snprintf(work, sizeof work, "%s/corrupt", fl_test_data());
    struct stat sb;
    if (stat(base_pkg, &sb) != 0) {
        fprintf(stderr, "%s is missing: run make test-runtime (it makes the test packages)\n", base_pkg);
        return 1;
    }
    char *real = realpath(extras, NULL);
    snprintf(extras, sizeof extras, "%s", real);
    free(real);
    /* The synthetic base first; then the same on the baker's demo package, when there is one. */
    {
        fl_package *p = NULL;
        CHECK_STATUS(fl_package_load(base_pkg, &p), FL_OK);
        fl_package_free(p);
    }
    RUN(manifest_cases);
    RUN(manifest_not_json);
    RUN(symlink_escape);
    RUN(exr_truncated);
    RUN(exr_huge);
    RUN(exr_kinds);
    RUN(exr_header_patches);
    RUN(glb_json_cases);
    RUN(glb_index_out_of_range);
    RUN(glb_values);
    RUN(glb_bytes);
    RUN(other_files);
    RUN(huge_files);
    char demo[1024];
    snprintf(demo, sizeof demo, "%s/demo.facepkg", fl_test_data());
    if (stat(demo, &sb) == 0) {
        snprintf(base_pkg, sizeof base_pkg, "%s", demo);
        snprintf(work, sizeof work, "%s/corrupt-demo", fl_test_data());
        RUN(manifest_cases);
        RUN(exr_truncated);
        RUN(exr_huge);
        fl_package *p = NULL;
        CHECK_STATUS(fl_package_load(base_pkg, &p), FL_OK);
        fl_test_half_base = fl_package_map_is_half(p);
        fl_package_free(p);
        RUN(exr_header_patches);
        RUN(glb_index_out_of_range);
        RUN(glb_values);
        RUN(glb_bytes);
    } else if (fl_test_ci()) {
        CHECK_MSG(0, "%s is missing (required in CI)", demo);
    } else {
        SKIP("%s is missing: corrupt cases on the baker's package", demo);
    }
    int codes = 0;
    for (int i = 0; i < 128; i++)
        codes += codes_seen[i];
    printf("%d corrupt packages loaded, %d distinct error codes asserted\n", cases_run, codes);
    return FL_TEST_REPORT();
}
