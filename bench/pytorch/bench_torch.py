#!/usr/bin/python3
"""PyTorch side of the clam speed benchmarks (CPU, float32).

The case names, shapes and what is timed are defined in bench/CASES.md; the
C++ Google Benchmark cases use the same names so the two can be joined.

    /usr/bin/python3 bench/pytorch/bench_torch.py --threads 1 --out torch_t1.csv
    /usr/bin/python3 bench/pytorch/bench_torch.py --threads 1 2 --out torch.csv

--threads N sets torch.set_num_threads(N) AND the OpenBLAS thread count
(openblas_set_num_threads via ctypes): Debian's torch calls the system BLAS
(libopenblas0-pthread), whose pthread pool torch.set_num_threads does not touch.
The script honours the environment it is started with (OPENBLAS_CORETYPE,
OPENBLAS_L2_SIZE, OMP_*, MALLOC_*); the one default it adds is
OMP_WAIT_POLICY=PASSIVE when that is unset (idle spinning OpenMP workers
starve OpenBLAS's threads). It prints the relevant variables and the OpenBLAS
kernel that was picked.

By default the script calls glibc mallopt() so freed memory stays in the heap
(--default-malloc turns that off): with stock glibc settings every new multi-MB
temporary is a fresh mmap that page-faults on first touch, which made the
optimizer-heavy train steps up to 3x slower on the development VM. Giving the
C++ benchmarks MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=1073741824
MALLOC_TOP_PAD_=268435456 in their environment puts them on the same footing.

Output: CSV ``case,threads,median_us,p99_us`` to --out, a table to stdout.
Timing: warm-up, then one time.perf_counter() sample per call (per pair of
steps for mlp_clam_train_step, divided by 2), gc disabled while timing.
"""
import argparse
import copy
import ctypes
import gc
import os
import platform
import re
import statistics
import sys
import time

# libgomp reads this when torch loads it. With the default (active spinning) the
# idle OpenMP workers spin on the cores that OpenBLAS's own pthreads need, and
# --threads 2 ran up to 20x slower on a 2-core machine. An explicit setting in the
# environment wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch
import torch.nn as nn
import torch.nn.functional as F

DT = torch.float32


# ----------------------------------------------------------------------------- BLAS
def find_openblas():
    """Return (path, ctypes lib) of the OpenBLAS actually mapped into this process."""
    torch.mm(torch.ones(4, 4), torch.ones(4, 4))  # make sure BLAS is loaded
    paths = set()
    with open("/proc/self/maps") as fh:
        for line in fh:
            p = line.split()[-1]
            if "blas" in p or "lapack" in p:
                paths.add(p)
    for p in sorted(paths):
        if "libopenblas" in os.path.basename(p):
            lib = ctypes.CDLL(p)
            lib.openblas_get_config.restype = ctypes.c_char_p
            lib.openblas_get_corename.restype = ctypes.c_char_p
            return p, lib, sorted(paths)
    return None, None, sorted(paths)


OPENBLAS_PATH, OPENBLAS, BLAS_LIBS = find_openblas()


def tune_malloc():
    """glibc mallopt: keep freed memory in the heap instead of returning it to the OS.

    Same effect as starting with MALLOC_MMAP_THRESHOLD_=33554432
    MALLOC_TRIM_THRESHOLD_=1073741824 MALLOC_TOP_PAD_=268435456. Without it,
    every new multi-MB temporary (optimizer sqrt/div, activations) is a fresh
    mmap and page-faults on first touch, which is slow in this VM."""
    libc = ctypes.CDLL("libc.so.6")
    M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
    ok = (libc.mallopt(M_MMAP_THRESHOLD, 32 * 1024 * 1024)
          and libc.mallopt(M_TRIM_THRESHOLD, 1024 * 1024 * 1024)
          and libc.mallopt(M_TOP_PAD, 256 * 1024 * 1024))
    return bool(ok)


