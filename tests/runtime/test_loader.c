/* test_loader.c: good packages load with exactly the values written. The synthetic packages
 * (tests/runtime/make_test_package.py) pin every convention down value by value; the baker's
 * demo face and ICT-FaceKit must load and agree with what the runtime stages assume. */
#define _DEFAULT_SOURCE
#include "fl_test.h"

#include "fl_internal.h"

#include <sys/stat.h>
#include <time.h>

static char synth[1024], synth_half[1024];

/* make_test_package.py's formula for texel (x, y) of map k, y = 0 top row. */
static void expected_texel(int k, int x, int y, const int region[4], float out[4])
{
    out[0] = (float)k + (float)x / 16.0f;
    out[1] = (float)y / 16.0f;
    out[2] = -0.25f * (float)k;
    out[3] = x >= region[0] && x <= region[2] && y >= region[1] && y <= region[3] ? 1.0f : 0.0f;
}

static void check_synthetic(const char *dir, int half)
{
    fl_package *p = NULL;
    CHECK_STATUS(fl_package_load(dir, &p), FL_OK);
    if (p == NULL)
        return;
    CHECK(strcmp(fl_package_units(p), "cm") == 0);
    CHECK_EQ_INT(fl_package_map_is_half(p), half);
    int w, h;
    fl_package_map_size(p, &w, &h);
    CHECK_EQ_INT(w, 16);
    CHECK_EQ_INT(h, 16);
    CHECK_EQ_INT(fl_package_map_count(p), 2);
    CHECK_EQ_INT(fl_package_lod_count(p), 1);

    /* geometry: 6x6 grid; uv0 = 0.05 + 0.9·grid in v-up convention (the glb stores 1 − v) */
    fl_mesh_view m;
    CHECK_STATUS(fl_package_lod(p, 0, &m), FL_OK);
    CHECK_EQ_INT(m.vertex_count, 36);
    CHECK_EQ_INT(m.index_count, 25 * 2 * 3);
    CHECK_NEAR(m.uv0[0], 0.05, 1e-6);
    CHECK_NEAR(m.uv0[1], 0.05, 1e-6);         /* vertex 0 is the grid's bottom-left: v = 0.05, not 0.95 */
    CHECK_NEAR(m.uv0[2 * 35 + 1], 0.95, 1e-6);
    CHECK_NEAR(m.positions[3 * 7 + 0], 0.2, 1e-6);
    CHECK_NEAR(m.positions[3 * 7 + 1], 0.2, 1e-6);
    CHECK_NEAR(m.tangents[3], 1.0, 0);
    CHECK_NEAR(m.normals[2], 1.0, 0);
    CHECK_EQ_INT(m.indices[2], 7);
    CHECK_NEAR(m.deform[0], 0.0, 0);          /* x = 0 column is static */
    CHECK_NEAR(m.deform[1], 1.0, 0);
    if (half) {
        CHECK(m.uv1 == NULL);
        CHECK(m.deform_uv == m.uv0);
    } else {
        CHECK(m.uv1 != NULL);
        CHECK(m.deform_uv == m.uv1);
        CHECK_NEAR(m.uv1[1], 0.1, 1e-6);
    }
    CHECK_NEAR(p->lods[0].bounds[3], 1.0, 1e-6);

    /* maps: every texel, row 0 on top; values are exact in half too */
    int bad = 0;
    for (int k = 0; k < 2; k++) {
        fl_map_info mi;
        CHECK_STATUS(fl_package_map_info(p, k, &mi), FL_OK);
        const float *px = fl_package_map_pixels(p, k);
        CHECK(px != NULL);
        for (int y = 0; px && y < h; y++)
            for (int x = 0; x < w; x++) {
                float e[4];
                expected_texel(k, x, y, mi.region, e);
                for (int c = 0; c < 4; c++)
                    bad += px[(y * w + x) * 4 + c] != e[c];
            }
    }
    CHECK_EQ_INT(bad, 0);
    fl_map_info mi;
    CHECK_STATUS(fl_package_map_info(p, 1, &mi), FL_OK);
    CHECK(strcmp(mi.name, "eyeBlink_L") == 0 && strcmp(mi.arkit, "eyeBlinkLeft") == 0);
    CHECK(mi.source == FL_SOURCE_BLENDSHAPE);
    CHECK(mi.facs_count == 1 && strcmp(mi.facs[0], "AU45L") == 0);
    CHECK_EQ_INT(mi.region[2], 7);
    CHECK_NEAR(mi.max_displacement, 2.0, 0);

    /* names: exact, ARKit, and the other side-suffix spelling */
    CHECK_EQ_INT(fl_package_find_map(p, "eyeBlink_L"), 1);
    CHECK_EQ_INT(fl_package_find_map(p, "eyeBlinkLeft"), 1);
    CHECK_EQ_INT(fl_package_find_map(p, "EyeBlink_l"), 1);
    CHECK_EQ_INT(fl_package_find_map(p, "eyeBlinkRight"), -1);
    CHECK_EQ_INT(fl_package_find_map(p, "jawOpen"), 0);
    CHECK_EQ_INT(fl_package_find_map(p, "jaw"), -1);

    /* expressions: weights by map index, ARKit names resolved */
    CHECK_EQ_INT(fl_package_expression_count(p), 2);
    int wink = fl_package_find_expression(p, "wink");
    CHECK_EQ_INT(wink, 1);
    const float *wt = fl_package_expression_weights(p, wink);
    CHECK(wt && wt[0] == 0.5f && wt[1] == 1.0f);
    CHECK(fl_package_expression_weights(p, 0)[0] == 0.0f);

    /* texture: 12x8 RGB PNG -> RGBA8, row 0 on top */
    int tw, th;
    const uint8_t *rgba;
    CHECK_STATUS(fl_package_texture(p, "color", &tw, &th, &rgba), FL_OK);
    CHECK_EQ_INT(tw, 12);
    CHECK_EQ_INT(th, 8);
    const uint8_t *t = rgba + (2 * 12 + 3) * 4;
    CHECK(t[0] == 60 && t[1] == 60 && t[2] == 200 && t[3] == 255);
    CHECK_STATUS(fl_package_texture(p, "normal", &tw, &th, &rgba), FL_E_NAME);

    /* release: pixel memory goes, the rest stays */
    size_t before = fl_package_cpu_bytes(p);
    fl_package_release_pixels(p);
    size_t after = fl_package_cpu_bytes(p);
    CHECK_EQ_INT(before - after, 2 * 16 * 16 * 16 + 12 * 8 * 4);
    CHECK(fl_package_map_pixels(p, 0) == NULL);
    CHECK_STATUS(fl_package_lod(p, 0, &m), FL_OK);
    CHECK(m.positions != NULL);
    fl_package_free(p);
}

