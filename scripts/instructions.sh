#!/usr/bin/env bash
# Instructions executed by the engine's hot paths at each given revision,
# counted by valgrind's callgrind: the same count for the same binary and
# input however loaded the machine is, so it shows whether a change made the
# code slower where a wall-clock bench on a shared machine cannot.
#
#   scripts/instructions.sh REV [REV...]
#
# For each REV: a detached checkout in a temporary directory, bench/count.rs
# (from this working tree) copied in as examples/rodcal_count.rs, built with
# `cargo build --release --example rodcal_count` (one target directory shared
# by all revisions, so only the crate itself is rebuilt), then run twice under
# callgrind, counting feed_stream (the stream of 100 poses: parse, poses,
# thinning, sums), report_once (the first full report) and report_again (the
# same report again, bench row 2's case), one run each. Prints one line per
# revision: REV, feed instructions, bytes, instructions per byte, the two
# reports' instructions. Needs git, cargo and valgrind.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
[ $# -ge 1 ] || { echo "usage: scripts/instructions.sh REV [REV...]" >&2; exit 2; }
command -v valgrind >/dev/null || { echo "instructions.sh: valgrind is not installed" >&2; exit 1; }
WORK=$(mktemp -d)
TARGET=${INSTRUCTIONS_TARGET_DIR:-$WORK/target}
cleanup() {
  for d in "$WORK"/tree-*; do [ -d "$d" ] && git -C "$ROOT" worktree remove --force "$d" >/dev/null 2>&1 || true; done
  rm -rf "$WORK"
}
trap cleanup EXIT

count() { # binary, function -> instructions (callgrind's totals line)
  local out="$WORK/cg.out"
  valgrind --tool=callgrind --toggle-collect="rodcal_count::$2" --callgrind-out-file="$out" "$1" >/dev/null 2>&1 \
    || { echo "instructions.sh: callgrind failed on $1" >&2; exit 1; }
  awk '/^totals:/ { print $2 }' "$out"
}

printf '%-12s %14s %10s %8s %14s %14s\n' rev feed_instr bytes per_byte first_report again_report
i=0
for rev in "$@"; do
  i=$((i + 1))
  sha=$(git -C "$ROOT" rev-parse --short "$rev^{commit}")
  tree="$WORK/tree-$i"
  git -C "$ROOT" worktree add --detach --quiet "$tree" "$sha"
  cp "$ROOT/bench/count.rs" "$tree/examples/rodcal_count.rs"
  (cd "$tree" && CARGO_TARGET_DIR="$TARGET" cargo build --quiet --release --example rodcal_count) \
    || { echo "instructions.sh: building $sha failed" >&2; exit 1; }
  bin="$WORK/count-$i"
  cp "$TARGET/release/examples/rodcal_count" "$bin"
  bytes=$("$bin" | awk '{ print $1 }')
  feed=$(count "$bin" feed_stream)
  report=$(count "$bin" report_once)
  again=$(count "$bin" report_again)
  per=$(awk -v a="$feed" -v b="$bytes" 'BEGIN { printf "%.2f", a / b }')
  printf '%-12s %14s %10s %8s %14s %14s\n' "$sha" "$feed" "$bytes" "$per" "$report" "$again"
done
