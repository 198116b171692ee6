/* fl_track.c: animation tracks (schemas/track.schema.json) and their playback on a face.
 *
 * Loading checks the schema's rules in C (JSON pointer in every message) and resolves each
 * key's weight names against the package once, into one weight vector per key.
 * Playback (fl_face_play) keeps, per channel, the expression maps of the keys around t
 * (Catmull-Rom needs four), composes a key's map only when the key enters that window, and
 * makes E(t) = Σ_channels Σ_k c_k(t)·K_k with the interpolation pass (fl_interp_cpu/_gl,
 * four maps per pass, chained through two scratch maps when more are live). The CPU
 * reference of the same thing in weight space is fl_track_weights (the maps are linear in
 * the weights). */
#include "fl_gl.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define TRACK_MAX_CHANNELS 32
#define TRACK_MAX_KEYS 1000000
#define TRACK_MAX_SECONDS 86400.0
#define SLOTS 6   /* cached key maps per channel: the window of four plus room to slide */

typedef struct track_channel {
    char *name;
    int kind_head, kind_gaze;
    fl_interp_mode mode;
    int nkeys, has_weights, has_pose, has_gaze;
    float *t;                 /* nkeys times, strictly increasing */
    float *w;                 /* nkeys × map_count weights (gain applied), or NULL */
    float *pose, *gaze;       /* nkeys × 3 / × 2 degrees, or NULL */
} track_channel;

struct fl_track {
    float duration;
    int n;                    /* map count of the package it was resolved against */
    int channel_count, key_count;
    track_channel ch[TRACK_MAX_CHANNELS];
    int unresolved_count;
    char **unresolved;
};

/* ---- loading ---------------------------------------------------------------------------- */
static int name_ok(const char *s)
{
    size_t n = strlen(s);
    if (n < 1 || n > 128) return 0;
    for (size_t i = 0; i < n; i++) {
        char c = s[i];
        if (!((c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '.' || c == '-'))
            return 0;
    }
    return 1;
}

static fl_status bad(const char *label, const char *ptr, const char *what)
{
    return fl_fail(FL_E_TRACK, "%s: %s: %s", label, ptr, what);
}

/* An object's members must all be among `allowed` (additionalProperties: false). */
static fl_status only_fields(const cJSON *o, const char *const *allowed, const char *label, const char *ptr)
{
    for (const cJSON *it = o->child; it; it = it->next) {
        int ok = 0;
        for (const char *const *a = allowed; *a; a++) ok |= strcmp(it->string, *a) == 0;
        if (!ok) {
            char msg[300];
            snprintf(msg, sizeof msg, "unknown field '%s' (the schema allows no other)", it->string);
            return bad(label, ptr, msg);
        }
    }
    return FL_OK;
}

static int number_in(const cJSON *v, double lo, double hi, double *out)
{
    if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble) || v->valuedouble < lo || v->valuedouble > hi) return 0;
    *out = v->valuedouble;
    return 1;
}

static void note_unresolved(fl_track *tr, const char *name)
{
    for (int i = 0; i < tr->unresolved_count; i++)
        if (!strcmp(tr->unresolved[i], name)) return;
    char **grown = realloc(tr->unresolved, sizeof(char *) * (size_t)(tr->unresolved_count + 1));
    if (!grown) return;
    tr->unresolved = grown;
    size_t n = strlen(name) + 1;
    if ((tr->unresolved[tr->unresolved_count] = malloc(n))) memcpy(tr->unresolved[tr->unresolved_count++], name, n);
}

/* w += amount × (the map or expression `name` resolves to); unknown names are noted. */
static void add_name(fl_track *tr, const fl_package *pkg, const char *name, float amount, float *w)
{
    int m = fl_package_find_map(pkg, name);
    if (m >= 0) {
        w[m] += amount;
        return;
    }
    int e = fl_package_find_expression(pkg, name);
    if (e < 0) {
        note_unresolved(tr, name);
        return;
    }
    const float *ew = fl_package_expression_weights(pkg, e);
    for (int i = 0; i < tr->n; i++) w[i] += amount * ew[i];
}