static void synthetic_float(void) { check_synthetic(synth, 0); }
static void synthetic_half(void) { check_synthetic(synth_half, 1); }

static void bad_arguments(void)
{
    fl_package *p = NULL;
    CHECK_STATUS(fl_package_load(NULL, &p), FL_E_ARGUMENT);
    CHECK_STATUS(fl_package_load(synth, NULL), FL_E_ARGUMENT);
    CHECK_STATUS(fl_package_load("build/test-data/no-such.facepkg", &p), FL_E_IO);
    CHECK(p == NULL);
    fl_package_free(NULL);
    fl_package_release_pixels(NULL);
    CHECK_EQ_INT(fl_package_map_count(NULL), 0);
    CHECK_EQ_INT(fl_package_find_map(NULL, "x"), -1);
    CHECK(strcmp(fl_status_name((fl_status)9999), "FL_E_UNKNOWN") == 0);
}

/* A baker package: loads, and its maps honour what the runtime relies on — the region holds
 * every texel with A > 0 or RGB != 0 (compose skips the rest), A in [0, 1], frames unit. */
static void check_real(const char *name, int min_maps)
{
    char dir[1024];
    snprintf(dir, sizeof dir, "%s/%s", fl_test_data(), name);
    struct stat sb;
    if (stat(dir, &sb) != 0) {
        if (fl_test_ci())
            CHECK_MSG(0, "%s is missing (required in CI)", dir);
        else
            SKIP("%s is missing", dir);
        return;
    }
    fl_package *p = NULL;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    CHECK_STATUS(fl_package_load(dir, &p), FL_OK);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double load_ms = (double)(t1.tv_sec - t0.tv_sec) * 1e3 + (double)(t1.tv_nsec - t0.tv_nsec) / 1e6;
    if (!p)
        return;
    int w, h;
    fl_package_map_size(p, &w, &h);
    CHECK_MSG(fl_package_map_count(p) >= min_maps, "%s has %d maps", name, fl_package_map_count(p));
    long outside = 0, bad_a = 0;
    for (int k = 0; k < fl_package_map_count(p); k++) {
        fl_map_info mi;
        fl_package_map_info(p, k, &mi);
        const float *px = fl_package_map_pixels(p, k);
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++) {
                const float *t = px + ((size_t)y * (size_t)w + (size_t)x) * 4;
                int in = x >= mi.region[0] && x <= mi.region[2] && y >= mi.region[1] && y <= mi.region[3];
                if (!in && (t[3] != 0 || t[0] != 0 || t[1] != 0 || t[2] != 0))
                    outside++;
                if (t[3] < 0 || t[3] > 1)
                    bad_a++;
            }
    }
    CHECK_MSG(outside == 0, "%s: %ld texels outside their map's region are not zero", name, outside);
    CHECK_MSG(bad_a == 0, "%s: %ld texels have A outside [0, 1]", name, bad_a);
    for (int l = 0; l < fl_package_lod_count(p); l++) {
        fl_mesh_view m;
        CHECK_STATUS(fl_package_lod(p, l, &m), FL_OK);
        long bad_frame = 0;
        for (uint32_t i = 0; i < m.vertex_count; i++) {
            const float *n = m.normals + 3 * i, *t = m.tangents + 4 * i;
            double nn = n[0] * n[0] + n[1] * n[1] + n[2] * n[2], tt = t[0] * t[0] + t[1] * t[1] + t[2] * t[2];
            double nt = n[0] * t[0] + n[1] * t[1] + n[2] * t[2];
            bad_frame += fabs(nn - 1) > 1e-4 || fabs(tt - 1) > 1e-4 || fabs(nt) > 1e-3;
        }
        CHECK_MSG(bad_frame == 0, "%s LOD %d: %ld vertices without a unit orthogonal (N, T)", name, l, bad_frame);
        if (l > 0) {
            fl_mesh_view m0;
            fl_package_lod(p, 0, &m0);
            CHECK_MSG(m.vertex_count < m0.vertex_count, "%s: LOD %d is not coarser than LOD 0", name, l);
        }
    }
    size_t held = fl_package_cpu_bytes(p);
    fl_package_release_pixels(p);
    printf("%s: %d maps %dx%d %s, %d LODs (lod0 %u vertices), %d expressions; loaded in %.0f ms, "
           "%.1f MB in memory, %.1f MB after fl_package_release_pixels\n", name, fl_package_map_count(p), w, h,
           fl_package_map_is_half(p) ? "half" : "float", fl_package_lod_count(p), p->lods[0].vertex_count,
           fl_package_expression_count(p), load_ms, held / 1e6, fl_package_cpu_bytes(p) / 1e6);
    fl_package_free(p);
}

