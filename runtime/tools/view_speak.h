/* facelib-view --speak: the viewer's speech driver (included by facelib-view.c only).
 *
 * The speech pipeline is `facelib-bake speak`'s, run as a child process (text → track.json +
 * speech.wav through espeak-ng and the coarticulation model; nothing of it is redone here):
 * FACELIB_BAKE names the program, else the one beside this binary, the repository's
 * .venv/bin/facelib-bake (build/bin/../../.venv) or facelib-bake on PATH. The track then plays
 * on the live face with fl_face_play at the viewer's time since the sentence started (the wall
 * clock; scripted runs pass frame i at i/fps), head pose and gaze from fl_track_pose, and the
 * sound through the first player that can reach a sound device (paplay with a PulseAudio
 * socket, aplay with /dev/snd, ffplay with either; FACELIB_AUDIO=off or =PLAYER chooses). No
 * device, or a scripted run (its frames are not in real time): the face speaks silently and
 * says so once. While one sentence is synthesised the window keeps drawing; lines typed on
 * stdin are spoken next, key r says the last sentence again. */
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

typedef struct view_frame {          /* what a driver may change in one frame */
    int played;                      /* 1: the driver showed the face at t (fl_face_play) */
    float pose[3], gaze[2];          /* head yaw/pitch/roll; gaze, the viewer's on entry */
    float *weights;                  /* the viewer's shown weights (a driver hands back its last) */
} view_frame;

typedef struct speaker {
    const char *pkg_dir, *voice, *rate;
    char dir[512], track_path[600], wav_path[600];
    char text[2048], pending[2048], line[2048];
    size_t line_len;
    pid_t job, audio;                /* facelib-bake speak, the player; -1 when none */
    fl_track *track;                 /* the sentence; kept until the next one has loaded (the
                                        player's key maps are cached per track pointer) */
    double start;                    /* viewer time the sentence started */
    int playing, scripted, console, audio_said, failed;
    const fl_package *pkg;
} speaker;

static int on_path(const char *prog)
{
    const char *path = getenv("PATH");
    char buf[4096];
    while (path && *path) {
        size_t n = strcspn(path, ":");
        if (n && snprintf(buf, sizeof buf, "%.*s/%s", (int)n, path, prog) < (int)sizeof buf && !access(buf, X_OK)) return 1;
        path += n + (path[n] == ':');
    }
    return 0;
}

/* The player of speech.wav, or NULL with the reason in why. */
static const char *audio_player(char *why, size_t len)
{
    const char *env = getenv("FACELIB_AUDIO"), *xdg = getenv("XDG_RUNTIME_DIR");
    if (env && !strcmp(env, "off")) { snprintf(why, len, "FACELIB_AUDIO=off"); return NULL; }
    if (env && *env) return env;
    char sock[600];
    int pulse = getenv("PULSE_SERVER") != NULL;
    if (xdg && snprintf(sock, sizeof sock, "%s/pulse/native", xdg) < (int)sizeof sock) pulse |= !access(sock, F_OK);
    int alsa = !access("/dev/snd", F_OK);
    if (pulse && on_path("paplay")) return "paplay";
    if (alsa && on_path("aplay")) return "aplay";
    if ((pulse || alsa) && on_path("ffplay")) return "ffplay";
    snprintf(why, len, (pulse || alsa) ? "no player found (install pulseaudio-utils, alsa-utils or ffmpeg)"
                                       : "no sound device (no PulseAudio socket, no /dev/snd)");
    return NULL;
}

static void stop_child(pid_t *pid)
{
    if (*pid > 0) kill(*pid, SIGTERM), waitpid(*pid, NULL, 0);
    *pid = -1;
}

static void start_audio(speaker *sp)
{
    stop_child(&sp->audio);
    char why[160] = "";
    const char *player = sp->scripted ? NULL : audio_player(why, sizeof why);
    if (!player) {
        if (!sp->audio_said++)
            printf("facelib-view: audio off: %s; the face speaks silently\n", sp->scripted ? "a scripted run's frames are not in real time" : why);
        return;
    }
    if ((sp->audio = fork()) == 0) {
        int null = open("/dev/null", O_RDONLY);   /* ffplay reads keys from stdin: not ours */
        if (null >= 0) dup2(null, 0);
        if (!strcmp(player, "ffplay")) execlp(player, player, "-nodisp", "-autoexit", "-loglevel", "error", sp->wav_path, (char *)NULL);
        else if (!strcmp(player, "aplay")) execlp(player, player, "-q", sp->wav_path, (char *)NULL);
        else execlp(player, player, sp->wav_path, (char *)NULL);
        fprintf(stderr, "facelib-view: cannot run %s (%s)\n", player, strerror(errno));
        _exit(127);
    }
    if (sp->audio < 0 && !sp->audio_said++) printf("facelib-view: audio off: cannot start %s\n", player);
}