static fl_status parse_angles(const cJSON *a, int count, float *out, const char *label, const char *ptr)
{
    if (!cJSON_IsArray(a) || cJSON_GetArraySize(a) != count)
        return bad(label, ptr, count == 3 ? "must be [yaw, pitch, roll] in degrees" : "must be [yaw, pitch] in degrees");
    int i = 0;
    for (const cJSON *v = a->child; v; v = v->next, i++) {
        double d;
        if (!number_in(v, -90, 90, &d)) return bad(label, ptr, "angles are numbers in -90..90 degrees");
        out[i] = (float)d;
    }
    return FL_OK;
}

static fl_status parse_key(fl_track *tr, const fl_package *pkg, track_channel *c, int k, const cJSON *key, float gain,
                           const char *label, const char *ptr)
{
    static const char *const fields[] = {"t", "weights", "expressions", "pose", "gaze", NULL};
    char sub[256];
    if (!cJSON_IsObject(key)) return bad(label, ptr, "a key is an object {\"t\": seconds, …}");
    fl_status st = only_fields(key, fields, label, ptr);
    if (st) return st;
    double t;
    const cJSON *jt = cJSON_GetObjectItemCaseSensitive(key, "t");
    if (!jt) return bad(label, ptr, "a key needs \"t\" (seconds)");
    if (!number_in(jt, 0, TRACK_MAX_SECONDS, &t)) return bad(label, ptr, "\"t\" must be a number of seconds in 0..86400");
    if (k > 0 && !(t > c->t[k - 1])) {
        char msg[200];
        snprintf(msg, sizeof msg, "key times must increase within a channel (%g after %g)", t, (double)c->t[k - 1]);
        return bad(label, ptr, msg);
    }
    c->t[k] = (float)t;
    float *w = c->w ? c->w + (size_t)k * (size_t)tr->n : NULL;
    const cJSON *jw = cJSON_GetObjectItemCaseSensitive(key, "weights");
    if (jw) {
        snprintf(sub, sizeof sub, "%s/weights", ptr);
        if (!cJSON_IsObject(jw)) return bad(label, sub, "must be an object {name: weight}");
        for (const cJSON *it = jw->child; it; it = it->next) {
            double v;
            if (!name_ok(it->string)) return bad(label, sub, "names are 1..128 of [A-Za-z0-9_.-]");
            if (!number_in(it, -4, 4, &v)) return bad(label, sub, "weights are numbers in -4..4");
            if (w) add_name(tr, pkg, it->string, gain * (float)v, w);
        }
    }
    const cJSON *je = cJSON_GetObjectItemCaseSensitive(key, "expressions");
    if (je) {
        snprintf(sub, sizeof sub, "%s/expressions", ptr);
        if (!cJSON_IsArray(je) || cJSON_GetArraySize(je) > 64) return bad(label, sub, "must be a list of {name, amount} (64 at most)");
        for (const cJSON *it = je->child; it; it = it->next) {
            static const char *const ef[] = {"name", "amount", NULL};
            if (!cJSON_IsObject(it) || (st = only_fields(it, ef, label, sub))) return st ? st : bad(label, sub, "items are {name, amount}");
            const cJSON *nm = cJSON_GetObjectItemCaseSensitive(it, "name"), *am = cJSON_GetObjectItemCaseSensitive(it, "amount");
            double v;
            if (!cJSON_IsString(nm) || !name_ok(nm->valuestring)) return bad(label, sub, "\"name\" is 1..128 of [A-Za-z0-9_.-]");
            if (!number_in(am, -4, 4, &v)) return bad(label, sub, "\"amount\" is a number in -4..4");
            if (w) add_name(tr, pkg, nm->valuestring, gain * (float)v, w);
        }
    }
    const cJSON *jp = cJSON_GetObjectItemCaseSensitive(key, "pose"), *jg = cJSON_GetObjectItemCaseSensitive(key, "gaze");
    snprintf(sub, sizeof sub, "%s/pose", ptr);
    if (jp && (st = parse_angles(jp, 3, c->pose + 3 * k, label, sub))) return st;
    snprintf(sub, sizeof sub, "%s/gaze", ptr);
    if (jg && (st = parse_angles(jg, 2, c->gaze + 2 * k, label, sub))) return st;
    return FL_OK;
}