static void demo_package(void) { check_real("demo.facepkg", 1); }

static void ict_package(void)
{
    check_real("ict.facepkg", 50);
    char dir[1024];
    snprintf(dir, sizeof dir, "%s/ict.facepkg", fl_test_data());
    fl_package *p = NULL;
    if (fl_package_load(dir, &p) != FL_OK)
        return;
    /* ICT's own spellings and ARKit's both reach its maps. */
    CHECK(fl_package_find_map(p, "jawOpen") >= 0);
    CHECK(fl_package_find_map(p, "eyeBlink_L") >= 0);
    CHECK_EQ_INT(fl_package_find_map(p, "eyeBlinkLeft"), fl_package_find_map(p, "eyeBlink_L"));
    CHECK(fl_package_find_map(p, "mouthSmileRight") >= 0);
    fl_package_free(p);
}

/* Lee Perry-Smith: muscle maps only, the rig shipped beside them. */
static void lps_package(void)
{
    check_real("lps.facepkg", 20);
    char dir[1024];
    snprintf(dir, sizeof dir, "%s/lps.facepkg", fl_test_data());
    fl_package *p = NULL;
    if (fl_package_load(dir, &p) != FL_OK)
        return;
    fl_map_info mi;
    int muscles = 0;
    for (int i = 0; i < fl_package_map_count(p); i++)
        muscles += fl_package_map_info(p, i, &mi) == FL_OK && mi.source == FL_SOURCE_MUSCLE;
    CHECK_MSG(muscles >= 20, "%d muscle maps", muscles);
    CHECK(p->muscles_file != NULL);
    fl_package_free(p);
}

/* Out of memory at every stage of a load gives FL_E_NOMEM, never a crash: a child process
 * loads the demo package under address-space limits from just above its own size upward.
 * (Not under ASan, whose shadow memory needs the address space.) */
#if defined(__SANITIZE_ADDRESS__)
#define FL_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define FL_ASAN 1
#endif
#endif
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#ifndef FL_ASAN
static long vm_size_kb(void)
{
    FILE *f = fopen("/proc/self/status", "r");
    char line[256];
    long kb = -1;
    while (f && fgets(line, sizeof line, f))
        if (sscanf(line, "VmSize: %ld kB", &kb) == 1)
            break;
    if (f)
        fclose(f);
    return kb;
}
#endif

