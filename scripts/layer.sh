#!/usr/bin/env bash
# Runs one layer of `make test` and fails if the command fails or if it ran
# no test at all (an empty layer would otherwise pass silently).
#
#   scripts/layer.sh NAME COMMAND [ARGS...]
#
# Passed tests are counted from cargo's "test result: ok. N passed" lines,
# from node's test runner summary ("# pass N" in TAP, "ℹ pass N" in spec)
# and from a plain "NAME: N passed, N failed" line (the short fuzz run).
set -uo pipefail
name="$1"
shift
log="$(mktemp)"
trap 'rm -f "$log"' EXIT
start=$SECONDS
echo "== test layer $name: $*"
"$@" 2>&1 | tee "$log"
rc=${PIPESTATUS[0]}
passed="$(grep -aoE '(test result: [a-zA-Z]+\. [0-9]+ passed|^(# |ℹ )pass [0-9]+|^[a-z-]+: [0-9]+ passed, [0-9]+ failed)' "$log" | grep -oE '[0-9]+ passed|pass [0-9]+' | grep -oE '[0-9]+' | awk '{ s += $1 } END { print s + 0 }')"
took=$((SECONDS - start))
if [ "$rc" != 0 ]; then
  echo "== test layer $name: FAILED (exit $rc) after $took s" >&2
  exit "$rc"
fi
if [ "$passed" = 0 ]; then
  echo "== test layer $name: FAILED: it ran no test" >&2
  exit 1
fi
echo "== test layer $name: ok, $passed passed in $took s"
