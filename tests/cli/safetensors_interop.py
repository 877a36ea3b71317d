#!/usr/bin/python3
"""safetensors between plain Python and clam, both ways, with no PyTorch and no `safetensors` package.

    safetensors_interop.py CLAM_CKPT WORKDIR CLAM_EXPORTED.safetensors

1. Python writes a run-time policy (a tiny MLP policy and decoder) as safetensors by hand, in
   PyTorch's layout, with its tensors deliberately out of name order in the data buffer and an
   unpadded header; `clam-ckpt import-safetensors` turns it into a clam checkpoint. Python then
   reads clam's own checkpoint format and checks every value landed where clam keeps it
   (matrices column-major, biases as (n, 1) columns). `clam-ckpt export-safetensors` writes it
   back and Python's parser finds exactly the tensors it wrote.
2. Python parses a file clam exported from a trained policy and checks the format's rules
   (8-byte length, JSON without duplicate keys, dtypes, offsets tiling the buffer, string
   metadata) and that the names and shapes chain like PyTorch Linear layers.
3. Malformed files Python writes are refused by clam with an error naming the file.
"""
import json
import random
import struct
import subprocess
import sys
from pathlib import Path

DTYPE_SIZE = {"F32": 4, "F64": 8, "I64": 8, "U8": 1, "U64": 8, "F16": 2, "BF16": 2, "I32": 4, "BOOL": 1}


def fail(msg):
    print("safetensors_interop: FAIL: " + msg, file=sys.stderr)
    sys.exit(1)


def check(cond, msg):
    if not cond:
        fail(msg)


def no_duplicates(pairs):
    keys = [k for k, _ in pairs]
    check(len(keys) == len(set(keys)), "duplicate keys in a JSON object: %r" % keys)
    return dict(pairs)


def parse_safetensors(path):
    """A strict reader: returns (header_length, metadata, {name: (dtype, shape, raw bytes)})."""
    b = Path(path).read_bytes()
    check(len(b) >= 8, "%s: too short" % path)
    (n,) = struct.unpack("<Q", b[:8])
    check(n <= 100_000_000 and 8 + n <= len(b), "%s: bad header length %d" % (path, n))
    text = b[8:8 + n].decode("utf-8")
    check(text.startswith("{"), "%s: header does not start with '{'" % path)
    header = json.loads(text, object_pairs_hook=no_duplicates)
    meta = header.pop("__metadata__", {})
    check(all(isinstance(k, str) and isinstance(v, str) for k, v in meta.items()), "metadata must map strings to strings")
    data = b[8 + n:]
    spans, tensors = [], {}
    for name, e in header.items():
        check(set(e) == {"dtype", "shape", "data_offsets"}, "%s: fields %r" % (name, sorted(e)))
        check(e["dtype"] in DTYPE_SIZE, "%s: dtype %r" % (name, e["dtype"]))
        count = 1
        for d in e["shape"]:
            check(isinstance(d, int) and d >= 0, "%s: shape %r" % (name, e["shape"]))
            count *= d
        begin, end = e["data_offsets"]
        check(0 <= begin <= end <= len(data) and end - begin == count * DTYPE_SIZE[e["dtype"]], "%s: offsets %r" % (name, e["data_offsets"]))
        spans.append((begin, end))
        tensors[name] = (e["dtype"], list(e["shape"]), data[begin:end])
    at = 0
    for begin, end in sorted(spans):
        check(begin == at, "%s: the tensors do not tile the data buffer (hole or overlap at %d)" % (path, at))
        at = end
    check(at == len(data), "%s: trailing bytes after the tensors" % path)
    return n, meta, tensors


def write_safetensors(path, tensors, metadata, order):
    """tensors: {name: (dtype, shape, bytes)}; `order` is the order of the data buffer."""
    header, chunks, off = {"__metadata__": metadata}, [], 0
    for name in order:
        dtype, shape, raw = tensors[name]
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [off, off + len(raw)]}
        chunks.append(raw)
        off += len(raw)
    text = json.dumps(header).encode("utf-8")  # no padding: readers must not require it
    Path(path).write_bytes(struct.pack("<Q", len(text)) + text + b"".join(chunks))


