#!/usr/bin/env bash
# scripts/torch_to_clam.py with PyTorch: random models of the paper's sizes in both layouts
# (tests/fixtures/gen_torch_policy.py) convert to clam checkpoints, clam's export of one loads into
# torch.nn.Sequential modules, and TEST_BIN (test_torch_policy) checks clam's act() against
# PyTorch within 1e-5. Exits 77 (skipped) when PYTHON has no PyTorch.
#   torch_convert.sh PYTHON CLAM_CKPT TEST_BIN OUT
set -euo pipefail
python=$1 ckpt=$2 test_bin=$3 out=$4
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
"$python" -c "import torch" 2> /dev/null || { echo "torch_convert: no PyTorch in $python: skipped"; exit 77; }
rm -rf "$out" && mkdir -p "$out"
"$python" "$root/tests/fixtures/gen_torch_policy.py" "$out" --paper-sizes --clam-ckpt "$ckpt"
CLAM_TORCH_POLICY_DIR="$out" "$test_bin"
echo "torch_convert: OK"
