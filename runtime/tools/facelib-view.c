/* facelib-view: an interactive window on a package (GLFW; works under `xvfb-run -a`).
 *
 *   facelib-view PACKAGE [--size WxH] [--quality 0..3] [--frames N] [--fps F] [--keys K1,K2,…] [--screenshot out.png]
 *                        [--speak "text" [--voice V] [--rate WPM]]
 *
 * Mouse: left drag orbits, wheel zooms, right drag sets the gaze (or press g: the eyes follow
 * the pointer). Keys: 1–9 toggle the first nine expressions of the list (0 clears;
 * [ and ] page through the list; l prints it), j opens the jaw (the package's jaw map),
 * q cycles the quality 0–3, s / i / b / p toggle the shadow, irradiance, scatter blur and
 * parts passes, c centres the camera, x saves a screenshot (facelib-view-NNN.png), Esc quits.
 * The title bar shows the active expressions, gaze, quality, skipped passes and per-stage
 * milliseconds; once a second they also go to stdout.
 * Scripted (tests): --frames N draws N frames and exits; --keys presses one key per frame
 * from frame 1 (names: 1–9, 0, j, q, s, i, b, p, g, c, x, left, right, up, down: the arrows
 * orbit by 10°; "gaze:Y:P" sets the gaze); --screenshot saves the last frame (a name with %d,
 * e.g. shot-%03d.png, saves every frame under its number). Scripted frame i is at t = i/F
 * (--fps, default 30), never the wall clock.
 *
 * --speak "text" (view_speak.h): the sentence through `facelib-bake speak`, played on the face
 * with its sound; type more sentences on stdin, r repeats. While it plays it drives the face
 * (the expression keys take over again when it ends).
 *
 * Hook for drivers: a `view_driver` gets every frame's time and the face after the render
 * options are set; it may play the face itself (view_frame.played) and set head pose and gaze.
 * Exit codes: 0 ok, 1 failure while rendering, 2 usage or unreadable package. */
#define _POSIX_C_SOURCE 200809L
#include "facelib.h"

#include <GLFW/glfw3.h>
#include <math.h>
#include <stb/stb_image_write.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "view_speak.h"

typedef struct view_driver {
    const char *name;
    fl_status (*frame)(void *user, fl_face *face, double t, view_frame *vf);
    void *user;
} view_driver;

typedef struct viewer {
    fl_package *pkg;
    fl_face *face;
    fl_gl_context *ctx;
    int w, h, n, page, quality, follow, shots, jaw;
    int *on;                        /* per expression: 1 = active */
    float *target, *weights;        /* map weights: wanted, shown (eased toward wanted) */
    float yaw, pitch, dist, gaze[2];
    unsigned skip;
    double mx, my;                  /* pointer, for drags */
    int drag;                       /* 1 left (orbit), 2 right (gaze) */
    view_driver *driver;
    speaker *speech;                /* --speak, or NULL */
    double now;                     /* this frame's time */
} viewer;

static viewer V;
static volatile sig_atomic_t stop_signal;   /* SIGINT/SIGTERM: leave the loop, clean up */

static void on_signal(int sig) { stop_signal = sig; }

