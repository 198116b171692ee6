#!/bin/bash
# Run the C test binaries, JOBS at a time (each test's output is printed whole when it ends,
# so two tests never interleave), then list the failures; exit 1 if any failed.
#   tests/runtime/run_tests.sh JOBS LOGDIR TEST...
# The environment (FL_TEST_DATA, RT_GL_SAN_ENV for the asan-gl builds, ...) comes from make.
set -u
jobs=$1 logs=$2
shift 2
mkdir -p "$logs"
rm -f "$logs"/*.log "$logs"/*.rc
run_one() {
    local t=$1 name env=
    name=$(echo "$t" | tr / _)
    case $t in */asan-gl/*) env=$RT_GL_SAN_ENV;; esac
    env $env "$t" > "$LOGS/$name.log" 2>&1
    echo $? > "$LOGS/$name.rc"
    { echo "== $t"; cat "$LOGS/$name.log"; [ "$(cat "$LOGS/$name.rc")" = 0 ] || echo "FAILED: $t"; } | cat
}
export -f run_one
export LOGS=$logs
printf '%s\n' "$@" | xargs -P "$jobs" -I{} bash -c 'run_one {}'
fail=0
for t in "$@"; do
    name=$(echo "$t" | tr / _)
    if [ "$(cat "$logs/$name.rc" 2>/dev/null)" != 0 ]; then echo "FAILED: $t (log: $logs/$name.log)"; fail=1; fi
done
[ $fail = 0 ] && echo "all $# C test binaries passed"
exit $fail
