#!/usr/bin/env bash
# The short fuzz run for `make test`: both cargo-fuzz targets (fuzz/), each
# for FUZZ_SECONDS (default 30) from a seed corpus of simulated streams.
# Installs cargo-fuzz if it is missing. Prints what it ran and how many
# inputs each target tried; exits non-zero on a crash, a hang (an input that
# takes longer than 10 s), or when anything cannot be run. Skips nothing.
#
# The machine has a stable toolchain only: cargo-fuzz passes nightly -Z flags
# (-Zsanitizer=address), which RUSTC_BOOTSTRAP=1 lets stable rustc accept.
# The long run is documented in docs/reliability.md.
set -euo pipefail
cd "$(dirname "$0")/.."

seconds="${FUZZ_SECONDS:-30}"
export RUSTC_BOOTSTRAP=1
export PATH="${CARGO_HOME:-$HOME/.cargo}/bin:$PATH"

if ! cargo fuzz --version >/dev/null 2>&1; then
  echo "fuzz-short: installing cargo-fuzz"
  cargo install cargo-fuzz --locked || cargo install cargo-fuzz
fi
echo "fuzz-short: $(cargo fuzz --version), $(rustc --version) with RUSTC_BOOTSTRAP=1"

# Seeds: small simulated streams (long and wide form, MotionCal) and a pose table.
mkdir -p fuzz/corpus/parser fuzz/corpus/solve
cargo build --quiet --bin rodcal
rodcal=target/debug/rodcal
small=(--poses 2 --set hold_s=1.2 --set move_s=0.5 --set rate_hz=25)
"$rodcal" simulate "${small[@]}" > fuzz/corpus/solve/seed-long.csv
"$rodcal" simulate "${small[@]}" --format wide > fuzz/corpus/solve/seed-wide.csv
"$rodcal" simulate "${small[@]}" --sensors 1 --format motioncal_raw --set rate_hz=100 > fuzz/corpus/solve/seed-motioncal.txt
{
  echo "pose,sensor,mx,my,mz,ax,ay,az"
  for p in 1 2 3 4 5 6 7; do
    for k in 0 1 2; do
      echo "$p,$k,$((20 + p * 3 - k)).5,$((p * 7 % 11 - 5)).25,-44.$p,$((p % 3 - 1)).1,$((k - 1)).02,9.$((p + k))"
    done
  done
} > fuzz/corpus/solve/seed-table.csv
# The parser's input starts with 9 bytes that choose the splits and the line limit.
for f in fuzz/corpus/solve/seed-*; do
  { printf 'splitseed'; head -c 4000 "$f"; } > "fuzz/corpus/parser/$(basename "$f")"
done

status=0
passed=0
failed=0
for target in parser solve; do
  log="fuzz/artifacts/fuzz-short-$target.log"
  mkdir -p fuzz/artifacts
  echo "fuzz-short: cargo fuzz run $target fuzz/corpus/$target -- -max_total_time=$seconds -timeout=10"
  if cargo fuzz run "$target" "fuzz/corpus/$target" -- -max_total_time="$seconds" -timeout=10 -print_final_stats=1 >"$log" 2>&1; then
    runs=$(grep -Eo 'Done [0-9]+ runs in [0-9]+ second' "$log" | tail -1 || true)
    if [ -z "$runs" ]; then
      echo "fuzz-short: $target: no 'Done' line: the fuzzer did not run (see $log)" >&2
      tail -20 "$log" >&2
      status=1
      failed=$((failed + 1))
    else
      echo "fuzz-short: $target: ${runs}s, no crash"
      passed=$((passed + 1))
    fi
  else
    echo "fuzz-short: $target: FAILED (a crash, a hang or a build error); the end of $log:" >&2
    tail -40 "$log" >&2
    status=1
    failed=$((failed + 1))
  fi
done
# The plain closing line CI's runner reads (one target, one "test").
echo "fuzz-short: $passed passed, $failed failed"
exit "$status"