static fl_status parse_channel(fl_track *tr, const fl_package *pkg, track_channel *c, const cJSON *jc, const char *label,
                               const char *ptr)
{
    static const char *const fields[] = {"name", "kind", "interpolation", "gain", "keys", NULL};
    char sub[200];
    if (!cJSON_IsObject(jc)) return bad(label, ptr, "a channel is an object {name, kind, keys}");
    fl_status st = only_fields(jc, fields, label, ptr);
    if (st) return st;
    const cJSON *nm = cJSON_GetObjectItemCaseSensitive(jc, "name"), *kind = cJSON_GetObjectItemCaseSensitive(jc, "kind");
    const cJSON *ip = cJSON_GetObjectItemCaseSensitive(jc, "interpolation"), *gain = cJSON_GetObjectItemCaseSensitive(jc, "gain");
    const cJSON *keys = cJSON_GetObjectItemCaseSensitive(jc, "keys");
    if (!cJSON_IsString(nm) || !name_ok(nm->valuestring)) return bad(label, ptr, "\"name\" is required: 1..128 of [A-Za-z0-9_.-]");
    static const char *const kinds[] = {"speech", "emotion", "blinks", "gaze", "head", "other", NULL};
    int kind_ok = 0;
    for (const char *const *k = kinds; *k && cJSON_IsString(kind); k++) kind_ok |= !strcmp(kind->valuestring, *k);
    if (!kind_ok) return bad(label, ptr, "\"kind\" is required: speech, emotion, blinks, gaze, head or other");
    c->kind_head = !strcmp(kind->valuestring, "head");
    c->kind_gaze = !strcmp(kind->valuestring, "gaze");
    c->mode = FL_INTERP_HERMITE;
    if (ip) {
        if (!cJSON_IsString(ip)) return bad(label, ptr, "\"interpolation\" is linear, hermite or catmull-rom");
        if (!strcmp(ip->valuestring, "linear")) c->mode = FL_INTERP_LINEAR;
        else if (!strcmp(ip->valuestring, "catmull-rom")) c->mode = FL_INTERP_CATMULL_ROM;
        else if (strcmp(ip->valuestring, "hermite")) return bad(label, ptr, "\"interpolation\" is linear, hermite or catmull-rom");
    }
    double g = 1.0;
    if (gain && !number_in(gain, 0, 4, &g)) return bad(label, ptr, "\"gain\" is a number in 0..4");
    if (!cJSON_IsArray(keys)) return bad(label, ptr, "\"keys\" is required: a list of keys");
    int nk = cJSON_GetArraySize(keys);
    if (nk > TRACK_MAX_KEYS) return bad(label, ptr, "more than 1000000 keys");
    size_t namelen = strlen(nm->valuestring) + 1;
    c->name = malloc(namelen);
    if (c->name) memcpy(c->name, nm->valuestring, namelen);
    c->nkeys = nk;
    for (const cJSON *k = keys->child; k; k = k->next) {
        c->has_weights |= cJSON_GetObjectItemCaseSensitive(k, "weights") || cJSON_GetObjectItemCaseSensitive(k, "expressions");
        c->has_pose |= cJSON_GetObjectItemCaseSensitive(k, "pose") != NULL;
        c->has_gaze |= cJSON_GetObjectItemCaseSensitive(k, "gaze") != NULL;
    }
    size_t n = (size_t)(nk > 0 ? nk : 1);
    c->t = calloc(n, sizeof(float));
    c->w = c->has_weights ? calloc(n * (size_t)(tr->n > 0 ? tr->n : 1), sizeof(float)) : NULL;
    c->pose = c->has_pose ? calloc(n * 3, sizeof(float)) : NULL;
    c->gaze = c->has_gaze ? calloc(n * 2, sizeof(float)) : NULL;
    if (!c->name || !c->t || (c->has_weights && !c->w) || (c->has_pose && !c->pose) || (c->has_gaze && !c->gaze))
        return fl_fail(FL_E_NOMEM, "%s: out of memory for %d keys", label, nk);
    int k = 0;
    for (const cJSON *key = keys->child; key; key = key->next, k++) {
        snprintf(sub, sizeof sub, "%s/keys/%d", ptr, k);
        if ((st = parse_key(tr, pkg, c, k, key, (float)g, label, sub))) return st;
    }
    return FL_OK;
}

