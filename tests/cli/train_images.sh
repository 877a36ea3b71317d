#!/usr/bin/env bash
# clam-train on image data: a moving-square video written as uint8 (N, 16, 16, 3) observations.npy
# by plain numpy; bc with the ACT policy (--policy act) learns the expert's actions from the frames
# (report.json: the policy family, the observations, the policy's own actions scored from the
# frames' bytes); an MLP policy or an MLP latent action model on frames fails naming the problem.
set -euo pipefail
py=$1 train=$2 out=$3
rm -rf "$out" && mkdir -p "$out"
fail() { echo "cli_train_images: FAILED: $*" >&2; exit 1; }
"$py" - "$out/data" <<'PY'
import os, sys
import numpy as np
root = sys.argv[1]
def video(episodes, length, seed, path):
    r = np.random.default_rng(seed)
    frames, actions = [], []
    for _ in range(episodes):
        y, x = r.uniform(1, 14, 2)
        for t in range(length):
            f = np.full((16, 16, 3), 20, np.uint8)
            cy, cx = int(np.clip(round(y), 1, 14)), int(np.clip(round(x), 1, 14))
            f[cy - 1:cy + 2, cx - 1:cx + 2] = (250, 180, 180)
            a = np.clip((8 - np.array([cy, cx])) / 4, -1, 1).astype(np.float32)
            frames.append(f)
            actions.append(a)
            y, x = np.clip(np.array([y, x]) + 2 * a + r.normal(0, 0.3, 2), 1, 14)
            if t % 6 == 5:
                y, x = r.uniform(1, 14, 2)
    os.makedirs(path)
    np.save(f"{path}/observations.npy", np.stack(frames))
    np.save(f"{path}/actions.npy", np.stack(actions))
    np.save(f"{path}/episode_lengths.npy", np.full(episodes, length, np.int64))
video(10, 24, 1, f"{root}/unlabeled")
video(40, 24, 2, f"{root}/labeled")
video(8, 24, 3, f"{root}/expert")
PY
common=(--unlabeled "$out/data/unlabeled" --labeled "$out/data/labeled" --expert "$out/data/expert" --quiet --batch 32
        --policy-steps 200 --act-width 32 --act-heads 4 --act-ff 64 --act-layers 1 --act-dropout 0)
"$train" "${common[@]}" --method bc --policy act --out "$out/bc" | tee "$out/bc.log"
"$py" - "$out/bc/report.json" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
assert r["policy"] == "act", r["policy"]
assert r["observations"] == "16x16x3 uint8 frames", r["observations"]
assert r["sizes"]["act_policy"]["chunk"] == 5 and r["sizes"]["act_policy"]["dim"] == 32
s = r["policy_actions"]["expert"]
assert s["transitions"] == 8 * 23 and s["r2"] > 0.6, s
print("cli_train_images: bc with the ACT policy, expert R^2 %.3f" % s["r2"])
PY
expect_failure() {  # message-substring, then the arguments
  local want=$1; shift
  if "$train" "${common[@]}" "$@" > "$out/err.log" 2>&1; then fail "succeeded: $*"; fi
  grep -q -- "$want" "$out/err.log" || { cat "$out/err.log"; fail "no '$want' in the message of: $*"; }
}
expect_failure "policy = act" --method bc --out "$out/bc-mlp"
expect_failure "state features" --method clam-mlp --policy act --lam-steps 5 --out "$out/clam-mlp"
test ! -e "$out/bc-mlp" || fail "a failed run left its output directory"
echo "cli_train_images: OK"