def parse_clam_checkpoint(path):
    """clam's own format (include/clam/io/checkpoint.hpp): returns ({key: value}, {name: (dtype code, shape, bytes)})."""
    b = Path(path).read_bytes()
    check(b[:8] == b"CLAMCKPT", "%s: not a clam checkpoint" % path)
    pos = 8

    def take(fmt):
        nonlocal pos
        v = struct.unpack_from("<" + fmt, b, pos)
        pos += struct.calcsize("<" + fmt)
        return v[0]

    def text():
        nonlocal pos
        n = take("I")
        s = b[pos:pos + n].decode()
        pos += n
        return s

    check(take("I") == 1, "checkpoint format version")
    meta = {}
    for _ in range(take("I")):
        k = text()
        meta[k] = text()
    tensors = {}
    for _ in range(take("I")):
        name = text()
        dtype, rank = take("B"), take("B")
        shape = [take("Q") for _ in range(rank)]
        nbytes = take("Q")
        tensors[name] = (dtype, shape, b[pos:pos + nbytes])
        pos += nbytes
    check(pos == len(b) - 8, "%s: trailing bytes" % path)
    return meta, tensors


def floats(raw):
    return list(struct.unpack("<%df" % (len(raw) // 4), raw))


def f32(values):
    return struct.pack("<%df" % len(values), *values)


def run(args, expect_ok=True):
    p = subprocess.run(args, capture_output=True, text=True)
    if expect_ok and p.returncode != 0:
        fail("%s failed (%d): %s" % (" ".join(args), p.returncode, p.stderr))
    return p


def python_written_policy(clam_ckpt, work):
    rng = random.Random(5)
    obs, hid, lat, act = 3, 4, 2, 2
    layers = {  # name: (rows = out, cols = in) of a PyTorch Linear, C order
        "policy.0": (hid, obs), "policy.2": (lat, hid), "decoder.0": (hid, lat), "decoder.2": (act, hid)}
    values, tensors = {}, {}
    for name, (rows, cols) in layers.items():
        w = [[round(rng.uniform(-1, 1), 3) for _ in range(cols)] for _ in range(rows)]
        bias = [round(rng.uniform(-1, 1), 3) for _ in range(rows)]
        values[name] = (w, bias)
        tensors[name + ".weight"] = ("F32", [rows, cols], f32([x for row in w for x in row]))
        tensors[name + ".bias"] = ("F32", [rows], f32(bias))
    tensors["obs_norm.mean"] = ("F32", [obs], f32([0.5, -0.25, 1.0]))
    tensors["obs_norm.std"] = ("F32", [obs], f32([2.0, 1.0, 0.5]))
    tensors["act_norm.mean"] = ("F32", [act], f32([0.0, 0.0]))
    tensors["act_norm.std"] = ("F32", [act], f32([1.0, 1.0]))
    meta = {"kind": "clam-runtime-policy", "obs_dim": str(obs), "act_dim": str(act), "latent_dim": str(lat), "chunk": "1",
            "open_loop_chunk": "0", "normalize_actions": "1", "has_decoder": "1",
            "clam.column_vectors": json.dumps(sorted(n + ".bias" for n in layers))}
    for net, i, o in (("policy", obs, lat), ("decoder", lat, act)):
        meta.update({net + ".config.type": "mlp/leaky_relu", net + ".config.in": str(i), net + ".config.hidden": str(hid),
                     net + ".config.out": str(o), net + ".config.output": "none", net + ".config.negative_slope": "0.2"})
    src = work / "python.safetensors"
    write_safetensors(src, tensors, meta, order=sorted(tensors, reverse=True))

    ckpt = work / "python.ckpt"
    out = run([clam_ckpt, "import-safetensors", str(src), str(ckpt)]).stdout
    check("loads as RuntimePolicy<MlpNet, MlpNet> (obs 3 -> act 2)" in out, "import did not load the policy: " + out)
    cmeta, ctensors = parse_clam_checkpoint(ckpt)
    check({k: v for k, v in cmeta.items()} == {k: v for k, v in meta.items() if k != "clam.column_vectors"}, "metadata changed on import")
    for name, (rows, cols) in layers.items():
        w, bias = values[name]
        dtype, shape, raw = ctensors[name + ".weight"]
        check(dtype == 1 and shape == [rows, cols], "%s.weight: dtype %d shape %r in clam" % (name, dtype, shape))
        col_major = floats(raw)
        for i in range(rows):
            for j in range(cols):
                check(col_major[j * rows + i] == struct.unpack("<f", struct.pack("<f", w[i][j]))[0],
                      "%s.weight[%d][%d] is not where clam keeps it (column-major)" % (name, i, j))
        dtype, shape, raw = ctensors[name + ".bias"]
        check(shape == [rows, 1] and floats(raw) == floats(f32(bias)), "%s.bias: shape %r in clam" % (name, shape))
    check(ctensors["obs_norm.std"][1] == [obs], "a plain vector stays rank 1")

    back = work / "python_back.safetensors"
    run([clam_ckpt, "export-safetensors", str(ckpt), str(back)])
    n, bmeta, btensors = parse_safetensors(back)
    check(n % 8 == 0, "clam pads its header to 8 bytes")
    check(btensors == tensors, "the exported tensors differ from the ones Python wrote")
    columns = "clam.column_vectors"
    check(json.loads(bmeta.pop(columns)) == json.loads(meta[columns]), "the exported column list differs")
    check(bmeta == {k: v for k, v in meta.items() if k != columns}, "the exported metadata differs from the one Python wrote")


def clam_exported(path):
    n, meta, tensors = parse_safetensors(path)
    check(meta.get("kind") == "clam-runtime-policy", "kind metadata")
    cols = set(json.loads(meta["clam.column_vectors"]))
    for net in ("policy", "decoder"):
        width = int(meta[net + ".config.in"])
        k = 0
        while net + ".%d.weight" % k in tensors:  # nn.Sequential(Linear, LeakyReLU, Linear, ...): Linears at 0, 2, 4, ...
            dtype, shape, _ = tensors[net + ".%d.weight" % k]
            check(dtype == "F32" and len(shape) == 2 and shape[1] == width, "%s.%d.weight: %r %r" % (net, k, dtype, shape))
            check(tensors[net + ".%d.bias" % k][1] == [shape[0]], "%s.%d.bias shape" % (net, k))
            check(net + ".%d.bias" % k in cols, "%s.%d.bias is listed as a column" % (net, k))
            width = shape[0]
            k += 2
        check(k > 2 and width == int(meta[net + ".config.out"]), "%s: the Linear chain ends at %d" % (net, width))
    check(tensors["obs_norm.mean"][1] == [int(meta["obs_dim"])], "obs_norm.mean shape")


def malformed(clam_ckpt, work):
    good = (b'{"w":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}}', b"\0" * 8)
    cases = {
        "past_end.safetensors": (b'{"w":{"dtype":"F32","shape":[2],"data_offsets":[0,12]}}', b"\0" * 8, "lie outside"),
        "duplicate.safetensors": (b'{"w":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"w":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}}',
                                  b"\0" * 8, "duplicate key 'w'"),
        "size.safetensors": (b'{"w":{"dtype":"F64","shape":[2],"data_offsets":[0,8]}}', b"\0" * 8, "needs 16"),
    }
    p = work / "good.safetensors"
    p.write_bytes(struct.pack("<Q", len(good[0])) + good[0] + good[1])
    run([clam_ckpt, "info", str(p)])
    for name, (text, data, why) in cases.items():
        p = work / name
        p.write_bytes(struct.pack("<Q", len(text)) + text + data)
        r = run([clam_ckpt, "info", str(p)], expect_ok=False)
        check(r.returncode == 1 and name in r.stderr and why in r.stderr, "%s: rc %d, %s" % (name, r.returncode, r.stderr))


def main():
    clam_ckpt, work, exported = sys.argv[1], Path(sys.argv[2]), sys.argv[3]
    work.mkdir(parents=True, exist_ok=True)
    python_written_policy(clam_ckpt, work)
    clam_exported(exported)
    malformed(clam_ckpt, work)
    print("safetensors_interop: OK")


if __name__ == "__main__":
    main()
