#!/usr/bin/env bash
# clam-ckpt end to end: a trained policy and latent action model go to safetensors and back bit
# for bit; info lists configs and tensors; bad input fails naming the file; then the plain-Python
# interop checks (safetensors_interop.py) in both directions.
set -euo pipefail
make_syn=$1 train=$2 ckpt=$3 python=$4 out=$5
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
rm -rf "$out" && mkdir -p "$out"
"$make_syn" --out "$out/data" --unlabeled-episodes 20 --labeled-episodes 6 --expert-episodes 4 --length 20 > /dev/null
"$train" --unlabeled "$out/data/unlabeled" --labeled "$out/data/labeled" --expert "$out/data/expert" --lam-steps 50 \
  --policy-steps 30 --hidden 16 --latent-dim 4 --batch 16 --quiet --out "$out/run" > /dev/null 2>&1
for f in policy lam; do
  "$ckpt" export-safetensors "$out/run/$f.ckpt" "$out/$f.safetensors"
  "$ckpt" import-safetensors "$out/$f.safetensors" "$out/$f.back.ckpt"
  cmp "$out/run/$f.ckpt" "$out/$f.back.ckpt"
done
"$ckpt" info "$out/run/policy.ckpt" > "$out/info.txt"
grep -q "kind = clam-runtime-policy" "$out/info.txt"
grep -Eq "policy.0.weight +float32 +\(16, 8\)" "$out/info.txt"
"$ckpt" info "$out/policy.safetensors" > "$out/info_st.txt"
grep -Eq "policy.0.bias +F32 +\(16,\)" "$out/info_st.txt"
grep -q "loads as RuntimePolicy<MlpNet, MlpNet>" < <("$ckpt" import-safetensors "$out/policy.safetensors" "$out/again.ckpt")
# Wrong direction and truncation are errors naming the file; usage errors exit 2.
if "$ckpt" export-safetensors "$out/policy.safetensors" "$out/x" 2> "$out/err1"; then exit 1; fi
grep -q "policy.safetensors: not a clam checkpoint" "$out/err1"
head -c 100 "$out/policy.safetensors" > "$out/cut.safetensors"
if "$ckpt" import-safetensors "$out/cut.safetensors" "$out/x" 2> "$out/err2"; then exit 1; fi
grep -q "cut.safetensors: header length" "$out/err2"
test ! -e "$out/x"
set +e; "$ckpt" info > /dev/null 2>&1; rc=$?; set -e
test "$rc" -eq 2
"$python" "$here/safetensors_interop.py" "$ckpt" "$out/py" "$out/policy.safetensors"
echo "cli_ckpt: OK"
