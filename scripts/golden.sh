#!/usr/bin/env bash
# Golden outputs: shows that a change leaves the simulator's bytes and every
# report unchanged.
#
#   scripts/golden.sh record DIR [BIN]  write every case's output into DIR
#                                       (BIN: a rodcal binary; default: build this tree's)
#   scripts/golden.sh compare A B       exit 0 if the two directories are byte-identical,
#                                       else list the cases that differ and exit 1
#   scripts/golden.sh against [REV]     build REV (default HEAD~1, the parent commit) in a
#                                       temporary worktree, record both it and this working
#                                       tree, and compare: one command for "byte-identical
#                                       before and after"
#
# A case is one `rodcal` call: its standard output, standard error and exit
# code, each in a file. The cases: `rodcal simulate` with several seeds, motions,
# sensor counts, formats and settings (with --truth; four send a quantity in
# other units, as tests/faults.rs does, for the units_suspect warnings), `rodcal solve` of each of
# those recordings in every report format and with two reference sensors, the
# same recordings edited the way tests/cli.rs edits them (a dead sensor, a
# missing sensor, saturated readings), inputs that cannot be read,
# `rodcal paper`, and the field map's commands on small simulated surveys.
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)

build() {
  (cd "$root" && cargo build --quiet --bin rodcal)
  echo "${CARGO_TARGET_DIR:-$root/target}/debug/rodcal"
}

# run NAME ARGS...: one case, its outputs in $out/NAME.{out,err,rc}.
run() {
  local name=$1
  shift
  local rc=0
  (cd "$work" && "$bin" "$@" >"$out/$name.out" 2>"$out/$name.err") || rc=$?
  echo "$rc" >"$out/$name.rc"
}

# edit IN OUT AWK: IN through the AWK rules, then printed; `data` is true on a
# data line (11 comma-separated fields, t_ms first).
edit() {
  awk -F, -v OFS=, "{ data = (NF == 11 && \$1 ~ /^[0-9]/) } $3 { print }" "$1" >"$2"
}

record() {
  out=$1
  bin=${2:-$(build)}
  # A build that failed (or a wrong path) would record every case as a
  # failure to run, and a comparison would list them all as changed.
  if [ ! -x "$bin" ]; then
    echo "golden: no rodcal binary at '$bin' (did the build fail?)" >&2
    exit 1
  fi
  mkdir -p "$out"
  out=$(cd "$out" && pwd)
  work=$(mktemp -d)
  trap 'rm -rf "$work"' RETURN

