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
# The sweep and the ablations at a tiny scale (their own small data sets).
small=(--tasks reach-block --unlabeled-episodes 10 --labeled-episodes 6 --expert-episodes 4 --rollouts 2 --lam-steps 30
       --policy-steps 30 --idm-steps 30 --hidden 16 --data-root "$work/data-small" --quiet)
rm -rf "$work/sweep" "$work/ablation"
"$exe" "${small[@]}" --seeds 2 --sweep --out "$work/sweep" > "$work/sweep.txt"
grep -q "### chosen on held-out labelled data" "$work/sweep.txt"
grep -q "| MLP-CLAM (chosen) |" "$work/sweep.txt"
grep -q "| VPT (default: lr x1 w256) |" "$work/sweep.txt"
test "$(head -1 "$work/sweep/sweep_choice.csv")" = "method,task,point,lr_scale,width,holdout_mse,score"
test "$(wc -l < "$work/sweep/sweep_choice.csv")" -eq 3  # clam-mlp and vpt on one task
test "$(wc -l < "$work/sweep/sweep.csv")" -eq 25        # 2 methods x 6 points x 2 seeds
# Every sweep job was scored on its held-out labelled episodes (column holdout_mse).
test "$(head -1 "$work/sweep/decoding.csv" | cut -d, -f8)" = holdout_mse
! tail -n +2 "$work/sweep/decoding.csv" | cut -d, -f8 | grep -qiv '^[0-9.e+-]*$'
"$exe" "${small[@]}" --seeds 1 --ablation --out "$work/ablation" > "$work/ablation.txt"
for g in "quantisation x joint training" "latent dimension" "labelled set size" "labelled-data expertise" "annotated expert trajectories"; do
  grep -q "### $g" "$work/ablation.txt"
done
grep -q '^"labelled-data expertise",MLP-CLAM with expert,reach-block,0,' "$work/ablation/ablation.csv"
grep -q '^"annotated expert trajectories",VPT 1 expert traj.,reach-block,0,' "$work/ablation/ablation.csv"
# The expertise regimes' D_labeled: each its own cache, its coverage reported.
test -f "$work/data-small-labeled-1-0-0/reach-block/labeled/actions.npy"
test -f "$work/data-small-labeled-0.225-0.3-0.225-0.25/reach-block/labeled/actions.npy"
test "$(grep -c '^reach-block,labeled \(random\|play\|medium\|with expert\),' "$work/ablation/coverage.csv")" -eq 4
# Refused before any work, naming what is wrong.
if "$exe" --ablation --sweep --out "$work/out6" > "$work/bad4.txt" 2>&1; then exit 1; fi
grep -q -- "--ablation and --sweep are separate runs" "$work/bad4.txt"
if "$exe" "${small[@]}" --seeds 1 --sweep --methods bc --out "$work/out8" > "$work/bad6.txt" 2>&1; then exit 1; fi
grep -q "bc makes none" "$work/bad6.txt"
if "$exe" --labeled-mix 0.1,0.2,0.3,0.4,0.5 --out "$work/out7" > "$work/bad5.txt" 2>&1; then exit 1; fi
grep -q -- "--labeled-mix: expected three or four fractions" "$work/bad5.txt"
echo "experiment_tiny_end_to_end: OK"
