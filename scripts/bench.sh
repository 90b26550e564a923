#!/usr/bin/env bash
# `make bench`: every measurement of issue 5 in one run, on this machine.
#
#   scripts/bench.sh             (make bench runs `make setup` first)
#   BENCH_WASM_O3=1 scripts/bench.sh   also builds and times the solve kernel
#                                      at opt-level 3 (an experiment; +2 min)
#
# It builds the release CLI, the release wasm and dist/ (`make dist`) and the
# wasm solve kernel (bench/wasm-solve), installs NumPy/SciPy/pandas into
# bench/.venv if they are missing, runs the measurements (bench/README.md),
# prints the table and writes bench/results.json and bench/RESULTS.md.
# Scratch files (vectors, the 100 MB recording, build output) go to
# bench/work/. A missed target is reported, not an error: the exit code is
# non-zero only when something could not be measured.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="${CARGO_HOME:-$HOME/.cargo}/bin:$PATH"

WORK=bench/work
VENV=bench/.venv
PY="$VENV/bin/python"
mkdir -p "$WORK"
cp /proc/loadavg "$WORK/loadavg_start.txt" 2>/dev/null || true
start=$SECONDS
step() { echo "bench: [$((SECONDS - start)) s] $*" >&2; }
die() {
  echo "bench: error: $*" >&2
  exit 1
}

# --- Python peers, in a virtual environment of their own ------------------------
if ! "$PY" -c 'import numpy, scipy, pandas' 2>/dev/null; then
  step "installing numpy scipy pandas into $VENV (pip)"
  python3 -m venv "$VENV" || die "python3 -m venv failed (Debian: apt-get install python3-venv)"
  "$VENV/bin/pip" install --quiet --disable-pip-version-check numpy scipy pandas || die "pip install numpy scipy pandas failed"
fi

# --- builds ---------------------------------------------------------------------
step "building the release CLI and the native bench (cargo build --release)"
cargo build --quiet --release --bin rodcal --example bench || die "cargo build --release failed"
step "building the release wasm and dist/ (make dist)"
make --no-print-directory dist >&2 || die "make dist failed"