fl_status fl_track_parse(const char *json, size_t len, const char *label, const fl_package *pkg, fl_track **out)
{
    if (!json || !pkg || !out) return fl_fail(FL_E_ARGUMENT, "fl_track_parse: NULL argument");
    *out = NULL;
    if (!label) label = "track";
    cJSON *root = cJSON_ParseWithLength(json, len);
    if (!root) return fl_fail(FL_E_JSON_SYNTAX, "%s: not valid JSON (near byte %ld)", label,
                              (long)(cJSON_GetErrorPtr() ? cJSON_GetErrorPtr() - json : 0));
    fl_status st = FL_OK;
    fl_track *tr = calloc(1, sizeof *tr);
    const char *dup = fl_json_duplicate_key(root);
    static const char *const fields[] = {"format", "version", "duration", "audio", "source", "channels", NULL};
    if (!tr) st = fl_fail(FL_E_NOMEM, "%s: out of memory", label);
    else if (dup) st = bad(label, "/", "a key appears twice in one object (readers disagree on which wins)"), (void)dup;
    else if (!cJSON_IsObject(root)) st = bad(label, "/", "a track is a JSON object");
    else st = only_fields(root, fields, label, "/");
    if (st) goto done;
    tr->n = fl_package_map_count(pkg);
    const cJSON *fmt = cJSON_GetObjectItemCaseSensitive(root, "format"), *ver = cJSON_GetObjectItemCaseSensitive(root, "version");
    const cJSON *dur = cJSON_GetObjectItemCaseSensitive(root, "duration"), *chs = cJSON_GetObjectItemCaseSensitive(root, "channels");
    const cJSON *audio = cJSON_GetObjectItemCaseSensitive(root, "audio"), *src = cJSON_GetObjectItemCaseSensitive(root, "source");
    double d;
    if (!cJSON_IsString(fmt) || strcmp(fmt->valuestring, "facelib-track")) { st = bad(label, "/format", "must be \"facelib-track\""); goto done; }
    if (!cJSON_IsNumber(ver) || ver->valuedouble != 1.0) { st = bad(label, "/version", "must be 1"); goto done; }
    if (!number_in(dur, 0, TRACK_MAX_SECONDS, &d)) { st = bad(label, "/duration", "required: seconds in 0..86400"); goto done; }
    if (audio && (!cJSON_IsString(audio) || strlen(audio->valuestring) > 4096)) { st = bad(label, "/audio", "a path (text)"); goto done; }
    if (src && !cJSON_IsObject(src)) { st = bad(label, "/source", "an object of scalar notes"); goto done; }
    for (const cJSON *it = src ? src->child : NULL; it; it = it->next)
        if (cJSON_IsArray(it) || cJSON_IsObject(it)) { st = bad(label, "/source", "values are scalars"); goto done; }
    tr->duration = (float)d;
    if (!cJSON_IsArray(chs)) { st = bad(label, "/channels", "required: a list of channels"); goto done; }
    if (cJSON_GetArraySize(chs) > TRACK_MAX_CHANNELS) { st = bad(label, "/channels", "more than 32 channels"); goto done; }
    int i = 0;
    for (const cJSON *c = chs->child; c; c = c->next, i++) {
        char ptr[64];
        snprintf(ptr, sizeof ptr, "/channels/%d", i);
        tr->channel_count = i + 1;
        if ((st = parse_channel(tr, pkg, &tr->ch[i], c, label, ptr))) goto done;
        tr->key_count += tr->ch[i].nkeys;
    }
done:
    cJSON_Delete(root);
    if (st) fl_track_free(tr);
    else *out = tr;
    return st;
}

