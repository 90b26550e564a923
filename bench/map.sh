#!/usr/bin/env bash
# The field map's rows of `make bench` (issue 13), called by scripts/bench.sh
# after `make dist`: fit times at 10k/35k/100k samples with m = 1024, natively
# (examples/bench_map.rs) and in wasm (bench/map-wasm.mjs, the shipped module
# in Node's V8), full and with fixed hyperparameters, against the NumPy
# reference (bench/map_numpy.py, one thread); held-out |B| RMSE against the
# exact GP on a subsample; peak memory of a full fit of 100k samples; and the
# 1 GiB pipe through `rodcal map compare` (the #[ignore]d CLI test).
#
#   bench/map.sh WORK PYTHON     writes WORK/map.json
set -euo pipefail
WORK="$1"
PY="$2"
B=target/release/examples/bench_map
cargo build --quiet --release --example bench_map
"$B" data "$WORK" >/dev/null
one() { env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 "$@"; }
{
  echo '{"fits": ['
  first=1
  for n in 10000 35000 100000; do
    "$B" fit "$WORK" "$n" >"$WORK/map_fit_$n.json"
    native="$(cat "$WORK/map_fit_$n.json")"
    numpy="$(one "$PY" bench/map_numpy.py "$WORK" "$WORK/map_fit_$n.json")"
    wasm="$(node bench/map-wasm.mjs "$WORK" dist/pkg "$n")"
    [ $first = 1 ] || echo ','
    first=0
    echo "{\"n\": $n, \"native\": $native, \"numpy\": $numpy, \"wasm\": $wasm}"
  done
  echo '],'
  echo "\"accuracy\": $("$B" accuracy "$WORK"),"
  echo "\"memory\": $("$B" memory "$WORK" 100000),"
  t0=$SECONDS
  if cargo test --quiet --release --test cli_map -- --ignored a_1_gib_stream >"$WORK/map_pipe.log" 2>&1; then ok=true; else ok=false; fi
  echo "\"pipe_1gib\": {\"pass\": $ok, \"seconds\": $((SECONDS - t0))}"
  echo '}'
} >"$WORK/map.json.tmp"
mv "$WORK/map.json.tmp" "$WORK/map.json"
