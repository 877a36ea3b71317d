#!/usr/bin/env bash
# The image experiment (--obs images) end to end at a tiny scale: frames in the data, two methods
# trained on frames with the ACT image policy, closed-loop evaluation rendering the camera, the
# outputs (results.csv, table.md, coverage.csv, chart.png). Exits 77 (skipped) without EGL.
set -euo pipefail
exe=$1 work=$2
rm -rf "$work/out" && mkdir -p "$work"
tiny=(--obs images --tasks reach-block --unlabeled-episodes 6 --labeled-episodes 4 --expert-episodes 3 --seeds 1 --rollouts 2
      --lam-steps 8 --policy-steps 8 --batch-size 8 --data-root "$work/data")
set +e
"$exe" "${tiny[@]}" --methods bc,clam-vivit --out "$work/out" --quiet > "$work/stdout.txt" 2> "$work/stderr.txt"; rc=$?
set -e
if [ $rc -ne 0 ] && grep -q "rendering is unavailable here" "$work/stderr.txt"; then
  cat "$work/stderr.txt"; exit 77
fi
cat "$work/stdout.txt" "$work/stderr.txt"
[ $rc -eq 0 ]
test -s "$work/data/reach-block/expert/frames.npy"
grep -q "| ST-ViViT-CLAM |" "$work/stdout.txt"
grep -q "64x64 camera frames" "$work/out/table.md"
test "$(head -1 "$work/out/results.csv")" = "method,task,seed,metric,score"
test "$(wc -l < "$work/out/results.csv")" -eq 3
grep -q "^clam-vivit,reach-block,0,success_rate," "$work/out/results.csv"
test "$(head -1 "$work/out/coverage.csv")" = "task,regime,fraction_within,radius,median_nn"
grep -q "^reach-block,labeled,[0-9.e-]*,0.25,[0-9.e-]*$" "$work/out/coverage.csv"
grep -q "^reach-block,unlabeled," "$work/out/coverage.csv"
grep -q "| labeled |" "$work/out/table.md"
head -c 8 "$work/out/chart.png" | od -An -tx1 | grep -q "89 50 4e 47"
grep -q "CPU train" "$work/stderr.txt"
# A second run reuses the cached frames.
"$exe" "${tiny[@]}" --methods bc --out "$work/out2" > "$work/second.txt" 2>&1
grep -q "(cached)" "$work/second.txt"
# A method the registry does not know is its named error, before any work.
if "$exe" "${tiny[@]}" --methods bc,no-such-method --out "$work/out3" > "$work/bad.txt" 2>&1; then exit 1; fi
grep -q "unknown method 'no-such-method' (known: " "$work/bad.txt"
# A trainer that refuses frames (a state-only method) stops the run with its named error, not a crash.
set +e
"$exe" "${tiny[@]}" --methods bc,clam-mlp --out "$work/out5" > "$work/bad3.txt" 2>&1; rc=$?
set -e
[ $rc -eq 1 ] && grep -q "error: clam-mlp on reach-block (seed 0): .*64x64x3 uint8 frames" "$work/bad3.txt"
# The ablations are state-only: a usage error.
set +e
"$exe" --obs images --ablation --out "$work/out4" > "$work/bad2.txt" 2>&1; rc=$?
set -e
[ $rc -eq 2 ] && grep -q -- "--ablation runs on states only" "$work/bad2.txt"
echo "experiment_images_tiny_end_to_end: OK"
