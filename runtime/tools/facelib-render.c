/* facelib-render: one frame of a package's displaced face, rendered by the skin passes.
 *
 *   facelib-render PACKAGE (--weights NAME=W[,NAME=W…] | --expression NAME) [--sim-steps N]
 *                  [--size WxH] [--backend osmesa|egl|cpu] [--yaw DEG] [--lod N] [--half]
 *                  [--quality 0..3] [--camera YAW,PITCH,DIST] [--light X,Y,Z]
 *                  [--debug wrinkles|irradiance|shadow|normals] --out frame.png [--dump-map final.exr]
 *                  [--gaze YAW,PITCH] [--parts on|off] [--zoom Z [--focus X,Y,Z]]
 *
 * --gaze turns both eyes (degrees; yaw > 0 toward the subject's left, pitch > 0 up);
 * --parts off leaves out the eyes, teeth, tongue and mouth cavity; --zoom magnifies the
 * picture Z times about the model-space point --focus (default: the picture's centre).
 *
 * --quality: 0 colour + normals, 1 + normal map and wrinkles, 2 + shadows, 3 + subsurface
 * scattering (default). --camera: degrees around and above the face, DIST × the distance
 * that frames it (default 0,0,1; --yaw DEG = --camera DEG,0,1). --light: the key light's
 * direction in the camera's frame (x right, y up, z toward the camera; default -0.5,0.6,1).
 * --skip shadow,irradiance,blur: leave those passes out whatever the quality.
 *
 *   facelib-render PACKAGE --track track.json [--fps 30] --out talk.mp4 | --out frames/
 *                  [--audio speech.wav] [--simulate] [--frames A:B] [--probe-vertices I,J,… --probe-out F.csv]
 *                  (and --size, --backend, --lod, --half, --quality, --camera, --light, --parts, --zoom, --focus;
 *                  --texture-size N:
 *                  irradiance and scatter texels per side, 256..1024, default the map size; --shadow-size N:
 *                  shadow map texels per side, default 1024)
 *
 * --backend cpu runs every animation and simulation stage on its CPU reference and only
 * draws through GL (OSMesa). With --track every frame i is the track at t = i/fps (never
 * the wall clock: the same inputs give the same video), round(duration·fps) frames, encoded
 * by ffmpeg (H.264 yuv420p, AAC with --audio) into a .mp4/.mkv/.mov, or written as
 * frames/frame-00000.png … when --out ends in '/'. --probe-vertices writes the displaced
 * positions of those LOD-0 vertices per frame (the lip-sync tests measure them). --sim-steps N starts the skin at rest on the neutral face,
 * switches to the expression and simulates N frames of 1/60 s (0 = no simulation).
 * Exit codes: 0 ok, 1 failure while rendering, 2 usage or unreadable package. */
#define _POSIX_C_SOURCE 200809L
#include "facelib.h"
#include "fl_tool_exr.h"

#include <stb/stb_image_write.h>
#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

static int usage(const char *msg)
{
    if (msg) fprintf(stderr, "facelib-render: %s\n", msg);
    fprintf(stderr, "usage: facelib-render PACKAGE (--weights NAME=W[,NAME=W...] | --expression NAME)\n"
                    "       [--sim-steps N] [--size WxH] [--backend osmesa|egl|cpu] [--yaw DEG] [--lod N]\n"
                    "       [--half] [--quality 0..3] [--camera YAW,PITCH,DIST] [--light X,Y,Z]\n"
                    "       [--debug wrinkles|irradiance|shadow|normals] [--skip shadow,irradiance,blur,wrinkles]\n"
                    "       --out frame.png [--dump-map final.exr]\n"
                    "       [--gaze YAW,PITCH] [--parts on|off] [--zoom Z [--focus X,Y,Z]]\n"
                    "   or: facelib-render PACKAGE --track track.json [--fps 30] --out talk.mp4|frames/ [--audio speech.wav]\n"
                    "       [--simulate] [--frames A:B] [--probe-vertices I,J,... --probe-out probe.csv] [--size WxH] [--backend ...]\n"
                    "       [--quality 0..3] [--camera YAW,PITCH,DIST] [--light X,Y,Z]\n");
    return 2;
}

