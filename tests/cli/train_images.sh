#!/usr/bin/env bash
# clam-train on image data: a moving-square video written as uint8 (N, 16, 16, 3) observations.npy
# by plain numpy; bc with the ACT policy (--policy act) learns the expert's actions from the frames
# (report.json: the policy family, the observations, the policy's own actions scored from the
# frames' bytes); an MLP policy or an MLP latent action model on frames fails naming the problem;
# clam-vivit (ST-ViViT LAM, ACT policy, random shift) then clam-annotate with its lam.ckpt on frames
# (uint8 observations.npy or frames.npy beside state vectors): shapes, the decoded actions' R^2
# equal to report.json's in-process one, and data the model does not read refused by name.
set -euo pipefail
py=$1 train=$2 out=$3 annotate=$4
rm -rf "$out" && mkdir -p "$out"
fail() { echo "cli_train_images: FAILED: $*" >&2; exit 1; }
"$py" - "$out/data" <<'PY'
import os, sys
import numpy as np
root = sys.argv[1]
def video(episodes, length, seed, path):
    r = np.random.default_rng(seed)
    frames, actions, states = [], [], []
    for _ in range(episodes):
        y, x = r.uniform(1, 14, 2)
        for t in range(length):
            f = np.full((16, 16, 3), 20, np.uint8)
            cy, cx = int(np.clip(round(y), 1, 14)), int(np.clip(round(x), 1, 14))
            f[cy - 1:cy + 2, cx - 1:cx + 2] = (250, 180, 180)
            a = np.clip((8 - np.array([cy, cx])) / 4, -1, 1).astype(np.float32)
            frames.append(f)
            actions.append(a)
            states.append(np.array([y, x], np.float32))
            y, x = np.clip(np.array([y, x]) + 2 * a + r.normal(0, 0.3, 2), 1, 14)
            if t % 6 == 5:
                y, x = r.uniform(1, 14, 2)
    frames, actions, states = np.stack(frames), np.stack(actions), np.stack(states)
    lengths = np.full(episodes, length, np.int64)
    # path: frames as uint8 observations.npy; path_cam: state vectors (the square's position) in
    # observations.npy with the camera frames.npy beside them, as the MuJoCo generator writes.
    for d, obs, cam in ((path, frames, None), (path + "_cam", states, frames)):
        os.makedirs(d)
        np.save(f"{d}/observations.npy", obs)
        if cam is not None:
            np.save(f"{d}/frames.npy", cam)
        np.save(f"{d}/actions.npy", actions)
        np.save(f"{d}/episode_lengths.npy", lengths)
    return frames, lengths
video(10, 24, 1, f"{root}/unlabeled")
video(40, 24, 2, f"{root}/labeled")
frames, lengths = video(8, 24, 3, f"{root}/expert")
for d, obs in ((f"{root}/expert_small", frames[:, ::2, ::2].copy()),  # frames of another shape (8x8x3)
               (f"{root}/expert_tall", frames.reshape(-1, 32, 8, 3))):  # the same H*W*C, another H x W
    os.makedirs(d)
    np.save(f"{d}/observations.npy", obs)
    np.save(f"{d}/episode_lengths.npy", lengths)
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
# An image latent action model (clam-vivit, ST-ViViT IDM and FDM at their default sizes, so a
# couple of steps only: ~10 s) with the ACT policy and random shift, then clam-annotate with its
# lam.ckpt on frames.
"$train" "${common[@]}" --method clam-vivit --policy act --lam-steps 2 --policy-steps 2 --batch 8 --latent-dim 4 --random-shift 2 \
  --out "$out/vivit" > "$out/vivit.log"
