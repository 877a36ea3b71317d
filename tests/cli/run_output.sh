#!/usr/bin/env bash
# A run's outputs are one unit (examples/cli/run_output.hpp, docs/method.md "The output directory"):
# nothing under --out before the inputs are validated; a directory holding exactly the run's files;
# a rerun replaces (never appends to) the loss CSVs; a second run on the same --out fails on the
# lock; a killed run leaves --out untouched and its temporary directory is removed by the next
# run; files the tool did not write are never replaced; an expert set without transitions is
# refused before training, naming the set.
set -euo pipefail
make_syn=$1 train=$2 annotate=$3 out=$4
rm -rf "$out" && mkdir -p "$out"
fail() { echo "cli_run_output: FAILED: $*" >&2; exit 1; }
temps() { compgen -G "$out/runs/.$1.tmp.*" || true; }

"$make_syn" --out "$out/data" --unlabeled-episodes 20 --labeled-episodes 6 --expert-episodes 3 --length 20 > /dev/null
common=(--unlabeled "$out/data/unlabeled" --labeled "$out/data/labeled" --expert "$out/data/expert" --hidden 16 --latent-dim 2
        --batch 16 --quiet)
small=(--lam-steps 30 --policy-steps 20)

# Invalid input: --out (and its parent) are not created.
if "$train" "${common[@]}" "${small[@]}" --labeled "$out/nowhere" --out "$out/runs/never" 2> "$out/never.err"; then fail "bad input accepted"; fi
grep -q "nowhere" "$out/never.err" || fail "error does not name the missing set"
test ! -e "$out/runs" || fail "--out's parent created before the inputs were validated"

# A run's directory holds exactly its files; a rerun replaces them (the CSVs are not appended to).
"$train" "${common[@]}" "${small[@]}" --out "$out/runs/a" > /dev/null
files=$(cd "$out/runs/a" && ls -A | tr '\n' ' ')
[ "$files" = "lam.ckpt loss-clam-mlp-latent-policy.csv loss-clam-mlp-latent-policy.png loss.csv loss.png policy.ckpt report.json " ] || fail "unexpected files: $files"
tail -n 1 "$out/runs/a/report.json" | grep -q '^}$' || fail "report.json incomplete"
rows1=$(cat "$out/runs/a"/loss*.csv | wc -l)
"$train" "${common[@]}" "${small[@]}" --out "$out/runs/a" > /dev/null
rows2=$(cat "$out/runs/a"/loss*.csv | wc -l)
[ "$rows1" = "$rows2" ] || fail "loss CSVs grew from $rows1 to $rows2 rows across two runs"
[ -z "$(temps a)" ] || fail "temporary directory left: $(temps a)"
# A method without a latent model replaces a run that had one: lam.ckpt does not linger.
"$train" "${common[@]}" "${small[@]}" --method bc --out "$out/runs/a" > /dev/null
test ! -e "$out/runs/a/lam.ckpt" || fail "lam.ckpt of the previous run kept beside a bc policy"

# Two runs on one --out: the second fails on the lock; killing the first leaves --out as it was.
"$train" "${common[@]}" --lam-steps 10000000 --policy-steps 10 --out "$out/runs/a" > /dev/null 2>&1 &
first=$!
trap 'kill -9 "$first" 2> /dev/null || true' EXIT  # never leave it running when a check fails
for _ in $(seq 1 400); do [ -n "$(temps a)" ] && break; sleep 0.05; done
[ -n "$(temps a)" ] || fail "the first run never started writing"
if "$train" "${common[@]}" "${small[@]}" --out "$out/runs/a" 2> "$out/lock.err"; then fail "second concurrent run accepted"; fi
grep -q "another run is writing" "$out/lock.err" || fail "no lock error: $(cat "$out/lock.err")"
kill -9 "$first"
wait "$first" 2> /dev/null || true
[ -n "$(temps a)" ] || fail "expected the killed run's temporary directory"
grep -q '"method": "bc"' "$out/runs/a/report.json" || fail "the killed run changed --out"
"$train" "${common[@]}" "${small[@]}" --out "$out/runs/a" > /dev/null
[ -z "$(temps a)" ] || fail "the killed run's temporary directory was not cleaned up: $(temps a)"
grep -q '"method": "clam-mlp"' "$out/runs/a/report.json" || fail "rerun after a kill did not complete"

# A directory holding files the tool does not write is refused and left intact.
mkdir -p "$out/runs/mine" && echo keep > "$out/runs/mine/notes.txt"
if "$train" "${common[@]}" "${small[@]}" --out "$out/runs/mine" 2> "$out/mine.err"; then fail "foreign directory replaced"; fi
grep -q "notes.txt" "$out/mine.err" || fail "error does not name the foreign file"
[ "$(cat "$out/runs/mine/notes.txt")" = keep ] || fail "foreign file changed"

# An expert set whose episodes are single observations: refused before training, naming it.
cp -r "$out/data/expert" "$out/data/expert1"
n=$(( 3 * 20 ))
dict="{'descr': '<i8', 'fortran_order': False, 'shape': ($n,), }"
len=$(( (10 + ${#dict} + 1 + 15) / 16 * 16 - 10 ))
{
  printf '\x93NUMPY\x01\x00'
  printf "\\x$(printf %02x $((len & 255)))\\x$(printf %02x $((len >> 8)))"
  printf '%s%*s\n' "$dict" $((len - ${#dict} - 1)) ''
  for ((i = 0; i < n; i++)); do printf '\x01\x00\x00\x00\x00\x00\x00\x00'; done
} > "$out/data/expert1/episode_lengths.npy"
if "$train" "${common[@]}" "${small[@]}" --expert "$out/data/expert1" --out "$out/runs/e" 2> "$out/e.err"; then fail "expert set without transitions accepted"; fi
grep -q "expert1: the expert data set has no transitions" "$out/e.err" || fail "error does not name the set: $(cat "$out/e.err")"
test ! -e "$out/runs/e" || fail "--out created for a refused run"

# clam-annotate's outputs are one unit too.
"$annotate" --model "$out/runs/a/lam.ckpt" --data "$out/data/expert" --out "$out/runs/ann" > /dev/null
"$annotate" --model "$out/runs/a/lam.ckpt" --data "$out/data/expert" --out "$out/runs/ann" > /dev/null
files=$(cd "$out/runs/ann" && ls -A | tr '\n' ' ')
[ "$files" = "decoded_actions.npy latents.npy transition_index.npy " ] || fail "unexpected annotate files: $files"
[ -z "$(temps ann)" ] || fail "annotate left a temporary directory"
if "$annotate" --model "$out/runs/a/lam.ckpt" --data "$out/data/expert" --out "$out/runs/mine" 2> /dev/null; then fail "annotate replaced a foreign directory"; fi
if "$annotate" --model "$out/runs/a/policy.ckpt" --data "$out/data/expert" --out "$out/runs/ann2" 2> /dev/null; then fail "annotate accepted a policy checkpoint"; fi
test ! -e "$out/runs/ann2" || fail "annotate created --out for a refused model"
echo "cli_run_output: OK"
