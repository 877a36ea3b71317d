#!/usr/bin/python3
"""clam-import end to end, on HDF5 files written here with h5py:

    hdf5_import_train.py CLAM_MAKE_SYNTHETIC CLAM_TRAIN CLAM_IMPORT OUT_DIR [train options...]

clam-make-synthetic's three data sets are rewritten as HDF5 in the D4RL layout (episode ends as
terminals and timeouts, alternately) and in the robomimic layout (each observation split into two
keys, float64 and float32); clam-import turns each back into the .npy layout, which must equal the
original exactly; clam-train then trains on the imports of each layout and its report.json must
hold finite scores. A bad file and a usage error fail with the right exit codes and messages.
Exits 77 (skipped) without h5py.
"""
import json
import math
import subprocess
import sys
from pathlib import Path

try:
    import h5py
    import numpy as np
except ImportError:
    print("hdf5_import_train: no h5py / numpy: skipped")
    sys.exit(77)

SETS = ("unlabeled", "labeled", "expert")


def run(args, ok=True):
    p = subprocess.run([str(a) for a in args], capture_output=True, text=True)
    if ok and p.returncode != 0:
        sys.exit("hdf5_import_train: %s failed (%d):\n%s%s" % (" ".join(map(str, args)), p.returncode, p.stdout, p.stderr))
    return p


def load(d):
    """The .npy data set in d; an unlabelled set (no actions.npy) gets zero actions, as its HDF5 file does."""
    d = Path(d)
    a = {k: np.load(d / (k + ".npy")) for k in ("observations", "episode_lengths")}
    a["actions"] = np.load(d / "actions.npy") if (d / "actions.npy").exists() else np.zeros((len(a["observations"]), 3), np.float32)
    return a


def write_d4rl(src, path):
    a = load(src)
    ends = np.cumsum(a["episode_lengths"]) - 1
    terminals, timeouts = np.zeros(len(a["observations"]), bool), np.zeros(len(a["observations"]), bool)
    terminals[ends[0::2]] = True  # alternate: both kinds of episode end occur
    timeouts[ends[1::2]] = True
    timeouts[-1] = False  # the last episode ends with the file
    with h5py.File(path, "w") as f:
        f["observations"] = a["observations"]
        f["actions"] = a["actions"].astype(np.float64)
        f["rewards"] = np.zeros(len(a["observations"]), np.float32)
        f["terminals"] = terminals
        f["timeouts"] = timeouts
        f["infos/qpos"] = np.zeros((len(a["observations"]), 2))  # extra D4RL groups are ignored


def write_robomimic(src, path, split):
    a = load(src)
    starts = np.concatenate([[0], np.cumsum(a["episode_lengths"])[:-1]])
    with h5py.File(path, "w") as f:
        for i, (s, n) in enumerate(zip(starts, a["episode_lengths"])):
            g = f.create_group("data/demo_%d" % i)
            o = a["observations"][s:s + n]
            g["obs/robot0_eef_pos"] = o[:, :split].astype(np.float64)
            g["obs/object"] = o[:, split:]
            g["actions"] = a["actions"][s:s + n]
            g["rewards"] = np.zeros(n, np.float32)
        f.create_group("mask")


def same(a_dir, b_dir, what):
    a, b = load(a_dir), load(b_dir)
    for k in a:
        if a[k].shape != b[k].shape or not np.array_equal(a[k].astype(np.float64), b[k].astype(np.float64)):
            sys.exit("hdf5_import_train: %s: %s differs after the import" % (what, k))


def main():
    make_syn, train, imp, out = sys.argv[1:5]
    train_opts = sys.argv[5:]
    out = Path(out)
    run([make_syn, "--out", out / "data", "--unlabeled-episodes", 40, "--labeled-episodes", 10, "--expert-episodes", 6, "--length", 30])
    scores = {}
    for layout in ("d4rl", "robomimic"):
        for s in SETS:
            h5 = out / ("%s_%s.hdf5" % (layout, s))
            dst = out / layout / s
            if layout == "d4rl":
                write_d4rl(out / "data" / s, h5)
                r = run([imp, "d4rl", h5, "--out", dst])
            else:
                write_robomimic(out / "data" / s, h5, split=3)
                r = run([imp, "robomimic", h5, "--obs-keys", "robot0_eef_pos,object", "--out", dst])
            print(r.stdout.strip())
            same(out / "data" / s, dst, "%s %s" % (layout, s))
        run_dir = out / ("train_" + layout)
        r = run([train, "--unlabeled", out / layout / "unlabeled", "--labeled", out / layout / "labeled", "--expert", out / layout / "expert",
                 "--out", run_dir, "--quiet"] + train_opts)
        report = json.loads((run_dir / "report.json").read_text())
        for key in ("heldout_labeled", "expert"):
            if report[key] is None or not math.isfinite(report[key]["r2"]) or not math.isfinite(report[key]["mse"]):
                sys.exit("hdf5_import_train: %s: report.json has no finite %s score: %r" % (layout, key, report))
        scores[layout] = report
        print("hdf5_import_train: %s -> clam-train %s: held-out R^2 %.4f (MSE %.4g), expert R^2 %.4f (MSE %.4g), %.1f s" % (
            layout, report["method"], report["heldout_labeled"]["r2"], report["heldout_labeled"]["mse"], report["expert"]["r2"],
            report["expert"]["mse"], report["train_seconds"]))
    # The same data through either layout trains the same model (same seed, same bytes).
    if scores["d4rl"]["expert"]["r2"] != scores["robomimic"]["expert"]["r2"]:
        sys.exit("hdf5_import_train: the two layouts' imports trained differently")

    # Robomimic key order decides the column order.
    swapped = out / "swapped"
    run([imp, "robomimic", out / "robomimic_expert.hdf5", "--obs-keys", "object,robot0_eef_pos", "--out", swapped])
    o, s = load(out / "data" / "expert")["observations"], load(swapped)["observations"]
    if not np.array_equal(s, np.concatenate([o[:, 3:], o[:, :3]], axis=1)):
        sys.exit("hdf5_import_train: --obs-keys order is not the concatenation order")

    # A NaN is an error naming the file and dataset; a missing flag is a usage error (exit 2).
    bad = out / "nan.hdf5"
    write_d4rl(out / "data" / "expert", bad)
    with h5py.File(bad, "a") as f:
        f["observations"][5, 1] = np.nan
    r = run([imp, "d4rl", bad, "--out", out / "bad"], ok=False)
    if r.returncode != 1 or "nan.hdf5: dataset 'observations': non-finite value (NaN or Inf) at row 5, column 1" not in r.stderr:
        sys.exit("hdf5_import_train: NaN not reported right (%d): %s" % (r.returncode, r.stderr))
    r = run([imp, "robomimic", out / "robomimic_expert.hdf5", "--out", out / "bad"], ok=False)
    if r.returncode != 2 or "--obs-keys" not in r.stderr + r.stdout:
        sys.exit("hdf5_import_train: a missing --obs-keys is not a usage error (%d): %s" % (r.returncode, r.stderr))
    print("hdf5_import_train: OK")


if __name__ == "__main__":
    main()
