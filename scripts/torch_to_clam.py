#!/usr/bin/python3
"""Convert a PyTorch MLP-CLAM latent policy and action decoder into a clam run-time policy.

    /usr/bin/python3 scripts/torch_to_clam.py --policy clam_policy.pt --out policy.ckpt \\
        [--decoder FILE] [--clam-ckpt build/examples/cli/clam-ckpt] [options]

Input: state_dicts (torch.save, or a .safetensors file) of networks laid out as the paper's
modules (its reference code's MLPPolicy, used for the latent policy and for the action decoder):

    input_embedding = Linear(in, 512)                       # state_dict: input_embedding.weight, .bias
    policy = Sequential(Linear(512, 1024), LeakyReLU(0.2),  #             policy.0.weight, .bias
                        Linear(1024, 1024), LeakyReLU(0.2), #             policy.2.*
                        Linear(1024, out))                  #             policy.4.*   (decoder: policy.6.*)
    forward(x) = policy(input_embedding(x))                 # [then Tanh for bounded actions]

or a plain Sequential(Linear, LeakyReLU, ..., Linear) (state_dict 0.*, 2.*, ...), which is clam's
own Mlp layout. A CLAMPolicy state_dict holding both networks (latent_policy.*, action_decoder.*)
is found by its prefixes. Output: a clam run-time policy, z = policy(o), a = decoder(z), as
.safetensors (PyTorch layout, clam metadata) or as a clam .ckpt (the .safetensors converted by
`clam-ckpt import-safetensors`, which checks that it loads).

The name mapping (printed on every run):
  - In the reference modules no activation follows input_embedding, so input_embedding and
    policy.0 are two affine maps in a row; they are folded into one exact Linear (in float64),
    clam's policy.0: W = W_policy.0 @ W_embedding, b = W_policy.0 @ b_embedding + b_policy.0.
    policy.2, policy.4, ... keep their names. (--embedding-activation: the model applies
    LeakyReLU after the embedding, as clam's Mlp does; then input_embedding -> clam 0 and
    policy.k -> clam k+2, no folding.)
  - Plain Sequential names map one to one (k -> k).
  - clam's decoder is the same with the prefix decoder. instead of policy.
Observations are taken as they are unless --obs-mean/--obs-std (.npy) give the normalisation the
model was trained with; actions likewise with --action-mean/--action-std.

Needs numpy; PyTorch only to read .pt files. See docs/weights.md.
"""
import argparse
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile

import numpy as np

DTYPES = {"F32": np.float32, "F64": np.float64, "F16": np.float16, "I64": np.int64, "I32": np.int32, "U8": np.uint8,
          "U64": np.uint64, "BOOL": np.bool_}


class ConversionError(Exception):
    pass


# ---- safetensors, by hand (the format is tiny; no `safetensors` package needed) ----

def write_safetensors(path, tensors, metadata=None):
    """tensors: {name: numpy array}, written C-order little-endian; metadata: {str: str}."""
    names = sorted(tensors)
    header, off = {}, 0
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    blobs = []
    for name in names:
        a = np.ascontiguousarray(tensors[name])
        dtype = next((k for k, v in DTYPES.items() if a.dtype == v), None)
        if dtype is None:
            raise ConversionError("%s: dtype %s has no safetensors name here" % (name, a.dtype))
        raw = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
        header[name] = {"dtype": dtype, "shape": list(a.shape), "data_offsets": [off, off + len(raw)]}
        blobs.append(raw)
        off += len(raw)
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)) + text)
        for raw in blobs:
            f.write(raw)


def read_safetensors(path):
    """Returns (metadata, {name: numpy array}); checks lengths, offsets and that they tile the buffer."""
    with open(path, "rb") as f:
        b = f.read()
    if len(b) < 8:
        raise ConversionError("%s: too short to be a safetensors file" % path)
    (n,) = struct.unpack("<Q", b[:8])
    if n > 100_000_000 or 8 + n > len(b):
        raise ConversionError("%s: header length %d is out of range" % (path, n))
    header = json.loads(b[8:8 + n].decode("utf-8"))
    meta = header.pop("__metadata__", {})
    data, at, out = b[8 + n:], 0, {}
    for name, e in sorted(header.items(), key=lambda kv: kv[1]["data_offsets"]):
        begin, end = e["data_offsets"]
        dtype = np.dtype(DTYPES[e["dtype"]]).newbyteorder("<")
        if begin != at or end > len(data) or end - begin != int(np.prod(e["shape"], dtype=np.int64)) * dtype.itemsize:
            raise ConversionError("%s: tensor '%s' has inconsistent data_offsets %r" % (path, name, e["data_offsets"]))
        out[name] = np.frombuffer(data[begin:end], dtype=dtype).reshape(e["shape"])
        at = end
    if at != len(data):
        raise ConversionError("%s: %d bytes after the last tensor" % (path, len(data) - at))
    return meta, out


