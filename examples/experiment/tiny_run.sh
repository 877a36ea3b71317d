#!/usr/bin/env bash
# The experiment end to end at a tiny scale: checks the table, results.csv columns and the chart.
set -euo pipefail
exe=$1 work=$2
rm -rf "$work/out" && mkdir -p "$work"
"$exe" --tasks reach-block --methods bc,clam-mlp --seeds 2 --rollouts 4 --lam-steps 60 --policy-steps 60 --idm-steps 60 \
  --hidden 32 --out "$work/out" --data-root "$work/data" --quiet | tee "$work/stdout.txt"
grep -q "| MLP-CLAM |" "$work/stdout.txt"
test "$(head -1 "$work/out/results.csv")" = "method,task,seed,metric,score"
test "$(wc -l < "$work/out/results.csv")" -eq 5
head -c 8 "$work/out/chart.png" | od -An -tx1 | grep -q "89 50 4e 47"
# Coverage of the expert's states by D_labeled and D_unlabeled, in a file and under the table.
test "$(head -1 "$work/out/coverage.csv")" = "task,regime,fraction_within,radius,median_nn"
test "$(grep -c "^reach-block,\(labeled\|unlabeled\),[0-9.e-]*,0.25,[0-9.e-]*$" "$work/out/coverage.csv")" -eq 2
grep -q "| labeled |" "$work/stdout.txt"
# A second run reuses the cached data.
"$exe" --tasks reach-block --methods bc --seeds 1 --rollouts 2 --policy-steps 20 --hidden 16 --out "$work/out2" --data-root "$work/data" \
  > "$work/second.txt" 2>&1
grep -q "(cached)" "$work/second.txt"
# A malformed option is refused with a message naming it, before any work.
if "$exe" --labeled-mix 0.5,x,0 --tasks reach-block --out "$work/out3" > "$work/bad.txt" 2>&1; then exit 1; fi
grep -q "labeled-mix: 'x' is not a fraction" "$work/bad.txt"
# Out-of-range values are usage errors (exit 2) naming the option.
set +e
"$exe" --seeds 0 --tasks reach-block --out "$work/out4" > "$work/bad2.txt" 2>&1; rc=$?
set -e
[ $rc -eq 2 ] && grep -q -- "--seeds: 0 is outside \[1, 100\]" "$work/bad2.txt"
set +e
"$exe" --tasks , --out "$work/out5" > "$work/bad3.txt" 2>&1; rc=$?
set -e
[ $rc -eq 2 ] && grep -q -- "--tasks: no task named in ','" "$work/bad3.txt"
echo "experiment_tiny_end_to_end: OK"