# The solve kernel as wasm: its own small crate, whose manifest is written
# here (so nothing of it is in the main build), built like the shipped wasm:
# the same profile settings ([profile.wasm-release]: the core at opt-level 2,
# the other crates at "z", LTO) and the same wasm-opt flags.
bindgen_version="$(awk '
  /^\[\[package\]\]/ { name = "" }
  /^name = "wasm-bindgen"$/ { name = "wasm-bindgen" }
  name == "wasm-bindgen" && /^version = / { gsub(/"/, "", $3); print $3; exit }
' Cargo.lock)"
[ -n "$bindgen_version" ] || die "Cargo.lock pins no wasm-bindgen"
wasm_opt_flags=(-Oz --converge --enable-bulk-memory --enable-bulk-memory-opt --enable-multivalue --enable-mutable-globals
  --enable-nontrapping-float-to-int --enable-reference-types --enable-sign-ext)
KDIR="$WORK/wasm-solve"
mkdir -p "$KDIR"
cat >"$KDIR/Cargo.toml" <<EOF
# Written by scripts/bench.sh; the source is bench/wasm-solve/lib.rs.
[package]
name = "rodcal-bench-wasm"
version = "0.0.0"
edition = "2021"
publish = false

[workspace]

[lib]
path = "../../wasm-solve/lib.rs"
crate-type = ["cdylib"]

[dependencies]
rodcal = { path = "../../.." }
nalgebra = { version = "0.35", default-features = false, features = ["std"] }
wasm-bindgen = "=$bindgen_version"

# As the shipped wasm ([profile.wasm-release] of Cargo.toml): there the core
# is at opt-level 2 and every other crate (rodcal-wasm, the dependencies) at
# "z"; here the kernel and the core are at 2.
# The build's rustflags (wasm-pack.toml) are the shipped module's too.
[profile.release]
opt-level = 2
lto = true
codegen-units = 1
panic = "abort"

[profile.release.package."*"]
opt-level = "z"

[profile.release.package.rodcal]
opt-level = 2

[profile.o3]
inherits = "release"
opt-level = 3
EOF
cp Cargo.lock "$KDIR/Cargo.lock"
# The shipped module's rustflags too (wasm-pack.toml [profile.release] rustflags, the core's inlining thresholds).
kernel_rustflags="$(node --input-type=module -e "import {parse} from 'smol-toml'; import fs from 'node:fs'; process.stdout.write((parse(fs.readFileSync('wasm-pack.toml', 'utf8')).profile.release.rustflags ?? []).join('\x1f'))")" ||
  die "cannot read the rustflags of wasm-pack.toml"
build_kernel() { # profile, out dir
  (cd "$KDIR" && CARGO_ENCODED_RUSTFLAGS="$kernel_rustflags" cargo build --quiet --profile "$1" --target wasm32-unknown-unknown --target-dir ../wasm-target) || die "building the wasm solve kernel ($1) failed"
  rm -rf "$2"
  wasm-bindgen --target web --out-dir "$2" --out-name solve "$WORK/wasm-target/wasm32-unknown-unknown/$1/rodcal_bench_wasm.wasm" || die "wasm-bindgen (solve kernel) failed"
  node_modules/.bin/wasm-opt "${wasm_opt_flags[@]}" "$2/solve_bg.wasm" -o "$2/solve_bg.wasm" || die "wasm-opt (solve kernel) failed"
}
step "building the wasm solve kernel (bench/wasm-solve)"
build_kernel release "$KDIR/pkg"
if [ "${BENCH_WASM_O3:-}" = 1 ]; then
  step "building the wasm solve kernel at opt-level 3 (BENCH_WASM_O3=1)"
  build_kernel o3 "$WORK/o3/pkg"
fi

# A build of the shipped wasm with its name section kept, for the size breakdown.
step "wasm size breakdown"
rm -rf "$WORK/size" && mkdir -p "$WORK/size"
wasm-bindgen --target web --out-dir "$WORK/size" --out-name rodcal target/wasm32-unknown-unknown/wasm-release/rodcal_wasm.wasm || die "wasm-bindgen (named build) failed"
node_modules/.bin/wasm-opt "${wasm_opt_flags[@]}" -g "$WORK/size/rodcal_bg.wasm" -o "$WORK/size/named.wasm" || die "wasm-opt (named build) failed"
node bench/wasm-size.mjs dist/pkg/rodcal_bg.wasm "$WORK/size/named.wasm" "$WORK/size.json" || die "wasm size breakdown failed"

# --- measurements ---------------------------------------------------------------
BENCH=target/release/examples/bench
# NumPy is timed without the OpenBLAS overrides some machines set (they slow
# a current NumPy); only in these commands, never in tests or CI.
np() { env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE "$PY" "$@"; }

step "1. accuracy: Monte Carlo against the Cramér–Rao bound (ours, eq. 7 + polar, the engine)"
"$BENCH" accuracy "$WORK" >"$WORK/accuracy.json" || die "accuracy failed"
step "1. accuracy: SciPy Rotation.align_vectors on the same vectors"
np bench/peers.py accuracy "$WORK" "$WORK/accuracy.json" >"$WORK/accuracy_scipy.json" || die "SciPy accuracy failed"

# Two alternating rounds of ours and the peer: the other jobs on the machine
# come and go, and each side is then taken from its quieter round.
for round in 1 2; do
  step "2. solve speed, round $round: native, then SciPy align_vectors + NumPy eq. 7"
  "$BENCH" solve "$WORK" >"$WORK/solve_r$round.json" || die "solve speed failed"
  np bench/peers.py solve "$WORK" "$WORK/solve_r$round.json" >"$WORK/solve_scipy_r$round.json" || die "SciPy solve speed failed"
done
cp "$WORK/solve_r1.json" "$WORK/solve.json"

step "3. stream: native Engine::feed"
"$BENCH" stream >"$WORK/stream.json" || die "native stream failed"

step "5. batch: a 100 MB recording (rodcal simulate), rodcal solve and pandas.read_csv"
REC="$WORK/recording-100mb.csv"
# 380 poses of the default rod: 101.8 MB of protocol v1 long form.
target/release/rodcal simulate --seed 9 --poses 380 >"$REC" || die "rodcal simulate failed"
"$PY" bench/batch.py target/release/rodcal "$REC" "$PY" >"$WORK/batch.json" || die "rodcal solve / pandas.read_csv (batch) failed"

step "6. all day, natively: the engine's live heap over the moving 8 h stream (counting allocator)"
rm -f "$WORK/memory_still.json"
"$BENCH" profile-memory moving >"$WORK/memory_moving.json" || die "native memory profile failed"

# Profiles for the findings (perf record; skipped where perf cannot sample).
rm -f "$WORK"/profile-*.txt
if command -v perf >/dev/null 2>&1 && perf record -q -o "$WORK/perf.probe" true >/dev/null 2>&1; then
  step "profiles (perf record): rodcal solve on the 100 MB recording, report() of 100 poses"
  prof() { # name, command...
    local name="$1"
    shift
    perf record -q -F 2000 -o "$WORK/perf-$name.data" "$@" >/dev/null 2>&1 &&
      perf report -i "$WORK/perf-$name.data" --no-children --sort symbol --percent-limit 1 2>/dev/null |
      grep -v '^#' | grep -v '^$' | head -15 >"$WORK/profile-$name.txt" || rm -f "$WORK/profile-$name.txt"
    rm -f "$WORK/perf-$name.data"
  }
  prof batch target/release/rodcal solve "$REC" --json
  prof report "$BENCH" profile-report 2
fi
rm -f "$WORK/perf.probe"

step "2-4, 6: headless Chromium (cold loads, wasm solve, report, stream, 8 h soak)"
node bench/browser.mjs "$WORK" "$WORK/browser.json" "$WORK/solve.json" || die "browser measurements failed"
if [ "${BENCH_WASM_O3:-}" = 1 ]; then
  step "the solve kernel and the engine at opt-level 3 (BENCH_WASM_O3=1)"
  mv "$KDIR/pkg" "$KDIR/pkg-s"
  cp -r "$WORK/o3/pkg" "$KDIR/pkg"
  BENCH_ONLY=solve,report,stream BENCH_MODULE=/__bench/wasm-solve/pkg/solve.js \
    node bench/browser.mjs "$WORK" "$WORK/browser_o3.json" "$WORK/solve.json" || die "opt-level 3 measurements failed"
  rm -rf "$KDIR/pkg" && mv "$KDIR/pkg-s" "$KDIR/pkg"
else
  rm -f "$WORK/browser_o3.json"
fi

page_cost() { # issue 15: the live page's main-thread cost while the fake port streams
  step "7. page cost: the live page in headless Chromium, the fake port at 1× and 20× the rod's rate, and hidden"
  node bench/page-cost.mjs "$WORK/page_cost.json" || die "page cost measurements failed"
}
page_cost

map_bench() { # issue 13: the field map's fits, accuracy, memory and the 1 GiB pipe (bench/map.sh)
  step "8. field map: fits of 10k/35k/100k samples natively, in wasm and in NumPy; accuracy; memory; 1 GiB pipe"
  bench/map.sh "$WORK" "$PY" || die "field map measurements failed"
}
map_bench

step "writing bench/results.json and bench/RESULTS.md"
"$PY" bench/report.py "$WORK" bench/results.json bench/RESULTS.md || die "report failed"
step "done in $((SECONDS - start)) s"