# ---- state dicts ----

def load_state_dict(path, key=None, unsafe_pickle=False):
    """{name: float64 numpy array} from a .safetensors file or a torch.save file (a state_dict, or a
    dict holding one under `key`, 'state_dict' or 'model')."""
    if path.endswith(".safetensors"):
        obj = read_safetensors(path)[1]
    else:
        import torch  # only needed for PyTorch's own files

        try:
            obj = torch.load(path, map_location="cpu", weights_only=not unsafe_pickle)
        except Exception as e:  # a pickle the safe loader refuses, or not a torch file at all
            raise ConversionError("%s: cannot read it with torch.load (%s); for a trusted file holding more than "
                                  "tensors, add --unsafe-pickle" % (path, str(e).splitlines()[0] if str(e) else type(e).__name__))
    if key is not None:
        if not isinstance(obj, dict) or key not in obj:
            raise ConversionError("%s: no entry '%s' (top-level keys: %s)" % (path, key, list(obj)[:20] if isinstance(obj, dict) else type(obj)))
        obj = obj[key]
    elif isinstance(obj, dict) and not all(hasattr(v, "shape") for v in obj.values()):
        for k in ("state_dict", "model"):
            if isinstance(obj.get(k), dict):
                obj = obj[k]
                break
        else:
            raise ConversionError("%s: not a state_dict; name the entry that holds one with --policy-key / --decoder-key "
                                  "(top-level keys: %s)" % (path, list(obj)[:20]))
    if not isinstance(obj, dict):
        raise ConversionError("%s: holds a %s, not a state_dict" % (path, type(obj).__name__))
    out = {}
    for k, v in obj.items():
        a = v.detach().cpu().double().numpy() if hasattr(v, "detach") else np.asarray(v, dtype=np.float64)
        out[k] = a
    return out


def find_prefix(sd, wanted, default):
    """`wanted` if given (with a trailing '.'), else `default` if the file uses it, else ''."""
    if wanted is not None:
        return wanted + "." if wanted and not wanted.endswith(".") else wanted
    return default if any(k.startswith(default) for k in sd) else ""


def linear_chain(sd, prefix, what, source):
    """The Linear layers under `prefix`, in order, as [(torch name, W (out, in), b (out,))], and
    whether they are the paper's input_embedding + policy layout."""
    keys = sorted(k for k in sd if k.startswith(prefix))
    if not keys:
        raise ConversionError("%s: no %s tensors under the prefix '%s' (names: %s)" % (source, what, prefix, sorted(sd)[:12]))
    paper = any(k.startswith(prefix + "input_embedding.") for k in keys)
    body = prefix + "policy." if paper else prefix
    indexed = {}
    for k in keys:
        rest = k[len(body):] if k.startswith(body) else None
        parts = rest.split(".") if rest is not None else []
        if len(parts) == 2 and parts[0].isdigit() and parts[1] in ("weight", "bias"):
            indexed.setdefault(int(parts[0]), {})[parts[1]] = k
        elif not (paper and k in (prefix + "input_embedding.weight", prefix + "input_embedding.bias")):
            raise ConversionError("%s: unexpected tensor '%s' in the %s: the converter handles Linear and activation "
                                  "layers only (no normalisation or dropout parameters)" % (source, k, what))
    order = sorted(indexed)
    if order != list(range(0, 2 * len(order), 2)):
        raise ConversionError("%s: the %s's Linear layers sit at %s%s; expected 0, 2, 4, ... (Linear, activation, Linear, ...)"
                              % (source, what, body, order))
    chain = []
    if paper:
        chain.append(layer(sd, prefix + "input_embedding", source))
    for i in order:
        if set(indexed[i]) != {"weight", "bias"}:
            raise ConversionError("%s: %s%d needs a weight and a bias" % (source, body, i))
        chain.append(layer(sd, "%s%d" % (body, i), source))
    for (n0, w0, _), (n1, w1, _) in zip(chain, chain[1:]):
        if w1.shape[1] != w0.shape[0]:
            raise ConversionError("%s: %s gives %d features, %s takes %d" % (source, n0, w0.shape[0], n1, w1.shape[1]))
    return chain, paper