def set_threads(n):
    torch.set_num_threads(n)
    if OPENBLAS is not None:
        OPENBLAS.openblas_set_num_threads(n)


def print_config():
    print("=" * 78)
    print(f"python {platform.python_version()}  torch {torch.__version__}  "
          f"machine {platform.machine()}  cpus {os.cpu_count()}")
    print("--- torch.__config__.show() ---")
    print(torch.__config__.show().strip())
    print("--- torch.__config__.parallel_info() ---")
    print(torch.__config__.parallel_info().strip())
    print("--- BLAS actually loaded (from /proc/self/maps) ---")
    for p in BLAS_LIBS:
        print("  " + p)
    if OPENBLAS is not None:
        print(f"  openblas config: {OPENBLAS.openblas_get_config().decode()}")
        print(f"  openblas core:   {OPENBLAS.openblas_get_corename().decode()}  "
              f"threads {OPENBLAS.openblas_get_num_threads()}")
    else:
        print("  (no libopenblas mapped)")
    for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OPENBLAS_NUM_THREADS",
              "OPENBLAS_THREAD_TIMEOUT", "OMP_WAIT_POLICY", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "GOMP_CPU_AFFINITY", "OMP_PROC_BIND",
              "MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_", "LD_PRELOAD"):
        print(f"  {k}={os.environ.get(k, '<unset>')}")
    print("=" * 78)


# ----------------------------------------------------------------------------- timing
def measure(fn, min_time, warmup_time, min_samples=20, max_samples=100000, div=1):
    """Call fn repeatedly; return per-call times in microseconds (each divided by div)."""
    t_end = time.perf_counter() + warmup_time
    n = 0
    while n < 3 or time.perf_counter() < t_end:
        fn()
        n += 1
    samples = []
    pc = time.perf_counter
    gc_was = gc.isenabled()
    gc.disable()
    try:
        t_stop = pc() + min_time
        while len(samples) < min_samples or (pc() < t_stop and len(samples) < max_samples):
            t0 = pc()
            fn()
            samples.append((pc() - t0) * 1e6 / div)
    finally:
        if gc_was:
            gc.enable()
    return samples


def p99(samples):
    s = sorted(samples)
    return s[min(len(s) - 1, int(round(0.99 * (len(s) - 1))))]


def matmul_gflops(n=1024, min_time=1.0):
    a = torch.randn(n, n, dtype=DT)
    b = torch.randn(n, n, dtype=DT)
    c = torch.empty(n, n, dtype=DT)
    s = measure(lambda: torch.mm(a, b, out=c), min_time, 0.3, min_samples=10)
    med = statistics.median(s)
    return 2.0 * n ** 3 / (med * 1e-6) / 1e9, med, p99(s)


# ----------------------------------------------------------------------------- models
def mlp(sizes, act=lambda: nn.LeakyReLU(0.2), out_act=None):
    """Linear layers sizes[0]->sizes[1]->...->sizes[-1], act between them (not after the last)."""
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(act())
    if out_act is not None:
        layers.append(out_act())
    return nn.Sequential(*layers)


OBS, ACT, LAT = 17, 6, 16


def make_idm(h=1024):       # [o_{t-1}, o_t, o_{t+1}] -> z
    return mlp([3 * OBS, h, h, LAT])


def make_fdm(h=1024):       # [o_{t-1}, o_t, z] -> o_{t+1}
    return mlp([2 * OBS + LAT, h, h, OBS])


def make_decoder(emb=512, h=1024):   # z -> Linear(16, emb) -> MLP [h, h, h] -> 6, tanh
    return nn.Sequential(nn.Linear(LAT, emb), mlp([emb, h, h, h, ACT], out_act=nn.Tanh))


def make_policy(emb=512, h=1024):    # o_t -> Linear(17, emb) -> MLP [h, h] -> 16
    return nn.Sequential(nn.Linear(OBS, emb), mlp([emb, h, h, LAT]))