fl_status fl_track_load(const char *path, const fl_package *pkg, fl_track **out)
{
    if (!path || !pkg || !out) return fl_fail(FL_E_ARGUMENT, "fl_track_load: NULL argument");
    *out = NULL;
    uint8_t *text = NULL;
    size_t len = 0;
    fl_status st = fl_read_file(path, FL_MAX_FILE_BYTES, &text, &len);
    if (st) return st;
    st = fl_track_parse((const char *)text, len, path, pkg, out);
    free(text);
    return st;
}

void fl_track_free(fl_track *tr)
{
    if (!tr) return;
    for (int i = 0; i < tr->channel_count; i++) {
        track_channel *c = &tr->ch[i];
        free(c->name), free(c->t), free(c->w), free(c->pose), free(c->gaze);
    }
    for (int i = 0; i < tr->unresolved_count; i++) free(tr->unresolved[i]);
    free(tr->unresolved);
    free(tr);
}

float fl_track_duration(const fl_track *tr) { return tr ? tr->duration : 0.0f; }
int fl_track_key_count(const fl_track *tr) { return tr ? tr->key_count : 0; }
int fl_track_unresolved_count(const fl_track *tr) { return tr ? tr->unresolved_count : 0; }
const char *fl_track_unresolved_name(const fl_track *tr, int i)
{
    return tr && i >= 0 && i < tr->unresolved_count ? tr->unresolved[i] : NULL;
}

/* ---- sampling --------------------------------------------------------------------------- */
/* The four keys around t (as fl_face's own key interpolation picks them) and their weights. */
static void window(const track_channel *c, float t, int idx[4], float coef[4])
{
    int lo = 0, hi = c->nkeys - 1;   /* last key with time <= t (0 before the first) */
    while (lo < hi) {
        int mid = (lo + hi + 1) / 2;
        if (c->t[mid] <= t) lo = mid;
        else hi = mid - 1;
    }
    int i1 = lo, i2 = i1 + 1 < c->nkeys ? i1 + 1 : i1;
    idx[0] = i1 > 0 ? i1 - 1 : i1, idx[1] = i1, idx[2] = i2, idx[3] = i2 + 1 < c->nkeys ? i2 + 1 : i2;
    float kt[4] = {c->t[idx[0]], c->t[idx[1]], c->t[idx[2]], c->t[idx[3]]};
    fl_interp_coefficients(c->mode, kt, t, coef);
}

void fl_track_weights(const fl_track *tr, float t, float *w)
{
    if (!tr || !w) return;
    memset(w, 0, sizeof(float) * (size_t)tr->n);
    for (int i = 0; i < tr->channel_count; i++) {
        const track_channel *c = &tr->ch[i];
        if (!c->w || c->nkeys == 0) continue;
        int idx[4];
        float cf[4];
        window(c, t, idx, cf);
        for (int k = 0; k < 4; k++) {
            if (cf[k] == 0.0f) continue;
            const float *kw = c->w + (size_t)idx[k] * (size_t)tr->n;
            for (int m = 0; m < tr->n; m++) w[m] += cf[k] * kw[m];
        }
    }
}

void fl_track_pose(const fl_track *tr, float t, float pose[3], float gaze[2])
{
    if (pose) pose[0] = pose[1] = pose[2] = 0.0f;
    if (gaze) gaze[0] = gaze[1] = 0.0f;
    if (!tr) return;
    for (int i = 0; i < tr->channel_count; i++) {
        const track_channel *c = &tr->ch[i];
        if (c->nkeys == 0 || (!c->pose && !c->gaze)) continue;
        int idx[4];
        float cf[4];
        window(c, t, idx, cf);
        for (int k = 0; k < 4; k++) {
            for (int a = 0; a < 3 && c->pose && pose; a++) pose[a] += cf[k] * c->pose[3 * idx[k] + a];
            for (int a = 0; a < 2 && c->gaze && gaze; a++) gaze[a] += cf[k] * c->gaze[2 * idx[k] + a];
        }
    }
}