/* Write beside the destination and rename into place: never a half-written file. */
static int tmp_name(char *buf, size_t n, const char *path) { return snprintf(buf, n, "%s.tmp%ld", path, (long)getpid()) >= (int)n; }
static int write_atomic_png(const char *path, int w, int h, const uint8_t *rgba);

/* Frame i's pixels to the video pipe or as DIR/frame-NNNNN.png (dir: NULL = none); 1 on failure, said. */
static int put_frame(FILE *pipe_out, const char *dir, int w, int h, int i, const uint8_t *rgba)
{
    if (pipe_out && fwrite(rgba, (size_t)w * (size_t)h * 4, 1, pipe_out) != 1) {
        fprintf(stderr, "\nfacelib-render: ffmpeg stopped reading (see its message above)\n");
        return 1;
    }
    if (dir) {
        char path[4300];
        snprintf(path, sizeof path, "%sframe-%05d.png", dir, i);
        if (write_atomic_png(path, w, h, rgba)) { fprintf(stderr, "facelib-render: cannot write %s\n", path); return 1; }
    }
    return 0;
}

static int write_atomic_png(const char *path, int w, int h, const uint8_t *rgba)
{
    char tmp[4200];
    if (tmp_name(tmp, sizeof tmp, path) || !stbi_write_png(tmp, w, h, 4, rgba, w * 4)) return -1;
    if (rename(tmp, path)) { remove(tmp); return -1; }
    return 0;
}
static int write_atomic_exr(const char *path, int w, int h, const float *rgba)
{
    char tmp[4200];
    if (tmp_name(tmp, sizeof tmp, path) || fl_tool_write_exr(tmp, w, h, rgba)) return -1;
    if (rename(tmp, path)) { remove(tmp); return -1; }
    return 0;
}

static int fail(fl_status st, int code)
{
    const char *msg = fl_last_error();
    fprintf(stderr, "facelib-render: %s\n", msg[0] ? msg : fl_status_name(st));
    return code;
}

/* ---- --track: a video (or PNG sequence) of an animation track -------------------------- */
typedef struct track_job {
    const char *track, *audio, *probe, *probe_out;
    float fps;
    int simulate, first, last;   /* frames [first, last) (last = -1: to the end) */
    int parts, has_focus;        /* --parts, --zoom/--focus as for one frame */
    float zoom, focus[3];
} track_job;