def layer(sd, name, source):
    w, b = sd.get(name + ".weight"), sd.get(name + ".bias")
    if w is None or b is None or w.ndim != 2 or b.shape != (w.shape[0],):
        raise ConversionError("%s: %s is not a Linear layer with weight (out, in) and bias (out,)" % (source, name))
    return name, w, b


def clam_layers(chain, paper, embedding_activation, clam_prefix):
    """The clam Mlp's Linears [(clam name, W, b, torch names)]: folds the embedding when no
    activation follows it."""
    if paper and not embedding_activation and len(chain) > 1:
        (ne, we, be), (n0, w0, b0) = chain[0], chain[1]
        chain = [("%s + %s" % (ne, n0), w0 @ we, w0 @ be + b0)] + chain[2:]
    return [("%s%d" % (clam_prefix, 2 * i), w, b, torch_name) for i, (torch_name, w, b) in enumerate(chain)]


def keep_mean_half(layers, what):
    name, w, b, src = layers[-1]
    if w.shape[0] % 2:
        raise ConversionError("%s: --gaussian-%s needs an even output width, got %d" % (src, what, w.shape[0]))
    h = w.shape[0] // 2
    layers[-1] = (name, w[:h], b[:h], src + " [mean half]")


def stats(mean_path, std_path, dim, what):
    if (mean_path is None) != (std_path is None):
        raise ConversionError("give both --%s-mean and --%s-std, or neither" % (what, what))
    if mean_path is None:
        return np.zeros(dim), np.ones(dim), False
    mean, std = np.load(mean_path).astype(np.float64).reshape(-1), np.load(std_path).astype(np.float64).reshape(-1)
    if mean.shape != (dim,) or std.shape != (dim,):
        raise ConversionError("%s statistics have %d and %d values, the network has %d" % (what, mean.size, std.size, dim))
    if not (np.all(np.isfinite(mean)) and np.all(std > 0) and np.all(np.isfinite(std))):
        raise ConversionError("%s statistics must be finite with std > 0" % what)
    return mean, std, True


def convert(args):
    """Returns (tensors, metadata, mapping lines) of the clam run-time policy."""
    psd = load_state_dict(args.policy, args.policy_key, args.unsafe_pickle)
    dsd = psd if args.decoder is None and args.decoder_key is None else load_state_dict(args.decoder or args.policy, args.decoder_key, args.unsafe_pickle)
    pchain, ppaper = linear_chain(psd, find_prefix(psd, args.policy_prefix, "latent_policy."), "latent policy", args.policy)
    dchain, dpaper = linear_chain(dsd, find_prefix(dsd, args.decoder_prefix, "action_decoder."), "action decoder", args.decoder or args.policy)
    pol = clam_layers(pchain, ppaper, args.embedding_activation, "policy.")
    dec = clam_layers(dchain, dpaper, args.embedding_activation, "decoder.")
    if args.gaussian_policy:
        keep_mean_half(pol, "policy")
    if args.gaussian_decoder:
        keep_mean_half(dec, "decoder")
    obs_dim, latent, act_dim = pol[0][1].shape[1], pol[-1][1].shape[0], dec[-1][1].shape[0]
    if dec[0][1].shape[1] != latent:
        raise ConversionError("the latent policy gives %d values, the action decoder takes %d%s" % (
            latent, dec[0][1].shape[1], " (a Gaussian policy? --gaussian-policy keeps the mean)" if latent == 2 * dec[0][1].shape[1] else ""))
    om, os_, _ = stats(args.obs_mean, args.obs_std, obs_dim, "obs")
    am, as_, normalize_actions = stats(args.action_mean, args.action_std, act_dim, "action")

    meta = {"kind": "clam-runtime-policy", "obs_dim": obs_dim, "act_dim": act_dim, "latent_dim": latent, "chunk": 1,
            "open_loop_chunk": 0, "normalize_actions": int(normalize_actions), "has_decoder": 1}
    tensors, columns, mapping = {}, [], []
    for net, layers, out in (("policy", pol, "none"), ("decoder", dec, "tanh" if args.tanh_actions else "none")):
        meta.update({net + ".config.type": "mlp/leaky_relu", net + ".config.in": layers[0][1].shape[1],
                     net + ".config.hidden": ",".join(str(w.shape[0]) for _, w, _, _ in layers[:-1]),
                     net + ".config.out": layers[-1][1].shape[0], net + ".config.output": out,
                     net + ".config.negative_slope": repr(args.negative_slope)})
        for name, w, b, src in layers:
            tensors[name + ".weight"] = w.astype(np.float32)
            tensors[name + ".bias"] = b.astype(np.float32)
            columns.append(name + ".bias")
            mapping.append("  %-44s -> %s.{weight,bias}  (%d -> %d)" % (src + ".{weight,bias}", name, w.shape[1], w.shape[0]))
    for name, mean, std in (("obs_norm", om, os_), ("act_norm", am, as_)):
        tensors[name + ".mean"] = mean.astype(np.float32)
        tensors[name + ".std"] = std.astype(np.float32)
    meta["clam.column_vectors"] = json.dumps(sorted(columns))
    return tensors, {k: str(v) for k, v in meta.items()}, mapping


