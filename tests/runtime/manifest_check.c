/* manifest_check.c: prints the status fl_manifest_check gives each JSON file named on the
 * command line, one "FILE STATUS" line each; tests/runtime/schema_diff.py compares these
 * verdicts with the JSON Schema's (python jsonschema) over many mutated manifests. */
#include "fl_internal.h"

#include <stdio.h>
#include <stdlib.h>

int main(int argc, char **argv)
{
    for (int i = 1; i < argc; i++) {
        uint8_t *text = NULL;
        size_t len = 0;
        fl_status st = fl_read_file(argv[i], FL_MAX_JSON_BYTES, &text, &len);
        if (st == FL_OK)
            st = fl_manifest_check((const char *)text, len, argv[i]);
        printf("%s %s %s\n", argv[i], fl_status_name(st), st == FL_OK ? "" : fl_last_error());
        free(text);
    }
    return 0;
}
