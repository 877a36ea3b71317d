#!/usr/bin/python3
"""scripts/torch_to_clam.py without PyTorch (numpy only), in one process:

    converter_plain.py CLAM_CKPT OUT_DIR

- a clam-layout safetensors state_dict (the committed fixture: plain Sequential names 0, 2, ...)
  converts one to one: every tensor and the network configs come out unchanged;
- with --clam-ckpt the result is a clam checkpoint that loads;
- bad inputs are errors naming the problem (exit 1).
Exits 77 (skipped) without numpy.
"""
import contextlib
import io
import os
import subprocess
import sys

try:
    import numpy as np
except ImportError:
    print("converter_plain: no numpy: skipped")
    sys.exit(77)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
import torch_to_clam  # noqa: E402

FIXTURE = os.path.join(ROOT, "tests", "fixtures", "torch_policy", "embedding_activation", "policy.safetensors")


def convert(args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = torch_to_clam.main(args)
    return rc, out.getvalue(), err.getvalue()


def main():
    clam_ckpt, work = sys.argv[1], sys.argv[2]
    os.makedirs(work, exist_ok=True)
    meta, t = torch_to_clam.read_safetensors(FIXTURE)
    stats = []
    for flag, key in (("--obs-mean", "obs_norm.mean"), ("--obs-std", "obs_norm.std"), ("--action-mean", "act_norm.mean"),
                      ("--action-std", "act_norm.std")):
        path = os.path.join(work, key + ".npy")
        np.save(path, t[key])
        stats += [flag, path]
    base = ["--policy", FIXTURE, "--policy-prefix", "policy", "--decoder-prefix", "decoder."]

    rc, out, err = convert(base + ["--embedding-activation", "--tanh-actions"] + stats + ["--out", os.path.join(work, "plain.safetensors")])
    assert rc == 0, err
    assert "policy.0.{weight,bias}" in out and "-> policy.0.{weight,bias}" in out, out
    m2, t2 = torch_to_clam.read_safetensors(os.path.join(work, "plain.safetensors"))
    assert sorted(t) == sorted(t2), (sorted(t), sorted(t2))
    for k in t:
        assert t[k].dtype == t2[k].dtype and t[k].shape == t2[k].shape and np.array_equal(t[k], t2[k]), k
    for k in ("kind", "obs_dim", "act_dim", "latent_dim", "normalize_actions", "policy.config.hidden", "decoder.config.hidden",
              "decoder.config.output"):
        assert meta[k] == m2[k], (k, meta[k], m2[k])

    ckpt = os.path.join(work, "plain.ckpt")
    rc, out, err = convert(base + ["--clam-ckpt", clam_ckpt, "--out", ckpt])
    assert rc == 0, err
    info = subprocess.run([clam_ckpt, "info", ckpt], capture_output=True, text=True, check=True).stdout
    assert "decoder.config.output = none" in info and "normalize_actions = 0" in info, info

    x = os.path.join(work, "x.safetensors")
    for want, args in (
        ("no latent policy tensors under the prefix 'nope.'", ["--policy", FIXTURE, "--policy-prefix", "nope", "--decoder-prefix", "decoder"]),
        ("the latent policy gives 8 values, the action decoder takes 11", ["--policy", FIXTURE, "--policy-prefix", "policy", "--decoder-prefix", "policy"]),
        ("unexpected tensor 'act_norm.mean'", ["--policy", FIXTURE, "--policy-prefix", "", "--decoder-prefix", "decoder"]),
        ("give both --obs-mean and --obs-std", base + stats[:2]),
        ("--gaussian-decoder needs an even output width, got 3", base + ["--gaussian-decoder"]),
        ("the latent policy gives 4 values, the action decoder takes 8", base + ["--gaussian-policy"]),
        ("needs the clam-ckpt tool", base + ["--clam-ckpt", "/nonexistent", "--out", os.path.join(work, "x.ckpt")]),
        ("x.npy", base + ["--obs-mean", os.path.join(work, "x.npy"), "--obs-std", os.path.join(work, "x.npy")]),
    ):
        rc, out, err = convert(args + ([] if "--out" in args else ["--out", x]))
        assert rc == 1 and want in err, "expected '%s', got rc %d: %s" % (want, rc, err)
    print("converter_plain: OK")


if __name__ == "__main__":
    main()