static void out_of_memory(void)
{
#ifdef FL_ASAN
    SKIP("out-of-memory limits under AddressSanitizer");
#else
    char dir[1024];
    snprintf(dir, sizeof dir, "%s/demo.facepkg", fl_test_data());
    struct stat sb;
    if (stat(dir, &sb) != 0) {
        SKIP("%s is missing", dir);
        return;
    }
    int nomem = 0, ok = 0;
    for (int mb = 1; mb <= 40; mb++) {
        fflush(stdout);
        pid_t pid = fork();
        if (pid == 0) {
            /* A fresh image: this process's heap still holds the freed pages of the
               ICT and LPS loads above, which a limit over its VmSize would hand back. */
            char mbs[16];
            snprintf(mbs, sizeof mbs, "%d", mb);
            execl("/proc/self/exe", "test_loader", "--oom-child", dir, mbs, (char *)NULL);
            _exit(3);
        }
        int ws = 0;
        waitpid(pid, &ws, 0);
        CHECK_MSG(WIFEXITED(ws) && WEXITSTATUS(ws) < 2, "limit +%d MB: %s %d", mb,
                  WIFEXITED(ws) ? "exit" : "signal", WIFEXITED(ws) ? WEXITSTATUS(ws) : WTERMSIG(ws));
        nomem += WIFEXITED(ws) && WEXITSTATUS(ws) == 1;
        ok += WIFEXITED(ws) && WEXITSTATUS(ws) == 0;
    }
    printf("out of memory: %d limits gave FL_E_NOMEM, %d loaded\n", nomem, ok);
    CHECK(nomem > 0 && ok > 0);
#endif
}

/* fl_last_error is per thread: two threads failing differently each read their own. */
#include <pthread.h>

typedef struct { const char *dir; fl_status want; int ok; } load_job;

static void *load_thread(void *arg)
{
    load_job *j = arg;
    j->ok = 1;
    for (int i = 0; i < 20; i++) {
        fl_package *p = NULL;
        fl_status st = fl_package_load(j->dir, &p);
        const char *msg = fl_last_error();
        j->ok &= st == j->want && (j->want == FL_OK ? msg[0] == 0 : strstr(msg, fl_status_name(j->want)) != NULL);
        fl_package_free(p);
    }
    return NULL;
}

static void errors_per_thread(void)
{
    load_job a = {"build/test-data/no-such.facepkg", FL_E_IO, 0};
    load_job b = {synth_half, FL_OK, 0};
    char bad[1200];
    snprintf(bad, sizeof bad, "%s/corrupt/glb_index_out_of_range", fl_test_data());
    load_job c = {bad, FL_E_GLB_INDEX, 0};
    struct stat sb;
    if (stat(bad, &sb) != 0)
        c.dir = a.dir, c.want = a.want; /* test_corrupt makes it; alone, two kinds still differ */
    pthread_t ta, tb, tc;
    pthread_create(&ta, NULL, load_thread, &a);
    pthread_create(&tb, NULL, load_thread, &b);
    pthread_create(&tc, NULL, load_thread, &c);
    pthread_join(ta, NULL);
    pthread_join(tb, NULL);
    pthread_join(tc, NULL);
    CHECK(a.ok && b.ok && c.ok);
}

#ifndef FL_ASAN
/* The child of out_of_memory, exec'd: load DIR under VmSize + MB megabytes of address space. */
static int oom_child(const char *dir, int mb)
{
    struct rlimit rl;
    rl.rlim_cur = rl.rlim_max = (rlim_t)(vm_size_kb() + 1024L * mb) * 1024;
    setrlimit(RLIMIT_AS, &rl);
    fl_package *p = NULL;
    fl_status st = fl_package_load(dir, &p);
    fl_package_free(p);
    if (st != FL_OK && st != FL_E_NOMEM)
        fprintf(stderr, "limit +%d MB: %s\n", mb, fl_last_error());
    return st == FL_OK ? 0 : st == FL_E_NOMEM ? 1 : 2;
}
#endif

int main(int argc, char **argv)
{
#ifndef FL_ASAN
    if (argc == 4 && strcmp(argv[1], "--oom-child") == 0)
        return oom_child(argv[2], atoi(argv[3]));
#else
    (void)argc;
    (void)argv;
#endif
    snprintf(synth, sizeof synth, "%s/synth/synthetic.facepkg", fl_test_data());
    snprintf(synth_half, sizeof synth_half, "%s/synth/synthetic-half.facepkg", fl_test_data());
    RUN(synthetic_float);
    RUN(synthetic_half);
    RUN(bad_arguments);
    RUN(demo_package);
    RUN(ict_package);
    RUN(lps_package);
    RUN(out_of_memory);
    RUN(errors_per_thread);
    return FL_TEST_REPORT();
}