# ----------------------------------------------------------------------------- cases
def case_linear_fwd():
    m = nn.Linear(1024, 1024)
    x = torch.randn(128, 1024)

    def fn():
        with torch.no_grad():
            m(x)
    return fn


def case_fwd_bwd(m, x):
    x = x.requires_grad_(True)
    params = list(m.parameters())
    with torch.no_grad():
        gy = torch.randn_like(m(x))

    def fn():
        for p in params:
            p.grad = None
        x.grad = None
        y = m(x)
        y.backward(gy)
    return fn


def case_mha_fwd_bwd(L):
    m = nn.MultiheadAttention(256, 4, dropout=0.0, batch_first=True)
    x = torch.randn(8, L, 256, requires_grad=True)
    params = list(m.parameters())
    gy = torch.randn(8, L, 256)

    def fn():
        for p in params:
            p.grad = None
        x.grad = None
        y = m(x, x, x, need_weights=False)[0]
        y.backward(gy)
    return fn


def case_conv2d_fwd_bwd():
    """Conv2d(16, 32, 3, padding=1) on x (32, 16, 32, 32). PyTorch's faster memory format counts:
    the case runs NCHW and channels_last once each and keeps the faster (see pick_faster)."""
    def make(channels_last):
        m = nn.Conv2d(16, 32, 3, padding=1)
        x = torch.randn(32, 16, 32, 32)
        if channels_last:
            m = m.to(memory_format=torch.channels_last)
            x = x.contiguous(memory_format=torch.channels_last)
        return case_fwd_bwd(m, x)
    return pick_faster([make(False), make(True)])


def pick_faster(fns, trials=5):
    """The faster of equivalent implementations, by the best of a few timed calls each."""
    def best(fn):
        fn()
        t = []
        for _ in range(trials):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
        return min(t)
    return min(fns, key=best)


class SpaceTimeBlock(nn.Module):
    """Spatial attention (per frame), temporal attention (per token position), feed-forward; each
    with skip, dropout and LayerNorm (post-norm), as clam's SpaceTimeBlock. x (B, T, S, D)."""

    def __init__(self, d, heads, ff, dropout=0.0):
        super().__init__()
        self.spatial_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.temporal_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.linear1, self.linear2 = nn.Linear(d, ff), nn.Linear(ff, d)
        self.drop = nn.Dropout(dropout)

    def forward(self, x):
        B, T, S, D = x.shape
        h = x.reshape(B * T, S, D)
        h = self.norm1(h + self.drop(self.spatial_attn(h, h, h, need_weights=False)[0]))
        h = h.reshape(B, T, S, D).transpose(1, 2).reshape(B * S, T, D)
        h = self.norm2(h + self.drop(self.temporal_attn(h, h, h, need_weights=False)[0]))
        h = h.reshape(B, S, T, D).transpose(1, 2)
        return self.norm3(h + self.drop(self.linear2(self.drop(F.gelu(self.linear1(h))))))


def case_st_block_fwd_bwd(d, ff):
    m = SpaceTimeBlock(d, 4, ff)
    m.train()
    return case_fwd_bwd(m, torch.randn(16, 3, 17, d))