  # name | simulate arguments
  local sims=(
    "default|--seed 3"
    "wide|--seed 7 --format wide"
    "motioncal|--seed 11 --format motioncal_raw --sensors 1"
    "iron_sweep|--seed 5 --iron --motion sweep"
    "yaw_turned|--seed 9 --motion yaw_only --turned 2"
    "three|--seed 13 --sensors 3 --poses 8"
    "noisy|--seed 17 --set mag_noise_ut=0.4 --set acc_noise=0.05 --set misalignment_deg=6"
    "short|--seed 19 --poses 3"
    "mag_mg|--seed 21 --poses 14 --set mag_units=\"mG\""
    "acc_g|--seed 23 --poses 14 --set acc_units=\"g\""
    "gyro_rad|--seed 25 --poses 14 --set gyro_units_per_dps=0.017453292519943295"
    "gyro_raw|--seed 27 --poses 14 --set gyro_units_per_dps=131"
  )
  local entry name args
  for entry in "${sims[@]}"; do
    name=${entry%%|*}
    args=${entry#*|}
    # shellcheck disable=SC2086
    run "sim_$name" simulate $args --truth "truth_$name.json"
    cp "$out/sim_$name.out" "$work/$name.rec"
    if [ -f "$work/truth_$name.json" ]; then cp "$work/truth_$name.json" "$out/sim_$name.truth.json"; fi
  done

  # Recordings edited as tests/cli.rs edits them (fields: t_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz).
  edit "$work/default.rec" "$work/dead.rec" 'data && $2 == 2 { for (i = 3; i <= 11; i++) $i = "0.000" }'
  edit "$work/default.rec" "$work/missing.rec" 'data && $2 == 4 { next }'
  edit "$work/default.rec" "$work/magsat.rec" 'data && $2 == 1 && NR % 3 == 0 { $9 = "4912.0" }'
  edit "$work/default.rec" "$work/accsat.rec" 'data && $2 == 3 { $5 = "156.9" }'
  edit "$work/default.rec" "$work/garbled.rec" 'data && NR % 50 == 0 { $6 = "x" } data && NR % 77 == 0 { NF = 7 }'
  : >"$work/empty.rec"
  printf '# rodcal recording\n\n# nothing else\n' >"$work/comments.rec"
  printf 't_ms,sensor,ax,ay,az,gx,gy,gz,mx,my,mz\n' >"$work/header.rec"
  head -c 4096 /dev/zero | tr '\0' 'z' >"$work/binary.rec"

  local rec fmt
  for rec in default wide motioncal iron_sweep yaw_turned three noisy short mag_mg acc_g gyro_rad gyro_raw dead missing magsat accsat garbled; do
    for fmt in text json csv c motioncal; do
      run "solve_${rec}_$fmt" solve "$rec.rec" --format "$fmt"
    done
  done
  run solve_default_ref1 solve default.rec --reference 1 --format json
  run solve_three_ref2 solve three.rec --reference 2
  for rec in empty comments header binary; do
    run "solve_$rec" solve "$rec.rec"
  done
  run solve_stdin solve - <"$work/wide.rec"
  run paper paper
  run paper_json paper --json

  # The field map (docs/map.md): a small simulated building, its map
  # (the document and the summary without its time line), predictions,
  # a grid and comparisons; a line survey off the demo's size; a GIS frame.
  local b="--seed 11 --width 5 --depth 4 --heights 0.2,0.6,1.0,1.4"
  # shellcheck disable=SC2086
  run map_sim simulate building $b
  cp "$out/map_sim.out" "$work/survey.csv"
  # shellcheck disable=SC2086
  run map_truth simulate building $b --points 40
  cp "$out/map_truth.out" "$work/truth.csv"
  # shellcheck disable=SC2086
  run map_again simulate building $b --survey-seed 2 --offset 0.25,0.25
  cp "$out/map_again.out" "$work/again.csv"
  # shellcheck disable=SC2086
  run map_moved simulate building $b --survey-seed 3 --offset 0.25,0.25 --move-dipole 1,0
  cp "$out/map_moved.out" "$work/moved.csv"
  awk -F, 'NR == 1 || $3 == 2' "$work/survey.csv" >"$work/line.csv"
  awk -F, -v OFS=, 'NR == 1 { print; next } { $2 += 1000; $3 += 5000; print }' "$work/survey.csv" >"$work/gis.csv"
  local m
  for m in survey line gis; do
    run "map_fit_$m" map fit "$m.csv" --out "$m.json" --basis 120 --search-basis 80
    sed -i '/^time: /d' "$out/map_fit_$m.out"
    cp "$work/$m.json" "$out/map_fit_$m.json" 2>/dev/null || true
  done
  run map_predict map predict survey.json truth.csv
  run map_predict_line map predict line.json truth.csv
  run map_grid map grid survey.json --step 0.5 --z 1.0
  run map_compare_again map compare survey.json again.csv
  run map_compare_moved map compare survey.json moved.csv --json
  echo "golden: recorded $(find "$out" -name '*.rc' | wc -l) cases into $out"
}

compare() {
  if diff -rq "$1" "$2" >/dev/null; then
    echo "golden: $1 and $2 are byte-identical ($(find "$1" -type f | wc -l) files)"
    return 0
  fi
  echo "golden: DIFFERENT:" >&2
  diff -rq "$1" "$2" >&2 || true
  return 1
}

against() {
  local rev=${1:-HEAD~1}
  # Global, and removed on EXIT: a RETURN trap here would be replaced by
  # the one record() sets, and the worktree would be left behind.
  tmp=$(mktemp -d)
  trap 'git -C "$root" worktree remove --force "$tmp/tree" >/dev/null 2>&1 || true; rm -rf "$tmp"' EXIT
  git -C "$root" worktree add --detach "$tmp/tree" "$rev" >/dev/null 2>&1
  # The same target directory: dependencies are built once; each tree's crate has its own artifacts.
  (cd "$tmp/tree" && CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}" cargo build --quiet --bin rodcal)
  cp "${CARGO_TARGET_DIR:-$root/target}/debug/rodcal" "$tmp/rodcal-before"
  # The two trees' crates share their artifacts and fingerprints (the same
  # metadata hash, dep-info paths relative to the package): REV's build is
  # newer than every source of this tree, so without this cargo found this
  # tree's build fresh and the "after" binary was REV's, every case
  # byte-identical whatever the change.
  (cd "$root" && CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}" cargo clean --quiet -p rodcal)
  record "$tmp/before" "$tmp/rodcal-before" >/dev/null
  record "$tmp/after" >/dev/null
  echo "golden: $(git -C "$root" rev-parse --short "$rev") against the working tree"
  compare "$tmp/before" "$tmp/after"
}

case ${1:-} in
  record) shift; record "$@" ;;
  compare) shift; compare "$@" ;;
  against) shift; against "$@" ;;
  *) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2 ;;
esac
