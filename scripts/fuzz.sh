#!/usr/bin/env bash
# Runs the fuzz targets of fuzz/ (libFuzzer, coverage-guided) for MINUTES each and prints one
# table row per target (fuzz/README.md has the table and what each target asserts).
#
#   scripts/fuzz.sh [TARGET|all] [MINUTES] [JOBS]     (defaults: all, 10, 1; MINUTES may be a
#                                                      fraction, 0.1 is a 6-second smoke run)
#
# Builds with the stable toolchain: the sanitizer-coverage instrumentation cargo-fuzz asks for
# (-Cpasses=sancov-module and its -Cllvm-args) is stable; no address sanitizer (the code has no
# unsafe, and overflow checks and debug assertions are on). With cargo-fuzz installed,
# `RUSTC_BOOTSTRAP=1 cargo fuzz run TARGET` works on the same layout. New inputs go to
# fuzz/corpus-work/TARGET (not committed), seeds are read from fuzz/corpus/TARGET, a crash is
# written to fuzz/artifacts/TARGET/ (commit it to fuzz/corpus/TARGET once fixed: the replay
# tests then run it in every `cargo test`).
set -euo pipefail
cd "$(dirname "$0")/.."
target_arg=${1:-all}
minutes=${2:-10}
jobs=${3:-1}
seconds=$(awk -v m="$minutes" 'BEGIN { s = int(m * 60); print (s < 1 ? 1 : s) }')
triple=$(rustc -vV | sed -n 's/^host: //p')
all=(pnm_stream image ply obj manifest camera bop pnp estimator)
if [ "$target_arg" = all ]; then targets=("${all[@]}"); else targets=("$target_arg"); fi
for t in "${targets[@]}"; do
  [[ " ${all[*]} " == *" $t "* ]] || { echo "unknown target $t (one of: ${all[*]})" >&2; exit 2; }
done

# --target keeps the flags off build scripts and proc macros (as cargo-fuzz does).
RUSTFLAGS="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares --cfg fuzzing" \
  cargo build --release --locked --manifest-path fuzz/Cargo.toml --features libfuzzer \
  --target "$triple" $(printf -- '--bin %s ' "${targets[@]}")

echo "| target | minutes | executions | corpus (files) | coverage (cov / ft) | crashes |"
echo "|---|---|---|---|---|---|"
root=$PWD
for t in "${targets[@]}"; do
  work=$root/fuzz/corpus-work/$t
  art=$root/fuzz/artifacts/$t
  rm -rf "$art/logs"
  mkdir -p "$work" "$art/logs"
  log=$art/logs/main.log
  parallel=()
  [ "$jobs" -gt 1 ] && parallel=(-jobs="$jobs" -workers="$jobs")
  status=0
  # Run inside logs/: with -jobs, libFuzzer writes each job's fuzz-N.log to the working folder.
  (cd "$art/logs" && "$root/fuzz/target/$triple/release/$t" "$work" "$root/fuzz/corpus/$t" \
    -max_total_time="$seconds" "${parallel[@]}" -timeout=10 -rss_limit_mb=2048 \
    -artifact_prefix="$art/" -print_final_stats=1 >"$log" 2>&1) || status=$?
  runs=$(cat "$art"/logs/*.log | grep -o 'stat::number_of_executed_units: *[0-9]*' |
    awk '{s += $2} END {print s + 0}')
  last=$(cat "$art"/logs/*.log | grep -E '^#[0-9]+' | tail -n 1)
  cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$last")
  ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$last")
  files=$(find "$work" "$root/fuzz/corpus/$t" -type f | wc -l)
  crashes=$(find "$art" -maxdepth 1 -type f | wc -l)
  echo "| $t | $minutes | $runs | $files | ${cov:-?} / ${ft:-?} | $crashes$([ $status -ne 0 ] && echo " (exit $status, see $log)") |"
done