/* --zoom/--focus: magnify about the focus in normalised device coordinates. */
static void zoom_view(fl_view *view, float zoom, const float focus[3], int has_focus)
{
    if (!(zoom > 1.0f) && !has_focus) return;
    float c[4];
    for (int r = 0; r < 4; r++)
        c[r] = view->mvp[r] * focus[0] + view->mvp[4 + r] * focus[1] + view->mvp[8 + r] * focus[2] + view->mvp[12 + r];
    float cx = has_focus ? c[0] / c[3] : 0.0f, cy = has_focus ? c[1] / c[3] : 0.0f;
    for (int col = 0; col < 4; col++) {
        float *m = view->mvp + 4 * col;
        m[0] = zoom * (m[0] - cx * m[3]), m[1] = zoom * (m[1] - cy * m[3]);
    }
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int ends_with(const char *s, const char *tail)
{
    size_t n = strlen(s), m = strlen(tail);
    return n >= m && !strcmp(s + n - m, tail);
}

/* ffmpeg reading raw RGBA frames on a pipe (argv, no shell: any file name works). */
static FILE *ffmpeg_open(const char *tmp, int w, int h, float fps, const char *audio, pid_t *pid)
{
    int fd[2];
    if (pipe(fd)) return NULL;
    char size[32], rate[32];
    snprintf(size, sizeof size, "%dx%d", w, h);
    snprintf(rate, sizeof rate, "%g", (double)fps);
    const char *argv[40];
    int a = 0;
    const char *head[] = {"ffmpeg", "-hide_banner", "-loglevel", "error", "-nostdin", "-y", "-f", "rawvideo",
                          "-pix_fmt", "rgba", "-s", size, "-framerate", rate, "-i", "pipe:0"};
    for (size_t i = 0; i < sizeof head / sizeof *head; i++) argv[a++] = head[i];
    if (audio) argv[a++] = "-i", argv[a++] = audio, argv[a++] = "-map", argv[a++] = "0:v", argv[a++] = "-map", argv[a++] = "1:a";
    const char *video[] = {"-c:v", "libx264", "-preset", "medium", "-crf", "18", "-pix_fmt", "yuv420p", "-movflags", "+faststart"};
    for (size_t i = 0; i < sizeof video / sizeof *video; i++) argv[a++] = video[i];
    if (audio) argv[a++] = "-c:a", argv[a++] = "aac", argv[a++] = "-b:a", argv[a++] = "128k";
    argv[a++] = "-f", argv[a++] = "mp4", argv[a++] = tmp, argv[a] = NULL;
    if (ends_with(tmp, ".mkv")) argv[a - 2] = "matroska";
    if ((*pid = fork()) < 0) { close(fd[0]), close(fd[1]); return NULL; }
    if (*pid == 0) {
        dup2(fd[0], 0);
        close(fd[0]), close(fd[1]);
        execvp("ffmpeg", (char *const *)argv);
        fprintf(stderr, "facelib-render: cannot run ffmpeg (%s); install it (scripts/install-deps.sh)\n", strerror(errno));
        _exit(127);
    }
    close(fd[0]);
    return fdopen(fd[1], "wb");
}

static int parse_probe(const char *spec, int **out, int *count)
{
    *count = 0;
    *out = NULL;
    for (const char *p = spec; p && *p;) {
        char *end;
        long v = strtol(p, &end, 10);
        if (end == p || v < 0) return -1;
        int *g = realloc(*out, sizeof(int) * (size_t)(*count + 1));
        if (!g) return -1;
        *out = g, g[(*count)++] = (int)v;
        p = *end == ',' ? end + 1 : end;
        if (*end && *end != ',') return -1;
    }
    return *count > 0 ? 0 : -1;
}

static int render_track(const char *pkg_dir, const track_job *job, const char *out, const char *backend, int w, int h,
                        int lod, int half, const fl_render_options *ro, float yaw, float pitch, float dist, const float light[3])
{
    int backends = !strcmp(backend, "egl") ? FL_GL_EGL : FL_GL_OSMESA;
    int video = ends_with(out, ".mp4") || ends_with(out, ".mkv") || ends_with(out, ".mov");
    int frames_dir = ends_with(out, "/");
    if (!video && !frames_dir && !job->probe_out) return usage("with --track, --out is a .mp4/.mkv/.mov or a folder ending in '/'");
    if (job->audio && !video) return usage("--audio needs a video --out (.mp4/.mkv/.mov)");
    if (job->audio && access(job->audio, R_OK)) { fprintf(stderr, "facelib-render: cannot read %s\n", job->audio); return 2; }
    int *probe = NULL, nprobe = 0;
    if (job->probe && parse_probe(job->probe, &probe, &nprobe)) return usage("--probe-vertices needs vertex indices I,J,…");
    if (!job->probe != !job->probe_out) { free(probe); return usage("--probe-vertices and --probe-out go together"); }

    fl_package *pkg = NULL;
    fl_track *track = NULL;
    fl_status st = fl_package_load(pkg_dir, &pkg);
    if (st) { free(probe); return fail(st, 2); }
    if ((st = fl_track_load(job->track, pkg, &track))) { free(probe); fl_package_free(pkg); return fail(st, 2); }
    int nun = fl_track_unresolved_count(track);
    if (nun) {
        fprintf(stderr, "facelib-render: warning: %d name(s) of %s are not in %s and are left out:", nun, job->track, pkg_dir);
        for (int i = 0; i < nun && i < 12; i++) fprintf(stderr, " %s", fl_track_unresolved_name(track, i));
        fprintf(stderr, "%s\n", nun > 12 ? " …" : "");
    }
    int total = (int)lround((double)fl_track_duration(track) * job->fps);
    if (total < 1) total = 1;
    int first = job->first, last = job->last < 0 || job->last > total ? total : job->last;
    if (first >= last) { fprintf(stderr, "facelib-render: --frames selects no frame (the track has %d)\n", total); free(probe); fl_track_free(track); fl_package_free(pkg); return 2; }

    fl_gl_context *ctx = NULL;
    fl_face *face = NULL;
    uint8_t *rgba = NULL;
    float *pos = NULL, *nrm = NULL;
    FILE *pipe_out = NULL, *probe_f = NULL;
    pid_t pid = -1;
    int code = 0;
    char tmp[4200] = "", probe_tmp[4200] = "";
    if ((st = fl_gl_context_create(backends, w, h, &ctx))) { code = fail(st, 1); goto done; }
    fl_face_options opt = {0};
    opt.cpu = !strcmp(backend, "cpu");
    opt.simulate = job->simulate;
    opt.half = half;
    if ((st = fl_face_create(pkg, &opt, &face)) || (st = fl_face_set_lod(face, lod)) || (st = fl_face_set_render(face, ro))) {
        code = fail(st, 1);
        goto done;
    }
    fl_face_set_parts(face, job->parts);
    rgba = malloc((size_t)w * (size_t)h * 4);
    if (!rgba) { code = fail(FL_E_NOMEM, 1); goto done; }
    if (nprobe) {
        fl_mesh_view m;
        if ((st = fl_package_lod(pkg, lod, &m))) { code = fail(st, 1); goto done; }
        for (int i = 0; i < nprobe; i++)
            if ((uint32_t)probe[i] >= m.vertex_count) { fprintf(stderr, "facelib-render: --probe-vertices %d: LOD %d has %u vertices\n", probe[i], lod, m.vertex_count); code = 2; goto done; }
        pos = malloc((size_t)m.vertex_count * 12), nrm = malloc((size_t)m.vertex_count * 12);
        if (tmp_name(probe_tmp, sizeof probe_tmp, job->probe_out) || !pos || !nrm || !(probe_f = fopen(probe_tmp, "w"))) {
            fprintf(stderr, "facelib-render: cannot write %s\n", job->probe_out); code = 1; goto done; }
        fprintf(probe_f, "frame,t");
        for (int i = 0; i < nprobe; i++) fprintf(probe_f, ",x%d,y%d,z%d", probe[i], probe[i], probe[i]);
        fprintf(probe_f, "\n");
    }
    if (video) {
        snprintf(tmp, sizeof tmp, "%s.tmp%ld%s", out, (long)getpid(), ends_with(out, ".mkv") ? ".mkv" : ".mp4");
        signal(SIGPIPE, SIG_IGN);
        if (!(pipe_out = ffmpeg_open(tmp, w, h, job->fps, job->audio, &pid))) { fprintf(stderr, "facelib-render: cannot start ffmpeg\n"); code = 1; goto done; }
    } else if (frames_dir && mkdir(out, 0777) && errno != EEXIST) {
        fprintf(stderr, "facelib-render: cannot make %s (%s)\n", out, strerror(errno)); code = 1; goto done;
    }
    int draw = video || frames_dir;
    fl_view view0;
    fl_view_orbit(pkg, w, h, yaw, pitch, dist, light, &view0);
    double t0 = now_s();
    for (int i = first; i < last; i++) {
        float t = (float)i / job->fps, pose[3], gaze[2];
        if ((st = fl_face_play(face, track, t))) { code = fail(st, 1); goto done; }
        if (nprobe) {
            if ((st = fl_face_displaced(face, pos, nrm))) { code = fail(st, 1); goto done; }
            fprintf(probe_f, "%d,%.6f", i, (double)t);
            for (int k = 0; k < nprobe; k++) fprintf(probe_f, ",%.6f,%.6f,%.6f", pos[3 * probe[k]], pos[3 * probe[k] + 1], pos[3 * probe[k] + 2]);
            fprintf(probe_f, "\n");
        }
        if (draw) {
            fl_view view = view0;
            fl_track_pose(track, t, pose, gaze);
            fl_view_pose(pkg, pose, &view);
            zoom_view(&view, job->zoom, job->focus, job->has_focus);
            fl_face_set_gaze(face, -1, fmaxf(-60.0f, fminf(60.0f, gaze[0])), fmaxf(-60.0f, fminf(60.0f, gaze[1])));   /* the eyes (issue 11) */
            if ((st = fl_gl_context_bind_target(ctx))) { code = fail(st, 1); goto done; }
            fl_gl_clear(0.18f, 0.19f, 0.21f);
            /* the pixels one frame late (this frame's CPU stages ran while the GL finished the last one);
             * the last frame waited for */
            int got = 0;
            if ((st = fl_face_draw(face, &view)) || (st = fl_gl_context_read_rgba_late(ctx, rgba, &got))) { code = fail(st, 1); goto done; }
            if (got && (code = put_frame(pipe_out, frames_dir ? out : NULL, w, h, i - 1, rgba))) goto done;
            if (i == last - 1 && ((st = fl_gl_context_read_rgba(ctx, rgba)) || (code = put_frame(pipe_out, frames_dir ? out : NULL, w, h, i, rgba)))) {
                code = st ? fail(st, 1) : code;
                goto done;
            }
        }
        int done_n = i - first + 1, all = last - first;
        double el = now_s() - t0;
        if (isatty(2) || done_n == all || done_n % 10 == 0) {
            int bar = 30 * done_n / all;
            fprintf(stderr, "\rframe %d/%d [%.*s%*s] %.1f fps", done_n, all, bar, "==============================", 30 - bar, "",
                    el > 0 ? done_n / el : 0.0);
            if (!isatty(2) || done_n == all) fprintf(stderr, "\n");
        }
    }
    if (probe_f) {
        int bad = fclose(probe_f) != 0;
        probe_f = NULL;
        if (bad || rename(probe_tmp, job->probe_out)) { fprintf(stderr, "facelib-render: cannot write %s\n", job->probe_out); code = 1; goto done; }
        probe_tmp[0] = 0;
    }
    if (pipe_out) {
        fclose(pipe_out);
        pipe_out = NULL;
        int status = 0;
        waitpid(pid, &status, 0);
        pid = -1;
        if (!WIFEXITED(status) || WEXITSTATUS(status)) { fprintf(stderr, "facelib-render: ffmpeg failed (exit %d)\n", WIFEXITED(status) ? WEXITSTATUS(status) : -1); code = 1; goto done; }
        if (rename(tmp, out)) { fprintf(stderr, "facelib-render: cannot write %s (%s)\n", out, strerror(errno)); code = 1; goto done; }
        tmp[0] = 0;
    }
    {   /* where a frame's time went */
        fl_stats fs;
        fl_face_stats(face, &fs);
        fprintf(stderr, "per frame (ms, CPU clock; a GL pass's own time in brackets, from its timer):");
        for (int k = 0; k < FL_STAGE_COUNT; k++) {
            const fl_stage_stats *a = &fs.stage[k];
            if (!a->count) continue;
            fprintf(stderr, " %s %.1f", a->name, a->cpu_avg_ms);
            if (a->gpu_avg_ms > 0) fprintf(stderr, " [%.1f]", a->gpu_avg_ms);
            fprintf(stderr, "×%.2f", (double)a->count / (last - first));
        }
        fprintf(stderr, "\n");
    }
    printf("%s: %d frames at %g fps (t = %.3f .. %.3f s) of %s, %s, %s backend, quality %d, %dx%d -> %s%s%s\n",
           fl_package_name(pkg), last - first, (double)job->fps, first / (double)job->fps, (last - 1) / (double)job->fps,
           job->track, fl_gl_context_description(ctx), backend, ro->quality, w, h, draw ? out : job->probe_out, job->audio ? " with " : "",
           job->audio ? job->audio : "");
done:
    if (pipe_out) fclose(pipe_out);
    if (pid > 0) waitpid(pid, NULL, 0);
    if (tmp[0]) remove(tmp);
    if (probe_f) fclose(probe_f);
    if (probe_tmp[0]) remove(probe_tmp);
    free(rgba), free(pos), free(nrm), free(probe);
    fl_face_destroy(face);
    fl_gl_context_destroy(ctx);
    fl_track_free(track);
    fl_package_free(pkg);
    return code;
}

int main(int argc, char **argv)
{
    const char *pkg_dir = NULL, *weights = NULL, *expression = NULL, *out = NULL, *dump = NULL, *backend = "osmesa";
    int w = 512, h = 512, sim_steps = 0, lod = 0, half = 0;
    float yaw = 0.0f, pitch = 0.0f, dist = 1.0f, light[3] = {-0.5f, 0.6f, 1.0f};
    float gaze[2] = {0.0f, 0.0f}, zoom = 1.0f, focus[3] = {0, 0, 0};
    int parts = 1, has_focus = 0;
    fl_render_options ro;
    fl_render_default_options(&ro);
    track_job job = {.fps = 30.0f, .last = -1};
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) { usage(NULL); return 0; }
        else if (!strcmp(a, "--half")) half = 1;
        else if (!strcmp(a, "--simulate")) job.simulate = 1;
        else if (a[0] == '-' && a[1] == '-' && !v) return usage("missing value after an option");
        else if (!strcmp(a, "--weights")) weights = v, i++;
        else if (!strcmp(a, "--track")) job.track = v, i++;
        else if (!strcmp(a, "--audio")) job.audio = v, i++;
        else if (!strcmp(a, "--probe-vertices")) job.probe = v, i++;
        else if (!strcmp(a, "--probe-out")) job.probe_out = v, i++;
        else if (!strcmp(a, "--fps")) { char *e; job.fps = strtof(v, &e); if (*e || !(job.fps >= 1.0f && job.fps <= 240.0f)) return usage("--fps needs 1..240"); i++; }
        else if (!strcmp(a, "--frames")) { if (sscanf(v, "%d:%d", &job.first, &job.last) != 2 || job.first < 0 || job.last <= job.first) return usage("--frames needs A:B (frames A..B-1)"); i++; }
        else if (!strcmp(a, "--expression")) expression = v, i++;
        else if (!strcmp(a, "--out")) out = v, i++;
        else if (!strcmp(a, "--dump-map")) dump = v, i++;
        else if (!strcmp(a, "--backend")) backend = v, i++;
        else if (!strcmp(a, "--sim-steps")) { char *e; sim_steps = (int)strtol(v, &e, 10); if (*e || sim_steps < 0 || sim_steps > 100000) return usage("--sim-steps needs 0..100000"); i++; }
        else if (!strcmp(a, "--lod")) { char *e; lod = (int)strtol(v, &e, 10); if (*e || lod < 0) return usage("--lod needs a level"); i++; }
        else if (!strcmp(a, "--yaw")) { char *e; yaw = strtof(v, &e); if (*e) return usage("--yaw needs degrees"); i++; }
        else if (!strcmp(a, "--shadow-size")) { char *e; ro.shadow_size = (int)strtol(v, &e, 10); if (*e || ro.shadow_size < 64 || ro.shadow_size > 4096) return usage("--shadow-size needs 64..4096"); i++; }
        else if (!strcmp(a, "--texture-size")) { char *e; ro.texture_size = (int)strtol(v, &e, 10); if (*e || ro.texture_size < 256 || ro.texture_size > 1024) return usage("--texture-size needs 256..1024"); i++; }
        else if (!strcmp(a, "--skip")) {
            static const char *const names[] = {"shadow", "irradiance", "blur", "wrinkles"};
            static const fl_stage stages[] = {FL_STAGE_SHADOW, FL_STAGE_IRRADIANCE, FL_STAGE_BLUR, FL_STAGE_WRINKLES};
            for (const char *q = v; *q;) {
                size_t len = strcspn(q, ",");
                int k = 0;
                while (k < 4 && (strlen(names[k]) != len || strncmp(q, names[k], len))) k++;
                if (k == 4) return usage("--skip takes shadow, irradiance, blur, wrinkles (comma-separated)");
                ro.skip |= 1u << stages[k];
                q += len + (q[len] == ',');
            }
            i++;
        }
        else if (!strcmp(a, "--gaze")) { if (sscanf(v, "%f,%f", &gaze[0], &gaze[1]) != 2) return usage("--gaze needs YAW,PITCH in degrees"); i++; }
        else if (!strcmp(a, "--parts")) { if (strcmp(v, "on") && strcmp(v, "off")) return usage("--parts needs on or off"); parts = !strcmp(v, "on"); i++; }
        else if (!strcmp(a, "--zoom")) { char *e; zoom = strtof(v, &e); if (*e || !(zoom >= 1.0f && zoom <= 100.0f)) return usage("--zoom needs 1..100"); i++; }
        else if (!strcmp(a, "--focus")) { if (sscanf(v, "%f,%f,%f", &focus[0], &focus[1], &focus[2]) != 3) return usage("--focus needs X,Y,Z"); has_focus = 1; i++; }
        else if (!strcmp(a, "--quality")) { char *e; ro.quality = (int)strtol(v, &e, 10); if (*e || ro.quality < 0 || ro.quality > 3) return usage("--quality needs 0..3"); i++; }
        else if (!strcmp(a, "--camera")) {
            if (sscanf(v, "%f,%f,%f", &yaw, &pitch, &dist) != 3 || !(dist > 0.0f) || pitch < -89.0f || pitch > 89.0f)
                return usage("--camera needs YAW,PITCH,DIST (degrees, degrees in -89..89, DIST > 0)");
            i++;
        } else if (!strcmp(a, "--light")) {
            if (sscanf(v, "%f,%f,%f", &light[0], &light[1], &light[2]) != 3 ||
                light[0] * light[0] + light[1] * light[1] + light[2] * light[2] < 1e-12f)
                return usage("--light needs X,Y,Z, not all zero");
            i++;
        } else if (!strcmp(a, "--debug")) {
            static const char *const views[] = {"none", "wrinkles", "irradiance", "shadow", "normals"};
            int k = 0;
            while (k < 5 && strcmp(v, views[k])) k++;
            if (k == 5) return usage("--debug needs wrinkles, irradiance, shadow or normals");
            ro.debug = (fl_debug_view)k, i++;
        } else if (!strcmp(a, "--size")) {
            if (sscanf(v, "%dx%d", &w, &h) != 2 || w < 1 || h < 1 || w > 8192 || h > 8192) return usage("--size needs WxH, 1..8192");
            i++;
        } else if (a[0] == '-') return usage("unknown option");
        else if (!pkg_dir) pkg_dir = a;
        else return usage("more than one package given");
    }
    if (!pkg_dir) return usage("no package given");
    if (job.track) {
        if (weights || expression || dump || sim_steps) return usage("--track does not go with --weights, --expression, --dump-map or --sim-steps");
        if (!out && !job.probe_out) return usage("--out is required");
        if (strcmp(backend, "osmesa") && strcmp(backend, "egl") && strcmp(backend, "cpu")) return usage("--backend must be osmesa, egl or cpu");
        job.parts = parts, job.zoom = zoom, job.has_focus = has_focus;
        memcpy(job.focus, focus, sizeof focus);
        return render_track(pkg_dir, &job, out ? out : "", backend, w, h, lod, half, &ro, yaw, pitch, dist, light);
    }
    if (!out) return usage("--out is required");
    if (weights && expression) return usage("give --weights or --expression, not both");
    int backends = !strcmp(backend, "osmesa") || !strcmp(backend, "cpu") ? FL_GL_OSMESA
                 : !strcmp(backend, "egl")                             ? FL_GL_EGL : 0;
    if (!backends) return usage("--backend must be osmesa, egl or cpu");

    fl_package *pkg = NULL;
    fl_status st = fl_package_load(pkg_dir, &pkg);
    if (st) return fail(st, 2);
    fl_gl_context *ctx = NULL;
    if ((st = fl_gl_context_create(backends, w, h, &ctx))) { fl_package_free(pkg); return fail(st, 1); }
    fl_face_options opt = {0};
    opt.cpu = !strcmp(backend, "cpu");
    opt.simulate = sim_steps > 0;
    opt.half = half;
    fl_face *face = NULL;
    int code = 0;
    float *wts = NULL, *map = NULL;
    uint8_t *rgba = NULL;
    if ((st = fl_face_create(pkg, &opt, &face)) || (st = fl_face_set_render(face, &ro))) { code = fail(st, 1); goto done; }
    int n = fl_face_weight_count(face);
    wts = calloc((size_t)n + 1, sizeof(float));
    if (!wts) { code = fail(FL_E_NOMEM, 1); goto done; }
    if (weights) st = fl_face_parse_weights(face, weights, wts);
    else if (expression) st = fl_face_expression_weights(face, expression, wts);
    if (st) { code = fail(st, 2); goto done; }
    if (sim_steps > 0) {   /* at rest on neutral, then the expression as a step change */
        float *zero = calloc((size_t)n + 1, sizeof(float));
        st = zero ? fl_face_set_weights(face, zero) : FL_E_NOMEM;
        free(zero);
        if (!st) st = fl_face_update(face, 0.0f);
    }
    if (!st) st = fl_face_set_weights(face, wts);
    if (!st) st = fl_face_set_lod(face, lod);
    if (!st) st = fl_face_set_gaze(face, -1, gaze[0], gaze[1]);
    fl_face_set_parts(face, parts);
    if (!st) st = fl_face_update(face, sim_steps > 0 ? 1.0f / 60.0f : 0.0f);
    for (int s = 1; s < sim_steps && !st; s++) st = fl_face_update(face, 1.0f / 60.0f);
    if (st) { code = fail(st, 1); goto done; }
    fl_view view;
    fl_view_orbit(pkg, w, h, yaw, pitch, dist, light, &view);
    zoom_view(&view, zoom, focus, has_focus);
    if ((st = fl_gl_context_bind_target(ctx))) { code = fail(st, 1); goto done; }
    /* clear to a neutral backdrop; the face draws with depth testing */
    fl_gl_clear(0.18f, 0.19f, 0.21f);
    if ((st = fl_face_draw(face, &view))) { code = fail(st, 1); goto done; }
    rgba = malloc((size_t)w * (size_t)h * 4);
    if (!rgba || (st = fl_gl_context_read_rgba(ctx, rgba))) { code = fail(rgba ? st : FL_E_NOMEM, 1); goto done; }
    if (write_atomic_png(out, w, h, rgba)) { fprintf(stderr, "facelib-render: cannot write %s\n", out); code = 1; goto done; }
    if (dump) {
        int mw, mh;
        fl_package_map_size(pkg, &mw, &mh);
        map = malloc((size_t)mw * (size_t)mh * 16);
        if (!map || (st = fl_face_read_map(face, map))) { code = fail(map ? st : FL_E_NOMEM, 1); goto done; }
        if (write_atomic_exr(dump, mw, mh, map)) { fprintf(stderr, "facelib-render: cannot write %s\n", dump); code = 1; goto done; }
    }
    printf("%s: %s, %s backend, %dx%d -> %s%s%s\n", fl_package_name(pkg), fl_gl_context_description(ctx), backend, w, h,
           out, dump ? ", map -> " : "", dump ? dump : "");
done:
    free(wts), free(map), free(rgba);
    fl_face_destroy(face);
    fl_gl_context_destroy(ctx);
    fl_package_free(pkg);
    return code;
}