test -s "$out/vivit/policy.ckpt" && test -s "$out/vivit/lam.ckpt" || fail "clam-vivit wrote no policy.ckpt / lam.ckpt"
"$annotate" --model "$out/vivit/lam.ckpt" --data "$out/data/expert" --out "$out/ann"
# DIR with state observations.npy and the camera's frames.npy: an image model reads frames.npy.
"$annotate" --model "$out/vivit/lam.ckpt" --data "$out/data/expert_cam" --out "$out/ann_cam"
cmp "$out/ann/latents.npy" "$out/ann_cam/latents.npy" || fail "frames.npy and uint8 observations.npy of the same frames annotate differently"
"$py" - "$out" <<'PY'
import json, sys
import numpy as np
out = sys.argv[1]
r = json.load(open(f"{out}/vivit/report.json"))
assert r["augmentation"]["policy_random_shift_pad"] == 2, r["augmentation"]
z, a = np.load(f"{out}/ann/latents.npy"), np.load(f"{out}/ann/decoded_actions.npy")
idx = np.load(f"{out}/ann/transition_index.npy")
assert z.shape == (8 * 23, 4) and z.dtype == np.float32 and np.isfinite(z).all(), (z.shape, z.dtype)
assert a.shape == (8 * 23, 2) and idx.shape == (8 * 23, 2) and tuple(idx[23]) == (1, 0), (a.shape, idx[23])
# The decoded actions score as clam-train's in-process decoding of the expert set did (report.json).
truth = np.load(f"{out}/data/expert/actions.npy").reshape(8, 24, 2)[:, :-1].reshape(-1, 2).astype(np.float64)
sse = ((a - truth) ** 2).sum(axis=0)
sst = ((truth - truth.mean(axis=0)) ** 2).sum(axis=0)
r2 = float(np.mean(1 - sse / sst))
assert abs(r2 - r["expert"]["r2"]) < 1e-4, (r2, r["expert"]["r2"])
assert r["expert"]["transitions"] == 8 * 23
print("cli_train_images: clam-annotate on frames: latents %s, decoded-action R^2 %.4f = report.json's" % (z.shape, r2))
PY
# A state model given frames, an image model given states or frames of another H x W x C: named
# errors, and no output directory.
"$train" "${common[@]}" --unlabeled "$out/data/unlabeled_cam" --labeled "$out/data/labeled_cam" --expert "$out/data/expert_cam" \
  --method clam-mlp --lam-steps 4 --policy-steps 4 --hidden 16 --latent-dim 4 --out "$out/state" > /dev/null
annotate_failure() {  # message-substring, model, data
  if "$annotate" --model "$2" --data "$3" "${@:4}" --out "$out/ann_bad" > "$out/err.log" 2>&1; then fail "annotated: $*"; fi
  grep -q -- "$1" "$out/err.log" || { cat "$out/err.log"; fail "no '$1' in the message of: $*"; }
  test ! -e "$out/ann_bad" || fail "a failed clam-annotate left its output directory"
}
annotate_failure "16x16x3 uint8 frames, but the model reads 2 state features" "$out/state/lam.ckpt" "$out/data/expert_cam" --frames
annotate_failure "16x16x3 uint8 frames, but the model reads 2 state features" "$out/state/lam.ckpt" "$out/data/expert"
mkdir -p "$out/data/expert_states" && cp "$out/data/expert_cam"/{observations,episode_lengths}.npy "$out/data/expert_states/"
annotate_failure "2 state features, but the model reads 16x16x3 uint8 frames" "$out/vivit/lam.ckpt" "$out/data/expert_states"
annotate_failure "8x8x3 uint8 frames, but the model reads 16x16x3" "$out/vivit/lam.ckpt" "$out/data/expert_small"
annotate_failure "32x8x3 uint8 frames, but the model reads 16x16x3" "$out/vivit/lam.ckpt" "$out/data/expert_tall"
annotate_failure "frames.npy: missing" "$out/vivit/lam.ckpt" "$out/data/expert_states" --frames
expect_failure "policy = act" --method bc --out "$out/bc-mlp"
expect_failure "state features" --method clam-mlp --policy act --lam-steps 5 --out "$out/clam-mlp"
test ! -e "$out/bc-mlp" || fail "a failed run left its output directory"
echo "cli_train_images: OK"
