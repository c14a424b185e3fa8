#!/usr/bin/env python3
"""The DLE-PVT transformer in PyTorch eager, for speed comparison with the burn trainer.

Same architecture as host-trainer/src/model/network.rs (token embedding summed from two tables
and four linear projections, 4 post-LayerNorm encoder blocks, 2 post-LayerNorm decoder blocks
with cross-attention, MLP head 32 -> 64 -> 2; about 91k parameters), Laplace loss, AdamW.
Trains on random full windows (100 valid tokens) and prints training tokens/s.

    python3 bench/torch_reference.py --threads 2 --batch 64 --steps 30
"""
import argparse
import time

import torch
from torch import nn


class Attention(nn.Module):
    def __init__(self, d, heads):
        super().__init__()
        self.q, self.k, self.v, self.o = (nn.Linear(d, d) for _ in range(4))
        self.h = heads

    def forward(self, x, mem, valid):
        b, n, d = x.shape
        m, h, dh = mem.shape[1], self.h, d // self.h
        split = lambda t, L: t.view(b, L, h, dh).transpose(1, 2)
        q, k, v = split(self.q(x), n), split(self.k(mem), m), split(self.v(mem), m)
        s = q @ k.transpose(2, 3) / dh ** 0.5
        s = s.masked_fill(~valid.view(b, 1, 1, m), -1e9)
        out = (s.softmax(-1) @ v).transpose(1, 2).reshape(b, n, d)
        return self.o(out)


class FF(nn.Module):
    def __init__(self, d, ff, p):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d, ff), nn.ReLU(), nn.Dropout(p), nn.Linear(ff, d))

    def forward(self, x):
        return self.net(x)


class Enc(nn.Module):
    def __init__(self, d, h, ff, p):
        super().__init__()
        self.a, self.n1, self.f, self.n2, self.drop = Attention(d, h), nn.LayerNorm(d), FF(d, ff, p), nn.LayerNorm(d), nn.Dropout(p)

    def forward(self, x, valid):
        x = self.n1(x + self.drop(self.a(x, x, valid)))
        return self.n2(x + self.drop(self.f(x)))


class Dec(nn.Module):
    def __init__(self, d, h, ff, p):
        super().__init__()
        self.s, self.n1, self.c, self.n2 = Attention(d, h), nn.LayerNorm(d), Attention(d, h), nn.LayerNorm(d)
        self.f, self.n3, self.drop = FF(d, ff, p), nn.LayerNorm(d), nn.Dropout(p)

    def forward(self, x, mem, valid):
        x = self.n1(x + self.drop(self.s(x, x, valid)))
        x = self.n2(x + self.drop(self.c(x, mem, valid)))
        return self.n3(x + self.drop(self.f(x)))


class Model(nn.Module):
    def __init__(self, d=32, h=4, ff=128, enc=4, dec=2, hidden=64, p=0.1):
        super().__init__()
        self.const, self.sat = nn.Embedding(4, d), nn.Embedding(100, d)
        self.time, self.vel, self.ang, self.mp = nn.Linear(1, d), nn.Linear(3, d), nn.Linear(4, d), nn.Linear(5, d)
        self.mask = nn.Parameter(torch.randn(d))
        self.enc = nn.ModuleList(Enc(d, h, ff, p) for _ in range(enc))
        self.dec = nn.ModuleList(Dec(d, h, ff, p) for _ in range(dec))
        self.head = nn.Sequential(nn.Linear(d, hidden), nn.ReLU(), nn.Linear(hidden, 2))

    def forward(self, c, s, t, v, a, mp, valid):
        e = self.const(c) + self.sat(s) + self.time(t) + self.vel(v) + self.ang(a) + self.mp(mp)
        x = e
        for blk in self.enc:
            x = blk(x, valid)
        y = e
        for blk in self.dec:
            y = blk(y, x, valid)
        return self.head(y)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--inference", action="store_true",
                    help="time inference instead: eval mode, no grad, one full window at a time, --steps x 16 windows")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = Model()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-4, weight_decay=0.01)
    b, n = args.batch, 100
    c, s = torch.randint(0, 4, (b, n)), torch.randint(0, 100, (b, n))
    t, v, a, mp = torch.randn(b, n, 1), torch.randn(b, n, 3), torch.randn(b, n, 4), torch.randn(b, n, 5)
    valid, target = torch.ones(b, n, dtype=torch.bool), torch.randn(b, n)

    if args.inference:
        model.eval()
        one = [x[:1] for x in (c, s, t, v, a, mp, valid)]
        with torch.no_grad():
            for _ in range(10):
                model(*one)
            n = args.steps * 16
            start = time.perf_counter()
            for _ in range(n):
                model(*one)
            elapsed = time.perf_counter() - start
        print(f"pytorch {torch.__version__} eager inference, {args.threads} threads, full 100-token windows: {n / elapsed:.1f} windows/s")
        return

    def step():
        out = model(c, s, t, v, a, mp, valid)
        loss = ((target - out[..., 0]).abs() / out[..., 1].exp() + out[..., 1]).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    for _ in range(3):
        step()
    start = time.perf_counter()
    for _ in range(args.steps):
        step()
    elapsed = time.perf_counter() - start
    params = sum(p.numel() for p in model.parameters())
    print(f"pytorch {torch.__version__} eager, {args.threads} threads, {params} parameters, batch {b} x {n}: "
          f"{args.steps * b * n / elapsed:.0f} tokens/s")


if __name__ == "__main__":
    main()