/* ---- playback ----------------------------------------------------------------------------- */
typedef struct key_slot {
    int key;          /* key index held, -1 = free */
    GLuint tex;       /* GL path */
    float *px;        /* CPU path */
} key_slot;

struct fl_player {
    const fl_track *track;
    int n, w, h, cpu;
    key_slot slot[TRACK_MAX_CHANNELS][SLOTS];
    GLuint scratch_tex[2];
    float *scratch_px[2], *weights;
    float last_t;
    int started;
    size_t gpu_bytes, cpu_bytes;     /* what the player added to the face's stats */
};

void fl_player_free(struct fl_player *p)
{
    if (!p) return;
    for (int c = 0; c < TRACK_MAX_CHANNELS; c++)
        for (int s = 0; s < SLOTS; s++) {
            if (p->slot[c][s].tex && flgl.loaded) flgl.DeleteTextures(1, &p->slot[c][s].tex);
            free(p->slot[c][s].px);
        }
    if (flgl.loaded) flgl.DeleteTextures(2, p->scratch_tex);
    free(p->scratch_px[0]), free(p->scratch_px[1]), free(p->weights);
    free(p);
}

static fl_status new_map(fl_face_private *fp, struct fl_player *p, GLuint *tex, float **px)
{
    size_t texels = (size_t)fp->w * (size_t)fp->h;
    if (fp->cpu) {
        if (!(*px = calloc(texels * 4, sizeof(float)))) return fl_fail(FL_E_NOMEM, "fl_face_play: out of memory");
        fp->stats->cpu_bytes += texels * 16, p->cpu_bytes += texels * 16;
        return FL_OK;
    }
    fl_status st = fl_gl_texture_2d(fp->target_fmt, fp->w, fp->h, GL_RGBA, GL_FLOAT, NULL, 0, tex);
    if (!st) {
        size_t b = texels * fl_gl_format_bytes(fp->target_fmt);
        fp->stats->gpu_bytes += b, fp->stats->textures++, p->gpu_bytes += b;
    }
    return st;
}

static fl_status player_for(fl_face *face, const fl_track *tr, fl_face_private *fp, struct fl_player **out)
{
    struct fl_player *p = *fp->player;
    if (p && p->track == tr && p->n == fp->n) {
        *out = p;
        return FL_OK;
    }
    if (p) {   /* another track: forget its maps */
        fp->stats->gpu_bytes -= p->gpu_bytes, fp->stats->cpu_bytes -= p->cpu_bytes;
        fl_player_free(p);
        *fp->player = NULL;
        fl_face_reset_sim(face);
    }
    if (!(p = calloc(1, sizeof *p))) return fl_fail(FL_E_NOMEM, "fl_face_play: out of memory");
    p->track = tr, p->n = fp->n, p->w = fp->w, p->h = fp->h, p->cpu = fp->cpu;
    for (int c = 0; c < TRACK_MAX_CHANNELS; c++)
        for (int s = 0; s < SLOTS; s++) p->slot[c][s].key = -1;
    p->weights = calloc((size_t)fp->n + 1, sizeof(float));
    *fp->player = p;
    if (!p->weights) return fl_fail(FL_E_NOMEM, "fl_face_play: out of memory");
    *out = p;
    return FL_OK;
}

/* The slot holding channel c's key k, composing its map into a slot outside the window. */
static fl_status key_map(fl_face *face, fl_face_private *fp, struct fl_player *p, int c, int k, const int win[4],
                         key_slot **out)
{
    key_slot *s = p->slot[c];
    for (int i = 0; i < SLOTS; i++)
        if (s[i].key == k) { *out = &s[i]; return FL_OK; }
    int victim = -1;
    for (int i = 0; i < SLOTS && victim < 0; i++) {
        int in_window = 0;
        for (int j = 0; j < 4; j++) in_window |= s[i].key == win[j];
        if (!in_window) victim = i;
    }
    key_slot *v = &s[victim];   /* SLOTS > 4: one is always outside */
    if (!v->tex && !v->px) {
        fl_status st = new_map(fp, p, &v->tex, &v->px);
        if (st) return st;
    }
    const track_channel *ch = &p->track->ch[c];
    fl_status st = fl_face_compose_key(face, ch->w + (size_t)k * (size_t)p->n, v->tex, v->px);
    v->key = st ? -1 : k;
    *out = v;
    return st;
}

