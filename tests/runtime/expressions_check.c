/* expressions_check.c: loads PACKAGE, then prints the status fl_expressions_parse gives each
 * expressions JSON file named after it ("FILE STATUS MESSAGE"); schema_diff.py compares these
 * verdicts with schemas/expressions.schema.json's. */
#include "fl_internal.h"

#include <cjson/cJSON.h>
#include <stdio.h>
#include <stdlib.h>

static void drop_expressions(fl_package *p)
{
    for (int i = 0; i < p->expression_count; i++) {
        free(p->expressions[i].name);
        free(p->expressions[i].weights);
    }
    free(p->expressions);
    p->expressions = NULL;
    p->expression_count = 0;
}

int main(int argc, char **argv)
{
    fl_package *p = NULL;
    if (argc < 2 || fl_package_load(argv[1], &p) != FL_OK) {
        fprintf(stderr, "usage: expressions_check PACKAGE FILE... (%s)\n", fl_last_error());
        return 2;
    }
    for (int i = 2; i < argc; i++) {
        drop_expressions(p);
        uint8_t *text = NULL;
        size_t len = 0;
        fl_status st = fl_read_file(argv[i], FL_MAX_JSON_BYTES, &text, &len);
        cJSON *root = st == FL_OK ? cJSON_ParseWithLength((const char *)text, len) : NULL;
        if (st == FL_OK && root == NULL)
            st = fl_fail(FL_E_JSON_SYNTAX, "%s: not valid JSON", argv[i]);
        else if (st == FL_OK && fl_json_duplicate_key(root))
            st = fl_fail(FL_E_JSON_SYNTAX, "%s: duplicate key", argv[i]);
        if (st == FL_OK)
            st = fl_expressions_parse(root, argv[i], p);
        printf("%s %s %s\n", argv[i], fl_status_name(st), st == FL_OK ? "" : fl_last_error());
        cJSON_Delete(root);
        free(text);
    }
    fl_package_free(p);
    return 0;
}
