#!/usr/bin/env bash
# clam-make-synthetic -> clam-train (every method family, tiny budgets) -> clam-annotate; checks
# the outputs (report.json's scores, sizes and steps; the loss charts), the shared command-line
# behaviour (config files, exit statuses, readable errors, help) and that bad input fails with a
# message naming the problem.
set -euo pipefail
make_syn=$1 train=$2 annotate=$3 out=$4
rm -rf "$out" && mkdir -p "$out"
fail() { echo "cli_train_annotate: FAILED: $*" >&2; exit 1; }
# json FILE EXPR: EXPR (Python, the report as r) must hold; all are checked by one python3 run at
# the end (starting Python once per check would dominate the test's time).
checks=()
json() { checks+=("$1" "$2"); }

"$make_syn" --out "$out/data" --unlabeled-episodes 40 --labeled-episodes 10 --expert-episodes 5 --length 30
common=(--unlabeled "$out/data/unlabeled" --labeled "$out/data/labeled" --expert "$out/data/expert" --lam-steps 200
        --policy-steps 100 --idm-steps 100 --hidden 32 --latent-dim 4 --batch 32 --quiet)
for m in clam-mlp lapo vpt bc bc-expert; do
  "$train" "${common[@]}" --method "$m" --out "$out/$m" | tee "$out/$m.log"
  test -s "$out/$m/policy.ckpt"
  json "$out/$m/report.json" "r['method'] == '$m'"
  # The policy's own actions are scored against the expert set's true actions for every method.
  json "$out/$m/report.json" "r['policy_actions']['expert']['transitions'] == 5 * 29 and r['policy_actions']['expert']['mse'] >= 0"
  for f in "$out/$m"/loss*.csv; do
    png="${f%.csv}.png"
    head -c 8 "$png" | od -An -tx1 | grep -q "89 50 4e 47" || fail "no PNG chart beside $f"
  done
done
json "$out/clam-mlp/report.json" "r['expert']['r2'] is not None and r['heldout_labeled']['transitions'] == 29"
json "$out/bc/report.json" "r['expert'] is None and r['policy_actions']['heldout_labeled']['r2'] is not None"
# Every size and step count used is recorded.
json "$out/clam-mlp/report.json" "r['sizes']['idm_hidden'] == [32, 32] and r['sizes']['decoder_embedding'] == 32 and r['sizes']['obs_dim'] == 8"
json "$out/clam-mlp/report.json" "r['steps']['lam_steps'] == 200 and r['steps']['idm_steps'] == 100 and r['steps']['batch_size'] == 32"
json "$out/clam-mlp/report.json" "r['data']['labeled']['episodes'] == 9 and len(r['data']['heldout_labeled']['episodes_of_labeled']) == 1"
# VQ flags reach the run and the report; the embedding width is its own flag.
"$train" "${common[@]}" --method lapo --commitment 0.5 --dead-code-threshold 0.2 --embedding 8 --out "$out/lapo2" > /dev/null
json "$out/lapo2/report.json" "r['optimisation']['commitment'] == 0.5 and r['optimisation']['dead_code_threshold'] == 0.2"
json "$out/lapo2/report.json" "r['sizes']['decoder_embedding'] == 8 and r['sizes']['policy_embedding'] == 8"
# The labelled hold-out is a seeded draw: seeds pick different episodes, not always the last one.
for seed in 0 1 2 3 4 5; do
  "$train" "${common[@]}" --method bc --policy-steps 5 --holdout 0.2 --seed $seed --out "$out/hold$seed" > /dev/null
done
json "$out/hold0/report.json" "len({str(json.load(open(f'$out/hold{k}/report.json'))['data']['heldout_labeled']['episodes_of_labeled']) for k in range(6)}) >= 3"
"$annotate" --model "$out/clam-mlp/lam.ckpt" --data "$out/data/expert" --out "$out/annotated"
test -s "$out/annotated/latents.npy" && test -s "$out/annotated/decoded_actions.npy"

# A config file works (the command line wins), and a typo in it is a usage error naming the key.
printf 'method = bc\npolicy-steps = 50  # a comment\n' > "$out/ok.cfg"
"$train" "${common[@]}" --config "$out/ok.cfg" --out "$out/cfg" > /dev/null
json "$out/cfg/report.json" "r['method'] == 'bc' and r['steps']['policy_steps'] == 100"
printf 'polcy-steps = 50\n' > "$out/typo.cfg"
set +e
"$train" "${common[@]}" --config "$out/typo.cfg" --out "$out/typo" 2> "$out/typo.err"; rc=$?
set -e
[ $rc -eq 2 ] || fail "a config typo exits $rc, not 2"
grep -q "clam-train: unknown option 'polcy-steps'" "$out/typo.err" || fail "typo not named: $(cat "$out/typo.err")"
# Bad values are usage errors (exit 2) whose message gives the bound readably.
set +e
"$train" "${common[@]}" --lr 1e-9 --out "$out/lr" 2> "$out/lr.err"; rc=$?
"$train" "${common[@]}" --lam-steps 12abc --out "$out/int" 2> "$out/int.err"; rc2=$?
"$train" "${common[@]}" --method nonesuch --out "$out/m" 2> "$out/m.err"; rc3=$?
"$train" "${common[@]}" --labeled "$out/nowhere" --out "$out/bad" 2> "$out/bad.err"; rc4=$?
set -e
[ $rc -eq 2 ] && [ $rc2 -eq 2 ] && [ $rc3 -eq 2 ] || fail "bad values exit $rc / $rc2 / $rc3, not 2"
grep -q -- "--lr: 1e-9 is outside \[1e-08, 1\]" "$out/lr.err" || fail "unreadable bound: $(cat "$out/lr.err")"
grep -q "12abc" "$out/int.err" && grep -q "nonesuch" "$out/m.err" || fail "bad value not named"
# Missing data is an error (exit 1) naming the file.
[ $rc4 -eq 1 ] || fail "missing data exits $rc4, not 1"
grep -q "clam-train: error: .*nowhere" "$out/bad.err" || fail "missing data not named: $(cat "$out/bad.err")"
# --help exits 0 and says what --idm-steps controls.
"$train" --help > "$out/help.txt"
grep -q "vpt only" "$out/help.txt" || fail "--idm-steps help does not say what it controls"
"$annotate" --help > /dev/null && "$make_syn" --help > /dev/null
python3 - "${checks[@]}" <<'PY' || fail "report.json checks"
import json, sys
args, bad = sys.argv[1:], 0
for f, expr in zip(args[::2], args[1::2]):
    r = json.load(open(f))
    if not eval(expr):
        print(f"cli_train_annotate: FAILED: {f}: {expr}", file=sys.stderr)
        bad += 1
sys.exit(1 if bad else 0)
PY
echo "cli_train_annotate: OK"