/* E = Σ c_j·K_j over the live key maps, four per interpolation pass. */
static fl_status blend(fl_face_private *fp, struct fl_player *p, int count, key_slot *const *maps, const float *coef)
{
    size_t texels = (size_t)p->w * (size_t)p->h;
    fl_status st = FL_OK;
    if (count > 4 && !p->scratch_tex[0] && !p->scratch_px[0])
        for (int i = 0; i < 2 && !st; i++) st = new_map(fp, p, &p->scratch_tex[i], &p->scratch_px[i]);
    if (st) return st;
    int done = 0, pass = 0;
    while (done < count || pass == 0) {
        const float *keys_px[4];
        unsigned keys_tex[4];
        float c[4] = {0, 0, 0, 0};
        int k = 0;
        if (pass > 0) {   /* carry the partial sum */
            keys_px[0] = p->scratch_px[(pass - 1) & 1], keys_tex[0] = p->scratch_tex[(pass - 1) & 1], c[0] = 1.0f;
            k = 1;
        }
        for (; k < 4 && done < count; k++, done++)
            keys_px[k] = maps[done]->px, keys_tex[k] = maps[done]->tex, c[k] = coef[done];
        for (int j = k; j < 4; j++) keys_px[j] = keys_px[0], keys_tex[j] = keys_tex[0], c[j] = 0.0f;
        int last = done >= count;
        if (p->cpu) fl_interp_cpu(texels, keys_px, c, last ? fp->E : p->scratch_px[pass & 1]);
        else st = fl_interp_gl(p->w, p->h, keys_tex, c, last ? fp->E_tex : p->scratch_tex[pass & 1]);
        if (st || last) break;
        pass++;
    }
    return st;
}

fl_status fl_face_play(fl_face *face, const fl_track *tr, float t)
{
    if (!face || !tr || !isfinite(t)) return fl_fail(FL_E_ARGUMENT, "fl_face_play: NULL face/track or bad time");
    fl_face_private fp = fl_face_internals(face);
    if (tr->n != fp.n)
        return fl_fail(FL_E_ARGUMENT, "fl_face_play: the track was resolved for %d maps, the face has %d", tr->n, fp.n);
    struct fl_player *p = NULL;
    fl_status st = player_for(face, tr, &fp, &p);
    if (st) return st;
    /* The texture-space passes draw into their own targets; framebuffer and viewport come back. */
    GLint fbo = 0, vp[4] = {0, 0, 0, 0};
    if (!fp.cpu) flgl.GetIntegerv(GL_DRAW_FRAMEBUFFER_BINDING, &fbo), flgl.GetIntegerv(GL_VIEWPORT, vp);
    float dt = p->started ? t - p->last_t : 0.0f;
    if (dt < 0.0f) {   /* a seek back: the skin restarts at rest */
        fl_face_reset_sim(face);
        dt = 0.0f;
    }
    key_slot *maps[TRACK_MAX_CHANNELS * 4];
    float coef[TRACK_MAX_CHANNELS * 4];
    int count = 0;
    for (int c = 0; c < tr->channel_count && !st; c++) {
        const track_channel *ch = &tr->ch[c];
        if (!ch->w || ch->nkeys == 0) continue;
        int idx[4];
        float cf[4];
        window(ch, t, idx, cf);
        for (int k = 0; k < 4 && !st; k++) {
            if (cf[k] == 0.0f) continue;
            key_slot *s;
            st = key_map(face, &fp, p, c, idx[k], idx, &s);
            if (!st) maps[count] = s, coef[count] = cf[k], count++;
        }
    }
    if (!st) {
        fl_stats_begin(fp.stats, FL_STAGE_INTERP, !fp.cpu);
        if (count > 0) st = blend(&fp, p, count, maps, coef);
        fl_stats_end(fp.stats);
        if (count == 0) {   /* nothing live: the neutral face */
            memset(p->weights, 0, sizeof(float) * (size_t)p->n);
            st = fl_face_compose_key(face, p->weights, fp.E_tex, fp.E);
        }
    }
    if (!st) {
        fl_track_weights(tr, t, p->weights);
        st = fl_face_advance_played(face, dt, p->weights);
    }
    if (!fp.cpu) flgl.BindFramebuffer(GL_FRAMEBUFFER, (GLuint)fbo), flgl.Viewport(vp[0], vp[1], vp[2], vp[3]);
    p->last_t = t, p->started = 1;
    return st;
}