/* Start `facelib-bake speak` on text (a running one finishes first: the newest text waits). */
static void speak_request(speaker *sp, const char *text)
{
    if (sp->job > 0) { snprintf(sp->pending, sizeof sp->pending, "%s", text); return; }
    snprintf(sp->text, sizeof sp->text, "%s", text);
    char self[4096], bake[4200] = "";
    const char *env = getenv("FACELIB_BAKE");
    ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
    if (env && *env) snprintf(bake, sizeof bake, "%s", env);
    else if (n > 0) {
        self[n] = 0;
        char *slash = strrchr(self, '/');
        if (slash) *slash = 0;
        snprintf(bake, sizeof bake, "%s/facelib-bake", self);
        if (access(bake, X_OK)) snprintf(bake, sizeof bake, "%s/../../.venv/bin/facelib-bake", self);
        if (access(bake, X_OK)) bake[0] = 0;
    }
    printf("facelib-view: speaking \"%s\"\n", text);
    fflush(stdout);
    if ((sp->job = fork()) == 0) {
        int null = open("/dev/null", O_RDONLY);
        if (null >= 0) dup2(null, 0);
        const char *prog = bake[0] ? bake : "facelib-bake";
        execlp(prog, prog, "speak", sp->pkg_dir, "--out", sp->track_path, "--wav", sp->wav_path, "--voice", sp->voice,
               "--rate", sp->rate, "--", sp->text, (char *)NULL);
        fprintf(stderr, "facelib-view: cannot run %s (%s); set FACELIB_BAKE to the facelib-bake program\n", prog, strerror(errno));
        _exit(127);
    }
    if (sp->job < 0) fprintf(stderr, "facelib-view: cannot start facelib-bake (%s)\n", strerror(errno)), sp->failed = 1;
}

/* A finished job: load its track and start it (with the sound) at viewer time t. */
static void speak_poll(speaker *sp, double t, int block)
{
    int status = 0;
    if (sp->job <= 0 || waitpid(sp->job, &status, block ? 0 : WNOHANG) <= 0) return;
    sp->job = -1;
    fl_track *tr = NULL;
    if (!WIFEXITED(status) || WEXITSTATUS(status)) {
        fprintf(stderr, "facelib-view: facelib-bake speak failed (exit %d)\n", WIFEXITED(status) ? WEXITSTATUS(status) : -1);
        sp->failed = 1;
    } else if (fl_track_load(sp->track_path, sp->pkg, &tr)) {
        fprintf(stderr, "facelib-view: %s\n", fl_last_error());
        sp->failed = 1;
    } else {
        for (int i = 0, nu = fl_track_unresolved_count(tr); i < nu && i < 8; i++)
            fprintf(stderr, "facelib-view: warning: %s is not in the package (left out)\n", fl_track_unresolved_name(tr, i));
        fl_track_free(sp->track);   /* after tr exists: a new track never reuses the old address */
        sp->track = tr, sp->playing = 1, sp->start = t;
        printf("facelib-view: playing %.2f s, %d keys\n", (double)fl_track_duration(tr), fl_track_key_count(tr));
        start_audio(sp);
    }
    if (sp->pending[0]) {
        char next[sizeof sp->pending];
        memcpy(next, sp->pending, sizeof next);
        sp->pending[0] = 0;
        speak_request(sp, next);
    }
}

/* Lines typed on stdin (interactive runs): each one is spoken. */
static void console_poll(speaker *sp)
{
    struct pollfd pfd = {.fd = 0, .events = POLLIN};
    while (sp->console && poll(&pfd, 1, 0) > 0) {
        char c;
        ssize_t n = read(0, &c, 1);
        if (n <= 0) { sp->console = 0; break; }   /* end of input (or /dev/null) */
        if (c != '\n' && sp->line_len + 1 < sizeof sp->line) { sp->line[sp->line_len++] = c; continue; }
        sp->line[sp->line_len] = 0;
        if (c == '\n' && sp->line_len) speak_request(sp, sp->line);
        sp->line_len = 0;
    }
}

static fl_status speak_frame(void *user, fl_face *face, double t, view_frame *vf)
{
    speaker *sp = user;
    console_poll(sp);
    speak_poll(sp, t, 0);
    if (sp->audio > 0 && waitpid(sp->audio, NULL, WNOHANG) > 0) sp->audio = -1;
    if (!sp->track || !sp->playing) return FL_OK;
    float tt = (float)(t - sp->start), dur = fl_track_duration(sp->track), pose[3], gaze[2];
    if (tt > dur) {   /* done: hand the viewer the last weights, it eases on from there */
        sp->playing = 0;
        fl_track_weights(sp->track, dur, vf->weights);
        return FL_OK;
    }
    fl_status st = fl_face_play(face, sp->track, tt);
    fl_track_pose(sp->track, tt, pose, gaze);
    memcpy(vf->pose, pose, sizeof pose);
    for (int i = 0; i < 2; i++) vf->gaze[i] = fmaxf(-60.0f, fminf(60.0f, vf->gaze[i] + gaze[i]));
    vf->played = 1;
    return st;
}

/* Key r: the last sentence again (its track and sound, no new synthesis). */
static void speak_again(speaker *sp, double t)
{
    if (!sp->track) return;
    sp->playing = 1, sp->start = t;
    start_audio(sp);
}

static int speak_open(speaker *sp, const fl_package *pkg, const char *pkg_dir, int scripted)
{
    const char *tmp = getenv("TMPDIR");
    snprintf(sp->dir, sizeof sp->dir, "%s/facelib-view-XXXXXX", tmp && *tmp ? tmp : "/tmp");
    if (!mkdtemp(sp->dir)) { fprintf(stderr, "facelib-view: cannot make %s (%s)\n", sp->dir, strerror(errno)); return -1; }
    snprintf(sp->track_path, sizeof sp->track_path, "%s/track.json", sp->dir);
    snprintf(sp->wav_path, sizeof sp->wav_path, "%s/speech.wav", sp->dir);
    sp->pkg = pkg, sp->pkg_dir = pkg_dir, sp->scripted = scripted, sp->console = !scripted;
    sp->job = sp->audio = -1;
    return 0;
}

static void speak_close(speaker *sp)
{
    stop_child(&sp->audio);
    stop_child(&sp->job);
    fl_track_free(sp->track);
    sp->track = NULL;
    if (sp->dir[0]) remove(sp->track_path), remove(sp->wav_path), rmdir(sp->dir);
}
