/* fl_test.h: the C tests' harness, a few macros. A check that fails prints where and why
 * and marks the test failed; FL_TEST_MAIN returns 1 if any check failed. */
#ifndef FL_TEST_H
#define FL_TEST_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int fl_test_failures, fl_test_checks, fl_test_skips;

#define CHECK(cond) do { fl_test_checks++; if (!(cond)) { fl_test_failures++; \
    fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); } } while (0)
#define CHECK_MSG(cond, ...) do { fl_test_checks++; if (!(cond)) { fl_test_failures++; \
    fprintf(stderr, "%s:%d: CHECK failed: %s: ", __FILE__, __LINE__, #cond); \
    fprintf(stderr, __VA_ARGS__); fputc('\n', stderr); } } while (0)
#define CHECK_EQ_INT(a, b) do { long long fl_a_ = (long long)(a), fl_b_ = (long long)(b); \
    CHECK_MSG(fl_a_ == fl_b_, "%lld != %lld", fl_a_, fl_b_); } while (0)
#define CHECK_NEAR(a, b, tol) do { double fl_a_ = (a), fl_b_ = (b); \
    CHECK_MSG(fabs(fl_a_ - fl_b_) <= (tol), "%.9g vs %.9g (tol %g)", fl_a_, fl_b_, (double)(tol)); } while (0)
/* The status, by name, so a failure reads "FL_E_EXR_READ != FL_E_EXR_SIZE" plus the message. */
#define CHECK_STATUS(got, want) do { fl_status fl_g_ = (got), fl_w_ = (want); \
    CHECK_MSG(fl_g_ == fl_w_, "%s != %s (%s)", fl_status_name(fl_g_), fl_status_name(fl_w_), fl_last_error()); \
    } while (0)
#define SKIP(...) do { fl_test_skips++; printf("SKIP: "); printf(__VA_ARGS__); putchar('\n'); } while (0)

/* A test case: a function that uses CHECK; RUN prints its name. */
#define RUN(fn) do { int fl_f_ = fl_test_failures; fn(); \
    printf("%s %s\n", fl_test_failures == fl_f_ ? "ok  " : "FAIL", #fn); } while (0)
#define FL_TEST_REPORT() (printf("%d checks, %d failed, %d skipped\n", fl_test_checks, fl_test_failures, \
    fl_test_skips), fl_test_failures ? 1 : 0)

/* Where the test packages live (make test-runtime sets FL_TEST_DATA). */
static inline const char *fl_test_data(void)
{
    const char *d = getenv("FL_TEST_DATA");
    return d && *d ? d : "build/test-data";
}

/* True when running in CI, where a missing real package is a failure, not a skip. */
static inline int fl_test_ci(void)
{
    const char *c = getenv("CI");
    return c && *c && strcmp(c, "0") != 0;
}

#ifdef FACELIB_H
/* A package of the test data by name; NULL (skipped, or failed in CI) when it is missing. */
static inline fl_package *fl_test_load_package(const char *name)
{
    char dir[1024];
    snprintf(dir, sizeof dir, "%s/%s", fl_test_data(), name);
    fl_package *pkg = NULL;
    fl_status st = fl_package_load(dir, &pkg);
    if (st) {
        if (fl_test_ci()) CHECK_STATUS(st, FL_OK);
        else SKIP("%s: %s", dir, fl_last_error());
        return NULL;
    }
    return pkg;
}

/* The default view magnified `zoom` times about model point c (as facelib-render --zoom
 * --focus), the key light from well below the camera (the cornea's highlight falls off the
 * pupil); px: where c lands, pixels, row 0 top. */
static inline void fl_test_close_up(const fl_face *face, int w, int h, const float c[3], float zoom, fl_view *view,
                                    double px[2])
{
    fl_face_view_default(face, w, h, 0.0f, view);
    float q[4];
    for (int r = 0; r < 4; r++) q[r] = view->mvp[r] * c[0] + view->mvp[4 + r] * c[1] + view->mvp[8 + r] * c[2] + view->mvp[12 + r];
    float cx = q[0] / q[3], cy = q[1] / q[3];
    float L[3] = {view->eye[0] - c[0], view->eye[1] - c[1] - 1.2f * fabsf(view->eye[2] - c[2]), view->eye[2] - c[2]};
    float ll = sqrtf(L[0] * L[0] + L[1] * L[1] + L[2] * L[2]);
    for (int k = 0; k < 3; k++) view->light[k] = L[k] / ll;
    for (int col = 0; col < 4; col++) {
        float *m = view->mvp + 4 * col;
        m[0] = zoom * (m[0] - cx * m[3]), m[1] = zoom * (m[1] - cy * m[3]);
    }
    px[0] = 0.5 * w, px[1] = 0.5 * h;
}

/* Pixels of a w×h RGBA picture darker than `level` (each channel) within `radius` px of (x, y):
 * a pupil. */
static inline int fl_test_dark_pixels(const uint8_t *rgba, int w, int h, double x, double y, double radius, int level)
{
    int n = 0;
    for (int j = 0; j < h; j++)
        for (int i = 0; i < w; i++) {
            const uint8_t *q = rgba + 4 * ((size_t)j * w + i);
            n += hypot(i + 0.5 - x, j + 0.5 - y) < radius && q[0] < level && q[1] < level && q[2] < level;
        }
    return n;
}
#endif

#endif