def find_clam_ckpt(given):
    exe = given or shutil.which("clam-ckpt")
    if not exe or not os.access(exe, os.X_OK):
        raise ConversionError("writing a .ckpt needs the clam-ckpt tool: pass --clam-ckpt PATH (it is built as "
                              "build/examples/cli/clam-ckpt), or write --out FILE.safetensors")
    return exe


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="See the module docstring and docs/weights.md for the layouts and the name mapping.")
    ap.add_argument("--policy", required=True, help="state_dict of the latent policy (or of a CLAMPolicy holding both networks)")
    ap.add_argument("--decoder", help="state_dict of the action decoder (default: the --policy file)")
    ap.add_argument("--policy-key", help="entry of the --policy file that holds the state_dict")
    ap.add_argument("--decoder-key", help="entry of the --decoder file that holds the state_dict (e.g. action_decoder)")
    ap.add_argument("--policy-prefix", help="name prefix of the policy's tensors (default: latent_policy. if present, else none)")
    ap.add_argument("--decoder-prefix", help="name prefix of the decoder's tensors (default: action_decoder. if present, else none)")
    ap.add_argument("--embedding-activation", action="store_true", help="LeakyReLU follows input_embedding (clam's layout): no folding")
    ap.add_argument("--negative-slope", type=float, default=0.2, help="LeakyReLU slope (default 0.2, the paper's)")
    ap.add_argument("--tanh-actions", action="store_true", help="the decoder ends in Tanh (bounded actions)")
    ap.add_argument("--gaussian-policy", action="store_true", help="the policy outputs [mean, log-variance]: keep the mean")
    ap.add_argument("--gaussian-decoder", action="store_true", help="the decoder outputs [mean, log-variance]: keep the mean")
    ap.add_argument("--obs-mean", help=".npy: observation mean the model was trained with (o - mean) / std")
    ap.add_argument("--obs-std", help=".npy: observation standard deviation")
    ap.add_argument("--action-mean", help=".npy: the model's actions are (a - mean) / std")
    ap.add_argument("--action-std", help=".npy: action standard deviation")
    ap.add_argument("--unsafe-pickle", action="store_true", help="allow arbitrary pickled objects in .pt files (trusted files only)")
    ap.add_argument("--clam-ckpt", help="the clam-ckpt tool (needed for a .ckpt output; default: from PATH)")
    ap.add_argument("--out", required=True, help="policy.ckpt (clam checkpoint) or policy.safetensors")
    args = ap.parse_args(argv)
    try:
        tensors, meta, mapping = convert(args)
        print("torch_to_clam: PyTorch -> clam names\n" + "\n".join(mapping))
        if args.out.endswith(".safetensors"):
            write_safetensors(args.out, tensors, meta)
        else:
            exe = find_clam_ckpt(args.clam_ckpt)
            with tempfile.TemporaryDirectory() as tmp:
                st = os.path.join(tmp, "policy.safetensors")
                write_safetensors(st, tensors, meta)
                r = subprocess.run([exe, "import-safetensors", st, args.out], capture_output=True, text=True)
                if r.returncode != 0:
                    raise ConversionError("clam-ckpt import-safetensors failed: " + r.stderr.strip())
        print("torch_to_clam: wrote %s (obs %s -> latent %s -> act %s)" % (args.out, meta["obs_dim"], meta["latent_dim"], meta["act_dim"]))
        return 0
    except (ConversionError, OSError, ValueError, KeyError) as e:
        print("torch_to_clam: error: %s" % e, file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
