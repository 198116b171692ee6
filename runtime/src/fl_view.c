/* fl_view.c: cameras and the key light for programs and tests: an orbit around lod 0's
 * bounds in the package's own frame (forward/up from the manifest). */
#include "fl_internal.h"

#include <math.h>
#include <string.h>

void fl_axis_vector(const char *s, float v[3])
{
    v[0] = v[1] = v[2] = 0.0f;
    if (!s || strlen(s) != 2) { v[2] = 1.0f; return; }
    int i = s[1] == 'X' ? 0 : s[1] == 'Y' ? 1 : 2;
    v[i] = s[0] == '-' ? -1.0f : 1.0f;
}

static void cross(const float a[3], const float b[3], float o[3])
{
    o[0] = a[1] * b[2] - a[2] * b[1], o[1] = a[2] * b[0] - a[0] * b[2], o[2] = a[0] * b[1] - a[1] * b[0];
}

static void normalize(float v[3])
{
    float l = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (l > 0) v[0] /= l, v[1] /= l, v[2] /= l;
}

void fl_view_orbit(const fl_package *pkg, int w, int h, float yaw_degrees, float pitch_degrees, float distance,
                   const float *light, fl_view *out)
{
    memset(out, 0, sizeof *out);
    const float *b = pkg->lods[0].bounds;
    float c[3] = {0.5f * (b[0] + b[3]), 0.5f * (b[1] + b[4]), 0.5f * (b[2] + b[5])};
    float ext[3] = {b[3] - b[0], b[4] - b[1], b[5] - b[2]};
    float radius = 0.5f * sqrtf(ext[0] * ext[0] + ext[1] * ext[1] + ext[2] * ext[2]);
    float fwd[3], up[3], right[3];
    fl_axis_vector(pkg->forward, fwd);
    fl_axis_vector(pkg->up, up);
    cross(fwd, up, right);   /* the face's own left, seen from the front: camera's right is −this */
    float yaw = yaw_degrees * 3.14159265f / 180.0f, pitch = pitch_degrees * 3.14159265f / 180.0f;
    float dir[3];
    for (int i = 0; i < 3; i++)
        dir[i] = (fwd[i] * cosf(yaw) - right[i] * sinf(yaw)) * cosf(pitch) + up[i] * sinf(pitch);
    float fov = 30.0f * 3.14159265f / 180.0f, aspect = (float)w / (float)(h > 0 ? h : 1);
    float dist = radius / sinf(0.5f * fov) * 0.85f * (distance > 0.0f ? distance : 1.0f);
    float eye[3];
    for (int i = 0; i < 3; i++) eye[i] = c[i] + dir[i] * dist;
    /* look-at (z toward the eye); near the poles the face's forward stands in for up */
    float z[3] = {dir[0], dir[1], dir[2]}, x[3], y[3], vup[3] = {up[0], up[1], up[2]};
    if (fabsf(sinf(pitch)) > 0.99f) memcpy(vup, fwd, sizeof vup);
    cross(vup, z, x);
    normalize(x);
    cross(z, x, y);
    float view[16] = {x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
                      -(x[0] * eye[0] + x[1] * eye[1] + x[2] * eye[2]),
                      -(y[0] * eye[0] + y[1] * eye[1] + y[2] * eye[2]),
                      -(z[0] * eye[0] + z[1] * eye[1] + z[2] * eye[2]), 1};
    float near = dist - 2.0f * radius, far = dist + 2.0f * radius;
    if (near < dist * 0.01f) near = dist * 0.01f;
    float t = 1.0f / tanf(0.5f * fov);
    float proj[16] = {t / aspect, 0, 0, 0, 0, t, 0, 0, 0, 0, (far + near) / (near - far), -1,
                      0, 0, 2 * far * near / (near - far), 0};
    for (int col = 0; col < 4; col++)
        for (int row = 0; row < 4; row++) {
            float s = 0;
            for (int k = 0; k < 4; k++) s += proj[k * 4 + row] * view[col * 4 + k];
            out->mvp[col * 4 + row] = s;
        }
    memcpy(out->eye, eye, sizeof eye);
    /* key light: given in the camera's frame (x right, y up, z toward the camera), or above
     * and to the camera's left */
    float l[3] = {-0.5f, 0.6f, 1.0f};
    if (light) memcpy(l, light, sizeof l);
    for (int i = 0; i < 3; i++) out->light[i] = l[0] * x[i] + l[1] * y[i] + l[2] * z[i];
    normalize(out->light);
}
