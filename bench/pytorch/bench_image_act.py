#!/usr/bin/python3
"""PyTorch side of the image act() benchmark (case act_image_64 of bench/CASES.md; bench_torch.py
imports ImageActPolicy from here, so scripts/bench times it beside clam's; CPU, float32).

The model is clam's RuntimePolicy<ImageActPolicy> at its defaults: a (1, 64, 64, 3) uint8 frame
-> float / 255 -> IMPALA CNN (stages of conv 3x3 + max-pool 3/2 + two residual blocks; channels
16, 32, 32) -> relu -> 8x8 tokens of 32 channels -> Linear(32, 512) + 2-D sinusoidal positions
(memory) -> 5 learned queries + 1-D sinusoidal positions -> nn.TransformerDecoder (3 layers,
d 512, 8 heads, ff 2048, relu, post-norm, causal self-attention) -> Linear(512, 6) per query ->
the first step's 6 values. One call under torch.inference_mode(), eval mode, tensor in, tensor
out; NCHW and channels_last are both timed and the faster is kept.

    /usr/bin/python3 bench/pytorch/bench_image_act.py --threads 1 2 [--min-time S]

Prints CSV lines ``act_image_64,threads,median_us,p99_us,median_cpu_us`` (the process CPU time
per call says more than wall time on a shared machine).
"""
import argparse
import gc
import math
import os
import statistics
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
import torch  # noqa: E402
import torch.nn as nn  # noqa: E402
import torch.nn.functional as F  # noqa: E402


def sinusoid(dim, length):
    t = torch.zeros(length, dim)
    for pos in range(length):
        for i in range((dim + 1) // 2):
            a = pos / 10000.0 ** (2.0 * i / dim)
            t[pos, 2 * i] = math.sin(a)
            if 2 * i + 1 < dim:
                t[pos, 2 * i + 1] = math.cos(a)
    return t


def sinusoid_2d(dim, rows, cols):
    ry, rx = sinusoid(dim // 2, rows), sinusoid(dim // 2, cols)
    return torch.stack([torch.cat([ry[p // cols], rx[p % cols]]) for p in range(rows * cols)])


class ResBlock(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.conv0 = nn.Conv2d(c, c, 3, padding=1)
        self.conv1 = nn.Conv2d(c, c, 3, padding=1)

    def forward(self, x):
        return x + self.conv1(F.relu(self.conv0(F.relu(x))))


class Stage(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 3, padding=1)
        self.res = nn.Sequential(ResBlock(cout), ResBlock(cout))

    def forward(self, x):
        return self.res(F.max_pool2d(self.conv(x), 3, stride=2, padding=1))


class ImageActPolicy(nn.Module):
    def __init__(self, k=5, out=6, d=512, heads=8, ff=2048, layers=3):
        super().__init__()
        self.stages = nn.Sequential(Stage(3, 16), Stage(16, 32), Stage(32, 32))
        self.memory_proj = nn.Linear(32, d)
        self.queries = nn.Parameter(0.02 * torch.randn(k, d))
        layer = nn.TransformerDecoderLayer(d, heads, ff, dropout=0.1, activation="relu", batch_first=True)
        self.decoder = nn.TransformerDecoder(layer, layers)
        self.head = nn.Linear(d, out)
        self.register_buffer("mem_pos", sinusoid_2d(d, 8, 8))
        self.register_buffer("query_pos", sinusoid(d, k))
        self.register_buffer("mask", torch.triu(torch.full((k, k), float("-inf")), diagonal=1))
        self.out = out

    def forward(self, frame, channels_last):  # frame (1, 64, 64, 3) uint8
        x = frame.permute(0, 3, 1, 2).float().div_(255.0)
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        x = F.relu(self.stages(x))  # (1, 32, 8, 8)
        tokens = x.flatten(2).transpose(1, 2)  # (1, 64, 32), raster order
        mem = self.memory_proj(tokens) + self.mem_pos
        q = (self.queries + self.query_pos).unsqueeze(0)
        y = self.head(self.decoder(q, mem, tgt_mask=self.mask))  # (1, k, out)
        return y[0, 0]


def time_case(fn, min_time):
    for _ in range(20):
        fn()
    samples, cpu = [], []
    gc.disable()
    t_end = time.perf_counter() + min_time
    while time.perf_counter() < t_end or len(samples) < 50:
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        samples.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    gc.enable()
    samples.sort()
    return statistics.median(samples) * 1e6, samples[int(0.99 * (len(samples) - 1))] * 1e6, statistics.median(cpu) * 1e6


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, nargs="+", default=[1])
    ap.add_argument("--min-time", type=float, default=3.0)
    args = ap.parse_args()
    torch.manual_seed(0)
    model = ImageActPolicy().eval()
    frame = torch.randint(0, 256, (1, 64, 64, 3), dtype=torch.uint8)
    for th in args.threads:
        torch.set_num_threads(th)
        best = None
        for cl in (False, True):
            m = model.to(memory_format=torch.channels_last) if cl else model

            def call():
                with torch.inference_mode():
                    return m(frame, cl)

            med, p99, cpu = time_case(call, args.min_time)
            if best is None or med < best[0]:
                best = (med, p99, cpu)
        print(f"act_image_64,{th},{best[0]:.1f},{best[1]:.1f},{best[2]:.1f}", flush=True)


if __name__ == "__main__":
    main()
