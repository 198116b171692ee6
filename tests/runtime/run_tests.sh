#!/bin/bash
# Run the C test binaries, JOBS at a time (each test's output is printed whole when it ends,
# so two tests never interleave), then list the failures; exit 1 if any failed.
#   tests/runtime/run_tests.sh JOBS LOGDIR TEST...
# The environment (FL_TEST_DATA, RT_GL_SAN_ENV for the asan-gl builds, ...) comes from make.
set -u
jobs=$1 logs=$2
shift 2
mkdir -p "$logs"
rm -f "$logs"/*.log
log() { echo "$logs/$(echo "$1" | tr / _).log"; }
run_one() {
    local t=$1 out env=
    out=$(log "$t")
    case $t in */asan-gl/*) env=$RT_GL_SAN_ENV;; esac
    { echo "== $t"; env $env "$t" 2>&1 || echo "FAILED: $t"; } > "$out"
    cat "$out"
}
export -f log run_one
export logs
printf '%s\n' "$@" | xargs -P "$jobs" -I{} bash -c 'run_one {}'
fail=0
for t in "$@"; do
    if ! [ -f "$(log "$t")" ] || grep -qx "FAILED: $t" "$(log "$t")"; then echo "FAILED: $t (log: $(log "$t"))"; fail=1; fi
done
[ $fail = 0 ] && echo "all $# C test binaries passed"
exit $fail