/* ---- head pose ---------------------------------------------------------------------------- */
/* Rotation by `deg` about unit axis a (Rodrigues), row-major 3×3. */
static void rotation(const float a[3], float deg, float r[9])
{
    float th = deg * 3.14159265f / 180.0f, c = cosf(th), s = sinf(th), C = 1.0f - c;
    float x = a[0], y = a[1], z = a[2];
    float m[9] = {c + x * x * C, x * y * C - z * s, x * z * C + y * s, y * x * C + z * s, c + y * y * C, y * z * C - x * s,
                  z * x * C - y * s, z * y * C + x * s, c + z * z * C};
    memcpy(r, m, sizeof m);
}

static void mul3(const float a[9], const float b[9], float o[9])
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) o[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
}

void fl_view_pose(const fl_package *pkg, const float pose[3], fl_view *view)
{
    if (!pkg || !pose || !view || pkg->lod_count < 1) return;
    float up[3], fwd[3], left[3];
    fl_axis_vector(pkg->up, up);
    fl_axis_vector(pkg->forward, fwd);
    left[0] = up[1] * fwd[2] - up[2] * fwd[1], left[1] = up[2] * fwd[0] - up[0] * fwd[2], left[2] = up[0] * fwd[1] - up[1] * fwd[0];
    float ry[9], rx[9], rz[9], t[9], R[9];
    rotation(up, pose[0], ry);
    rotation(left, pose[1], rx);    /* positive pitch tips the face down (a nod) */
    rotation(fwd, pose[2], rz);
    mul3(ry, rx, t);
    mul3(t, rz, R);
    /* Pivot: the neck, low in the head's bounds and behind its middle. */
    const float *b = pkg->lods[0].bounds;
    float pivot[3];
    for (int i = 0; i < 3; i++) {   /* 40% of the way from the middle to the bottom, 20% to the back */
        float half = 0.5f * (b[3 + i] - b[i]);
        pivot[i] = 0.5f * (b[i] + b[3 + i]) - (0.4f * up[i] + 0.2f * fwd[i]) * half;
    }
    /* M = T(p)·R·T(−p), column-major 4×4; mvp' = mvp·M; eye and light go the other way. */
    float M[16] = {R[0], R[3], R[6], 0, R[1], R[4], R[7], 0, R[2], R[5], R[8], 0, 0, 0, 0, 1};
    for (int i = 0; i < 3; i++) M[12 + i] = pivot[i] - (R[3 * i] * pivot[0] + R[3 * i + 1] * pivot[1] + R[3 * i + 2] * pivot[2]);
    float mvp[16];
    for (int col = 0; col < 4; col++)
        for (int row = 0; row < 4; row++) {
            float s = 0.0f;
            for (int k = 0; k < 4; k++) s += view->mvp[k * 4 + row] * M[col * 4 + k];
            mvp[col * 4 + row] = s;
        }
    memcpy(view->mvp, mvp, sizeof mvp);
    float e[3] = {view->eye[0] - pivot[0], view->eye[1] - pivot[1], view->eye[2] - pivot[2]}, l[3];
    memcpy(l, view->light, sizeof l);
    for (int i = 0; i < 3; i++) {   /* Rᵀ */
        view->eye[i] = pivot[i] + R[i] * e[0] + R[3 + i] * e[1] + R[6 + i] * e[2];
        view->light[i] = R[i] * l[0] + R[3 + i] * l[1] + R[6 + i] * l[2];
    }
}