# ---- ST-ViViT-CLAM (clam's models/st_vivit_*.hpp; bench/CASES.md, "vivit_clam_train_step_*")
def patchify(x, P):
    """(N, H, W, C) -> (N, (H/P)*(W/P), P*P*C): raster order of patches, (row, col, channel) inside."""
    N, H, W, C = x.shape
    return x.reshape(N, H // P, P, W // P, P, C).permute(0, 1, 3, 2, 4, 5).reshape(N, (H // P) * (W // P), P * P * C)


def unpatchify(p, H, W, C, P):
    N = p.shape[0]
    return p.reshape(N, H // P, W // P, P, P, C).permute(0, 1, 3, 2, 4, 5).reshape(N, H, W, C)


class SpaceTimeDecoderBlock(nn.Module):
    """Spatial attention, causal temporal attention, cross-attention to a memory, feed-forward;
    each with skip, dropout and post-norm LayerNorm (clam's SpaceTimeDecoderBlock). x (B, T, S, D)."""

    def __init__(self, d, heads, ff, dropout=0.0):
        super().__init__()
        self.spatial_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.temporal_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.norm1, self.norm2, self.norm3, self.norm4 = (nn.LayerNorm(d) for _ in range(4))
        self.linear1, self.linear2 = nn.Linear(d, ff), nn.Linear(ff, d)
        self.drop = nn.Dropout(dropout)

    def forward(self, x, mem):  # mem (B, M, D)
        B, T, S, D = x.shape
        h = x.reshape(B * T, S, D)
        h = self.norm1(h + self.drop(self.spatial_attn(h, h, h, need_weights=False)[0]))
        h = h.reshape(B, T, S, D).transpose(1, 2).reshape(B * S, T, D)
        causal = torch.triu(torch.ones(T, T, dtype=torch.bool), 1)  # True = excluded (score -inf)
        h = self.norm2(h + self.drop(self.temporal_attn(h, h, h, attn_mask=causal, need_weights=False)[0]))
        h = h.reshape(B, S, T, D).transpose(1, 2).reshape(B, T * S, D)
        h = self.norm3(h + self.drop(self.cross_attn(h, mem, mem, need_weights=False)[0]))
        h = self.norm4(h + self.drop(self.linear2(self.drop(F.gelu(self.linear1(h))))))
        return h.reshape(B, T, S, D)


class VivitIdm(nn.Module):
    """Window (B, T, H, W, C) -> patch tokens + a CLS token per frame + learned positions ->
    space-time blocks -> Linear(CLS of the last frame) -> z."""

    def __init__(self, d, heads, ff, layers, frames, latent, dropout, P=16, H=64, C=3):
        super().__init__()
        self.P, self.np = P, (H // P) ** 2
        self.proj = nn.Linear(P * P * C, d)
        self.cls_token = nn.Parameter(torch.randn(d) * 0.02)
        self.pos_embedding = nn.Parameter(torch.randn(frames, self.np + 1, d) * 0.02)
        self.blocks = nn.ModuleList(SpaceTimeBlock(d, heads, ff, dropout) for _ in range(layers))
        self.head = nn.Linear(d, latent)

    def forward(self, w):
        B, T, H, W, C = w.shape
        t = self.proj(patchify(w.reshape(B * T, H, W, C), self.P)).reshape(B, T, self.np, -1)
        t = torch.cat([t, self.cls_token.expand(B, T, 1, -1)], 2) + self.pos_embedding
        for b in self.blocks:
            t = b(t)
        return self.head(t[:, -1, -1])


class VivitFdm(nn.Module):
    """Context frames (B, Tc, H, W, C) and z -> patch tokens + learned positions -> decoder
    blocks cross-attending to Linear(z) -> the last frame's tokens -> patch un-embedding -> o_{t+1}."""

    def __init__(self, d, heads, ff, layers, frames, latent, dropout, P=16, H=64, C=3):
        super().__init__()
        self.P, self.np, self.shape = P, (H // P) ** 2, (H, H, C)
        self.proj = nn.Linear(P * P * C, d)
        self.pos_embedding = nn.Parameter(torch.randn(frames, self.np, d) * 0.02)
        self.latent_embed = nn.Linear(latent, d)
        self.blocks = nn.ModuleList(SpaceTimeDecoderBlock(d, heads, ff, dropout) for _ in range(layers))
        self.head = nn.Linear(d, P * P * C)

    def forward(self, ctx, z):
        B, T, H, W, C = ctx.shape
        t = self.proj(patchify(ctx.reshape(B * T, H, W, C), self.P)).reshape(B, T, self.np, -1) + self.pos_embedding
        mem = self.latent_embed(z).unsqueeze(1)
        for b in self.blocks:
            t = b(t, mem)
        return unpatchify(self.head(t[:, -1]), H, W, C, self.P)


def case_vivit_clam_train_step(paper):
    """A pair of stage-1 steps as case_mlp_clam_train_step, on uint8 64x64x3 windows of 3 frames
    converted to [0, 1] floats every step; decoder loss weight 0.01 (images)."""
    if paper:
        d, heads, ff, layers, latent, dropout, emb, hid, B = 256, 4, 2048, 3, 16, 0.1, 512, [1024, 1024, 1024], 16
    else:
        d, heads, ff, layers, latent, dropout, emb, hid, B = 64, 4, 128, 2, 8, 0.0, 128, [128, 128], 32
    A = 4
    idm = VivitIdm(d, heads, ff, layers, 3, latent, dropout)
    fdm = VivitFdm(d, heads, ff, layers, 2, latent, dropout)
    dec = mlp([latent, emb] + hid + [A], out_act=nn.Tanh)  # clam's Mlp: LeakyReLU after every hidden layer
    idm.train()
    fdm.train()
    lam_params = list(idm.parameters()) + list(fdm.parameters())
    dec_params = list(dec.parameters())
    lam_opt = torch.optim.AdamW(lam_params, lr=3e-4, weight_decay=1e-3)
    dec_opt = torch.optim.AdamW(dec_params, lr=1e-3, weight_decay=0.01)
    win_u = torch.randint(0, 256, (B, 3, 64, 64, 3), dtype=torch.uint8)
    win_l = torch.randint(0, 256, (B, 3, 64, 64, 3), dtype=torch.uint8)
    a_l = torch.rand(B, A) * 2 - 1

    def recon_step():
        w = win_u.to(DT) / 255
        lam_opt.zero_grad(set_to_none=True)
        z = idm(w)
        loss = F.mse_loss(fdm(w[:, :2], z), w[:, 2])
        loss.backward()
        torch.nn.utils.clip_grad_norm_(lam_params, 1.0)
        lam_opt.step()

    def decoder_step():
        w = win_l.to(DT) / 255
        lam_opt.zero_grad(set_to_none=True)
        dec_opt.zero_grad(set_to_none=True)
        loss = 0.01 * F.mse_loss(dec(idm(w)), a_l)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(dec_params, 1.0)
        torch.nn.utils.clip_grad_norm_(lam_params, 1.0)  # FDM grads are None -> ignored
        dec_opt.step()
        lam_opt.step()

    def pair():
        recon_step()
        recon_step()
        decoder_step()
    return pair


def case_encoder_layer_train_step():
    m = nn.TransformerEncoderLayer(256, 4, 2048, dropout=0.1, activation="gelu",
                                   batch_first=True, norm_first=False)
    m.train()
    opt = torch.optim.AdamW(m.parameters(), lr=1e-4, weight_decay=0.01)
    x = torch.randn(8, 16, 256)
    target = torch.randn(8, 16, 256)

    def fn():
        opt.zero_grad(set_to_none=True)
        loss = F.mse_loss(m(x), target)
        loss.backward()
        opt.step()
    return fn


def case_mlp_clam_train_step():
    idm, fdm, dec = make_idm(), make_fdm(), make_decoder()
    lam_params = list(idm.parameters()) + list(fdm.parameters())
    dec_params = list(dec.parameters())
    lam_opt = torch.optim.AdamW(lam_params, lr=3e-4, weight_decay=1e-3)
    dec_opt = torch.optim.AdamW(dec_params, lr=1e-3, weight_decay=0.01)
    B = 128
    win_u = torch.randn(B, 3, OBS)   # unlabelled windows o_{t-1}, o_t, o_{t+1}
    win_l = torch.randn(B, 3, OBS)   # labelled windows
    a_l = torch.rand(B, ACT) * 2 - 1  # actions in [-1, 1]

    def recon_step():
        o_prev, o_t, o_next = win_u[:, 0], win_u[:, 1], win_u[:, 2]
        lam_opt.zero_grad(set_to_none=True)
        z = idm(torch.cat([o_prev, o_t, o_next], dim=-1))
        o_hat = fdm(torch.cat([o_prev, o_t, z], dim=-1))
        loss = F.mse_loss(o_hat, o_next)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(lam_params, 1.0)
        lam_opt.step()

    def decoder_step():
        lam_opt.zero_grad(set_to_none=True)
        dec_opt.zero_grad(set_to_none=True)
        z = idm(win_l.reshape(B, 3 * OBS))
        loss = F.mse_loss(dec(z), a_l)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(dec_params, 1.0)
        torch.nn.utils.clip_grad_norm_(lam_params, 1.0)  # FDM grads are None -> ignored
        dec_opt.step()
        lam_opt.step()                                   # updates IDM only (FDM has no grad)

    def pair():
        recon_step()                 # step 2k+1: plain
        recon_step()                 # step 2k+2: plain part ...
        decoder_step()               # ... plus the labelled decoder/IDM update
    return pair


def case_latent_policy_train_step():
    pol = make_policy()
    opt = torch.optim.AdamW(pol.parameters(), lr=3e-4, weight_decay=1e-3)
    o = torch.randn(128, OBS)
    z = torch.randn(128, LAT)

    def fn():
        opt.zero_grad(set_to_none=True)
        loss = F.mse_loss(pol(o), z)
        loss.backward()
        opt.step()
    return fn


def case_act(paper):
    if paper:
        pol, dec = make_policy(512, 1024), make_decoder(512, 1024)
    else:
        pol, dec = make_policy(256, 256), make_decoder(256, 256)
    pol.eval()
    dec.eval()
    mean = torch.randn(1, OBS)
    std = torch.rand(1, OBS) + 0.5
    obs = torch.randn(1, OBS)

    def fn():
        with torch.inference_mode():
            z = pol((obs - mean) / std)
            return dec(z)
    return fn


def case_act_image():
    """act_image_64: the image ACT policy of bench_image_act.py (clam's RuntimePolicy<ImageActPolicy>
    at its defaults) on a (1, 64, 64, 3) uint8 frame; NCHW or channels_last, whichever is faster."""
    from bench_image_act import ImageActPolicy  # same directory
    model = ImageActPolicy().eval()
    frame = torch.randint(0, 256, (1, 64, 64, 3), dtype=torch.uint8)

    def make(channels_last):
        # Module.to() converts in place: the channels_last variant gets its own copy.
        m = copy.deepcopy(model).to(memory_format=torch.channels_last) if channels_last else model

        def fn():
            with torch.inference_mode():
                return m(frame, channels_last)
        return fn
    return pick_faster([make(False), make(True)])


# name -> (factory, divisor of each timed sample: calls per sample)
CASES = {
    "linear_fwd": (case_linear_fwd, 1),
    "linear_fwd_bwd": (lambda: case_fwd_bwd(nn.Linear(1024, 1024), torch.randn(128, 1024)), 1),
    "layernorm_fwd_bwd": (lambda: case_fwd_bwd(nn.LayerNorm(1024), torch.randn(128, 1024)), 1),
    "layernorm_d256_fwd_bwd": (lambda: case_fwd_bwd(nn.LayerNorm(256), torch.randn(128 * 16, 256)), 1),
    "mha_fwd_bwd_L16": (lambda: case_mha_fwd_bwd(16), 1),
    "mha_fwd_bwd_L64": (lambda: case_mha_fwd_bwd(64), 1),
    "conv2d_fwd_bwd": (case_conv2d_fwd_bwd, 1),
    "st_block_fwd_bwd_small": (lambda: case_st_block_fwd_bwd(128, 512), 1),
    "st_block_fwd_bwd_paper": (lambda: case_st_block_fwd_bwd(256, 2048), 1),
    "encoder_layer_train_step": (case_encoder_layer_train_step, 1),
    "mlp_clam_train_step": (case_mlp_clam_train_step, 2),
    "vivit_clam_train_step_small": (lambda: case_vivit_clam_train_step(False), 2),
    "vivit_clam_train_step_paper": (lambda: case_vivit_clam_train_step(True), 2),
    "latent_policy_train_step": (case_latent_policy_train_step, 1),
    "act_paper": (lambda: case_act(True), 1),
    "act_controller": (lambda: case_act(False), 1),
    "act_image_64": (case_act_image, 1),
}


# Slow cases (a sample takes seconds) get fewer samples than the default 20.
FEW_SAMPLES = {"vivit_clam_train_step_small": 10, "vivit_clam_train_step_paper": 5}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, nargs="+", default=[1],
                    help="thread counts to run (torch + OpenBLAS), e.g. --threads 1 2")
    ap.add_argument("--out", default=None, help="CSV output file (case,threads,median_us,p99_us)")
    ap.add_argument("--cases", nargs="+", default=None, help="subset of case names")
    ap.add_argument("--filter", default=None, help="only the cases whose name matches this regular expression")
    ap.add_argument("--min-time", type=float, default=2.0, help="seconds of timed calls per case")
    ap.add_argument("--act-min-time", type=float, default=3.0, help="seconds of timed calls per act case")
    ap.add_argument("--default-malloc", action="store_true",
                    help="leave glibc malloc as configured by the environment; by default the "
                         "script calls mallopt() so freed memory stays in the heap (see tune_malloc)")
    ap.add_argument("--warmup", type=float, default=0.5, help="seconds of warm-up per case")
    args = ap.parse_args()

    names = args.cases or list(CASES)
    if args.filter:
        names = [n for n in names if re.search(args.filter, n)]
    for n in names:
        if n not in CASES:
            sys.exit(f"unknown case {n}; known: {', '.join(CASES)}")

    torch.manual_seed(0)
    torch.set_default_dtype(DT)
    if args.default_malloc:
        print("malloc: glibc defaults / environment (--default-malloc)")
    else:
        print(f"malloc: tuned with mallopt (mmap 32 MiB, trim 1 GiB, top pad 256 MiB): "
              f"{'ok' if tune_malloc() else 'FAILED'}")
    print_config()

    rows = []
    for th in args.threads:
        set_threads(th)
        obt = OPENBLAS.openblas_get_num_threads() if OPENBLAS is not None else "-"
        gf, mm_us, mm_p99 = matmul_gflops()
        print(f"\nthreads={th} (torch {torch.get_num_threads()}, openblas {obt}): "
              f"matmul 1024^3 fp32 {gf:.1f} GFLOP/s ({mm_us:.0f} us)")
        rows.append(("matmul_1024", th, mm_us, mm_p99))
        for n in names:
            factory, div = CASES[n]
            fn = factory()
            is_act = n.startswith("act_")
            s = measure(fn, args.act_min_time if is_act else args.min_time, args.warmup,
                        min_samples=FEW_SAMPLES.get(n, 20), max_samples=200000 if is_act else 100000, div=div)
            med, q99 = statistics.median(s), p99(s)
            rows.append((n, th, med, q99))
            print(f"  {n:28s} median {med:10.1f} us   p99 {q99:10.1f} us   (n={len(s)})", flush=True)
            del fn
            gc.collect()

    print("\n| case | threads | median_us | p99_us |\n|---|---:|---:|---:|")
    for n, th, med, q99 in rows:
        print(f"| {n} | {th} | {med:.1f} | {q99:.1f} |")
    if args.out:
        with open(args.out, "w") as fh:
            fh.write("case,threads,median_us,p99_us\n")
            for n, th, med, q99 in rows:
                fh.write(f"{n},{th},{med:.3f},{q99:.3f}\n")
        print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