static void speech_at_exit(void)   /* also when GLFW exits for a lost X server */
{
    if (V.speech) speak_close(V.speech), V.speech = NULL;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int usage(const char *msg)
{
    if (msg) fprintf(stderr, "facelib-view: %s\n", msg);
    fprintf(stderr, "usage: facelib-view PACKAGE [--size WxH] [--quality 0..3] [--frames N] [--keys K1,K2,...]\n"
                    "       [--fps F] [--screenshot out.png|out-%%03d.png] [--speak \"text\" [--voice V] [--rate WPM]]\n");
    return 2;
}

/* A --screenshot name: plain, or with one %d / %0Nd for the frame number. */
static int shot_name_ok(const char *s)
{
    const char *p = strchr(s, '%');
    if (!p) return 1;
    p++;
    if (*p == '0') p++;
    while (*p >= '0' && *p <= '9') p++;
    return *p == 'd' && !strchr(p, '%');
}

static void print_list(void)
{
    int ne = fl_package_expression_count(V.pkg);
    printf("expressions (%d), page %d: keys 1-9 toggle, [ ] page\n", ne, V.page + 1);
    for (int k = 0; k < 9 && V.page * 9 + k < ne; k++) {
        int e = V.page * 9 + k;
        printf("  %d %s%s\n", k + 1, fl_package_expression_name(V.pkg, e), V.on[e] ? "  (on)" : "");
    }
}

static void retarget(void)
{
    memset(V.target, 0, sizeof(float) * (size_t)V.n);
    int ne = fl_package_expression_count(V.pkg);
    for (int e = 0; e < ne; e++)
        if (V.on[e]) {
            const float *w = fl_package_expression_weights(V.pkg, e);
            for (int i = 0; i < V.n; i++) V.target[i] += w[i];
        }
    fl_jaw jaw;
    if (V.jaw && !fl_package_jaw(V.pkg, &jaw) && jaw.has) V.target[jaw.map] += 1.0f;
}

static int screenshot(const char *path)
{
    uint8_t *rgba = malloc((size_t)V.w * (size_t)V.h * 4);
    fl_status st = rgba ? fl_gl_context_read_rgba(V.ctx, rgba) : FL_E_NOMEM;
    int ok = !st && stbi_write_png(path, V.w, V.h, 4, rgba, V.w * 4);
    free(rgba);
    if (ok) printf("screenshot %s\n", path);
    else fprintf(stderr, "facelib-view: cannot write %s (%s)\n", path, st ? fl_last_error() : "PNG");
    return ok ? 0 : -1;
}

static void press(const char *k)
{
    int ne = fl_package_expression_count(V.pkg);
    if (strlen(k) == 1 && k[0] >= '1' && k[0] <= '9') {
        int e = V.page * 9 + (k[0] - '1');
        if (e < ne) V.on[e] = !V.on[e], retarget();
    } else if (!strcmp(k, "0")) memset(V.on, 0, sizeof(int) * (size_t)(ne + 1)), V.jaw = 0, retarget();
    else if (!strcmp(k, "[")) V.page = V.page > 0 ? V.page - 1 : 0, print_list();
    else if (!strcmp(k, "]")) V.page = (V.page + 1) * 9 < ne ? V.page + 1 : V.page, print_list();
    else if (!strcmp(k, "l")) print_list();
    else if (!strcmp(k, "j")) V.jaw = !V.jaw, retarget();
    else if (!strcmp(k, "q")) V.quality = (V.quality + 1) % 4;
    else if (!strcmp(k, "s")) V.skip ^= 1u << FL_STAGE_SHADOW;
    else if (!strcmp(k, "i")) V.skip ^= 1u << FL_STAGE_IRRADIANCE;
    else if (!strcmp(k, "b")) V.skip ^= 1u << FL_STAGE_BLUR;
    else if (!strcmp(k, "p")) V.skip ^= 1u << FL_STAGE_PARTS;
    else if (!strcmp(k, "g")) V.follow = !V.follow;
    else if (!strcmp(k, "r") && V.speech) speak_again(V.speech, V.now);
    else if (!strcmp(k, "c")) V.yaw = V.pitch = 0, V.dist = 1;
    else if (!strcmp(k, "left")) V.yaw -= 10;
    else if (!strcmp(k, "right")) V.yaw += 10;
    else if (!strcmp(k, "up")) V.pitch = fminf(V.pitch + 10, 80);
    else if (!strcmp(k, "down")) V.pitch = fmaxf(V.pitch - 10, -80);
    else if (!strncmp(k, "gaze:", 5)) sscanf(k + 5, "%f:%f", &V.gaze[0], &V.gaze[1]);
    else if (!strcmp(k, "x")) {
        char name[64];
        snprintf(name, sizeof name, "facelib-view-%03d.png", V.shots++);
        screenshot(name);
    }
}

/* ---- GLFW input ----------------------------------------------------------------------- */
static void on_key(GLFWwindow *win, int key, int sc, int action, int mods)
{
    (void)sc, (void)mods;
    if (action != GLFW_PRESS) return;
    if (key == GLFW_KEY_ESCAPE) { glfwSetWindowShouldClose(win, 1); return; }
    static const struct { int key; const char *name; } map[] = {
        {GLFW_KEY_LEFT, "left"}, {GLFW_KEY_RIGHT, "right"}, {GLFW_KEY_UP, "up"}, {GLFW_KEY_DOWN, "down"},
        {GLFW_KEY_LEFT_BRACKET, "["}, {GLFW_KEY_RIGHT_BRACKET, "]"}};
    for (size_t i = 0; i < sizeof map / sizeof map[0]; i++)
        if (key == map[i].key) { press(map[i].name); return; }
    const char *name = glfwGetKeyName(key, 0);
    if (!name && key >= GLFW_KEY_0 && key <= GLFW_KEY_9) { char d[2] = {(char)('0' + key - GLFW_KEY_0), 0}; press(d); return; }
    if (name) press(name);
}

static void on_button(GLFWwindow *win, int button, int action, int mods)
{
    (void)mods;
    glfwGetCursorPos(win, &V.mx, &V.my);
    V.drag = action == GLFW_PRESS ? (button == GLFW_MOUSE_BUTTON_LEFT ? 1 : button == GLFW_MOUSE_BUTTON_RIGHT ? 2 : 0) : 0;
}

static void gaze_from_pointer(double x, double y)
{
    V.gaze[0] = (float)fmax(-40, fmin(40, (x / V.w - 0.5) * 80.0));
    V.gaze[1] = (float)fmax(-30, fmin(30, (0.5 - y / V.h) * 60.0));
}

static void on_move(GLFWwindow *win, double x, double y)
{
    (void)win;
    if (V.drag == 1) {
        V.yaw += (float)(x - V.mx) * 0.4f;
        V.pitch = fmaxf(-80, fminf(80, V.pitch + (float)(y - V.my) * 0.4f));
    }
    if (V.drag == 2 || V.follow) gaze_from_pointer(x, y);
    V.mx = x, V.my = y;
}

static void on_scroll(GLFWwindow *win, double dx, double dy)
{
    (void)win, (void)dx;
    V.dist = fmaxf(0.15f, fminf(4.0f, V.dist * powf(0.9f, (float)dy)));
}

/* ---- one frame ---------------------------------------------------------------------------- */
static fl_status frame(double t, float dt)
{
    fl_render_options ro;
    fl_render_default_options(&ro);
    ro.quality = V.quality, ro.skip = V.skip;
    fl_status st = fl_face_set_render(V.face, &ro);
    fl_face_set_parts(V.face, !(V.skip & (1u << FL_STAGE_PARTS)));
    view_frame vf = {.gaze = {V.gaze[0], V.gaze[1]}, .weights = V.weights};
    V.now = t;
    if (!st && V.driver) st = V.driver->frame(V.driver->user, V.face, t, &vf);
    if (!st && !vf.played) {   /* ease toward the wanted weights (a step would pop; 1/0.15 s time constant) */
        float a = 1.0f - expf(-dt / 0.15f);
        for (int i = 0; i < V.n; i++) V.weights[i] += a * (V.target[i] - V.weights[i]);
        st = fl_face_set_weights(V.face, V.weights);
        if (!st) st = fl_face_update(V.face, dt);
    }
    if (!st) st = fl_face_set_gaze(V.face, -1, vf.gaze[0], vf.gaze[1]);
    if (st) return st;
    fl_view view;
    fl_view_orbit(V.pkg, V.w, V.h, V.yaw, V.pitch, V.dist, NULL, &view);
    if (vf.played) fl_view_pose(V.pkg, vf.pose, &view);
    if ((st = fl_gl_context_bind_target(V.ctx))) return st;
    fl_gl_clear(0.18f, 0.19f, 0.21f);
    return fl_face_draw(V.face, &view);
}

static void title(double fps)
{
    fl_stats s;
    fl_face_stats(V.face, &s);
    char buf[1024];
    int k = snprintf(buf, sizeof buf, "facelib-view %s | q%d%s%s%s%s | gaze %.0f,%.0f | %.1f fps | ms:",
                     fl_package_name(V.pkg), V.quality, V.skip & (1u << FL_STAGE_SHADOW) ? " -shadow" : "",
                     V.skip & (1u << FL_STAGE_IRRADIANCE) ? " -irr" : "", V.skip & (1u << FL_STAGE_BLUR) ? " -blur" : "",
                     V.skip & (1u << FL_STAGE_PARTS) ? " -parts" : "", V.gaze[0], V.gaze[1], fps);
    for (int i = 0; i < FL_STAGE_COUNT && k < (int)sizeof buf - 40; i++)
        if (s.stage[i].count) k += snprintf(buf + k, sizeof buf - (size_t)k, " %s %.2f", s.stage[i].name,
                                            s.stage[i].gpu_avg_ms > 0 ? s.stage[i].gpu_avg_ms : s.stage[i].cpu_avg_ms);
    int ne = fl_package_expression_count(V.pkg);
    for (int e = 0; e < ne && k < (int)sizeof buf - 40; e++)
        if (V.on[e]) k += snprintf(buf + k, sizeof buf - (size_t)k, " +%s", fl_package_expression_name(V.pkg, e));
    if (V.jaw && k < (int)sizeof buf - 10) k += snprintf(buf + k, sizeof buf - (size_t)k, " +jaw");
    glfwSetWindowTitle(glfwGetCurrentContext(), buf);
    printf("%s\n", buf + strlen("facelib-view "));
    fl_face_stats_reset(V.face);
}

int main(int argc, char **argv)
{
    const char *pkg_dir = NULL, *keys = NULL, *shot = NULL, *speak = NULL, *voice = "en-us", *rate = "150";
    long frames = -1;
    double fps = 30.0;
    V.w = 800, V.h = 800, V.dist = 1.0f, V.quality = 3;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) { usage(NULL); return 0; }
        else if (a[0] == '-' && a[1] == '-' && !v) return usage("missing value after an option");
        else if (!strcmp(a, "--size")) { if (sscanf(v, "%dx%d", &V.w, &V.h) != 2 || V.w < 16 || V.h < 16 || V.w > 8192 || V.h > 8192) return usage("--size needs WxH, 16..8192"); i++; }
        else if (!strcmp(a, "--frames")) { char *e; frames = strtol(v, &e, 10); if (*e || frames < 1) return usage("--frames needs N >= 1"); i++; }
        else if (!strcmp(a, "--keys")) keys = v, i++;
        else if (!strcmp(a, "--quality")) { char *e; V.quality = (int)strtol(v, &e, 10); if (*e || V.quality < 0 || V.quality > 3) return usage("--quality needs 0..3"); i++; }
        else if (!strcmp(a, "--screenshot")) { if (!shot_name_ok(v)) return usage("--screenshot: one %d (or %0Nd) at most, no other %"); shot = v, i++; }
        else if (!strcmp(a, "--fps")) { char *e; fps = strtod(v, &e); if (*e || !(fps >= 1 && fps <= 1000)) return usage("--fps needs 1..1000"); i++; }
        else if (!strcmp(a, "--speak")) speak = v, i++;
        else if (!strcmp(a, "--voice")) voice = v, i++;
        else if (!strcmp(a, "--rate")) { char *e; long r = strtol(v, &e, 10); if (*e || r < 80 || r > 450) return usage("--rate needs 80..450 words per minute"); rate = v, i++; }
        else if (a[0] == '-') return usage("unknown option");
        else if (!pkg_dir) pkg_dir = a;
        else return usage("more than one package given");
    }
    if (!pkg_dir) return usage("no package given");
    setvbuf(stdout, NULL, _IOLBF, 0);   /* the per-second lines reach a log as they happen */
    struct sigaction sa = {.sa_handler = on_signal};
    sigaction(SIGINT, &sa, NULL), sigaction(SIGTERM, &sa, NULL);
    fl_status st = fl_package_load(pkg_dir, &V.pkg);
    if (st) { fprintf(stderr, "facelib-view: %s\n", fl_last_error()); return 2; }
    int code = 0;
    if ((st = fl_gl_context_create(FL_GL_GLFW, V.w, V.h, &V.ctx)) || (st = fl_face_create(V.pkg, NULL, &V.face))) {
        fprintf(stderr, "facelib-view: %s\n", fl_last_error());
        code = 1;
        goto done;
    }
    V.n = fl_face_weight_count(V.face);
    int ne = fl_package_expression_count(V.pkg);
    V.on = calloc((size_t)ne + 1, sizeof(int));
    V.target = calloc((size_t)V.n + 1, sizeof(float));
    V.weights = calloc((size_t)V.n + 1, sizeof(float));
    if (!V.on || !V.target || !V.weights) { fprintf(stderr, "facelib-view: out of memory\n"); code = 1; goto done; }
    GLFWwindow *win = glfwGetCurrentContext();
    glfwSetKeyCallback(win, on_key);
    glfwSetMouseButtonCallback(win, on_button);
    glfwSetCursorPosCallback(win, on_move);
    glfwSetScrollCallback(win, on_scroll);
    printf("%s: %s\n", fl_package_name(V.pkg), fl_gl_context_description(V.ctx));
    print_list();
    static speaker sp;   /* static: speech_at_exit may run after main has returned */
    sp.voice = voice, sp.rate = rate;
    view_driver speech = {"speak", speak_frame, &sp};
    if (speak) {
        if (speak_open(&sp, V.pkg, pkg_dir, frames > 0)) { code = 1; goto done; }
        V.speech = &sp, V.driver = &speech;
        atexit(speech_at_exit);
        speak_request(&sp, speak);
        if (frames > 0) speak_poll(&sp, 0.0, 1);   /* scripted: the track starts at frame 0 */
        if (sp.failed && frames > 0) { code = 1; goto done; }
        if (frames < 0) printf("facelib-view: type a sentence and Enter here to speak it; r in the window repeats the last\n");
    }
    /* the scripted keys, one per frame from frame 1 */
    char *script = keys ? strdup(keys) : NULL, *cursor = script;
    double t0 = now_s(), last = t0, shown = t0;
    long f = 0, since = 0;
    while (!stop_signal && !fl_gl_context_should_close(V.ctx) && (frames < 0 || f < frames)) {
        if (cursor && *cursor && f >= 1) {
            char *comma = strchr(cursor, ',');
            if (comma) *comma = 0;
            press(cursor);
            cursor = comma ? comma + 1 : cursor + strlen(cursor);
        }
        double t = now_s();
        float dt = frames > 0 ? (float)(1.0 / fps) : (float)fmin(0.1, t - last);   /* scripted runs: fixed steps */
        last = t;
        if ((st = frame(frames > 0 ? (double)f / fps : t - t0, dt))) { fprintf(stderr, "facelib-view: %s\n", fl_last_error()); code = 1; break; }
        f++, since++;
        if (shot && frames > 0 && strchr(shot, '%')) {   /* every frame, under its number */
            char name[4200];
            snprintf(name, sizeof name, shot, (int)(f - 1));   /* checked by shot_name_ok: one %d */
            if (screenshot(name)) code = 1;
        } else if (shot && frames > 0 && f == frames && screenshot(shot)) code = 1;
        if (now_s() - shown >= 1.0 || (frames > 0 && f == frames)) {
            title(since / fmax(now_s() - shown, 1e-3));
            shown = now_s(), since = 0;
        }
        fl_gl_context_swap(V.ctx);
    }
    free(script);
done:
    speech_at_exit();
    free(V.on), free(V.target), free(V.weights);
    fl_face_destroy(V.face);
    fl_gl_context_destroy(V.ctx);
    fl_package_free(V.pkg);
    return code;
}
