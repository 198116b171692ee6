/* fl_error.c: status names and the per-thread last-error message. */
#include "fl_internal.h"

#include <stdarg.h>
#include <stdio.h>

static _Thread_local char fl_message[1024];

const char *fl_status_name(fl_status s)
{
    switch (s) {
#define FL_NAME(c) case c: return #c;
    FL_NAME(FL_OK)
    FL_NAME(FL_E_ARGUMENT) FL_NAME(FL_E_NOMEM) FL_NAME(FL_E_IO) FL_NAME(FL_E_FILE_TOO_LARGE)
    FL_NAME(FL_E_PATH_INVALID) FL_NAME(FL_E_PATH_ESCAPES)
    FL_NAME(FL_E_JSON_SYNTAX) FL_NAME(FL_E_MANIFEST_MISSING) FL_NAME(FL_E_MANIFEST_TYPE)
    FL_NAME(FL_E_MANIFEST_VALUE) FL_NAME(FL_E_MANIFEST_UNKNOWN) FL_NAME(FL_E_EXPRESSIONS)
    FL_NAME(FL_E_GLB_HEADER) FL_NAME(FL_E_GLB_CHUNK) FL_NAME(FL_E_GLB_JSON) FL_NAME(FL_E_GLB_UNSUPPORTED)
    FL_NAME(FL_E_GLB_RANGE) FL_NAME(FL_E_GLB_COMPONENT) FL_NAME(FL_E_GLB_INDEX) FL_NAME(FL_E_GLB_TOO_LARGE)
    FL_NAME(FL_E_LOD_MISMATCH) FL_NAME(FL_E_GLB_VALUE)
    FL_NAME(FL_E_EXR_READ) FL_NAME(FL_E_EXR_TOO_LARGE) FL_NAME(FL_E_EXR_SIZE) FL_NAME(FL_E_EXR_CHANNELS)
    FL_NAME(FL_E_EXR_PIXEL_TYPE) FL_NAME(FL_E_EXR_LAYOUT) FL_NAME(FL_E_MAP_VALUE) FL_NAME(FL_E_MAPS_TOO_LARGE)
    FL_NAME(FL_E_IMAGE_READ) FL_NAME(FL_E_IMAGE_TOO_LARGE)
    FL_NAME(FL_E_GL) FL_NAME(FL_E_CONTEXT) FL_NAME(FL_E_UNSUPPORTED) FL_NAME(FL_E_NAME) FL_NAME(FL_E_TRACK) FL_NAME(FL_E_PART)
    default: break;
#undef FL_NAME
    }
    return "FL_E_UNKNOWN";
}

const char *fl_last_error(void) { return fl_message; }

void fl_clear_error(void) { fl_message[0] = '\0'; }

fl_status fl_fail(fl_status code, const char *fmt, ...)
{
    char text[sizeof fl_message - 48];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    snprintf(fl_message, sizeof fl_message, "%s: %s", fl_status_name(code), text);
    return code;
}
