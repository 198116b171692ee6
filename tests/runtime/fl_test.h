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
#endif

#endif
