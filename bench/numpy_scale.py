#!/usr/bin/python3
"""The user's alternative to `qmigrate` for the scaling cases of bench/scale_case.py: the same
relation hand-coded in vectorized numpy (npy in; q.npy, lo.npy, hi.npy out, no fsync unless
--fsync, which makes the files durable as qmigrate's commit makes its table).

    /usr/bin/python3 bench/numpy_scale.py SHAPE old.npy OUTDIR [--fsync]

Prints the seconds spent loading, computing and storing.
"""
import os
import sys
import time

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view


def midrange(lo, hi):
    q = (lo + hi) / 2
    overflow = ~np.isfinite(q)
    if overflow.any():
        q[overflow] = lo[overflow] / 2 + hi[overflow] / 2
    return q


def migrate(shape, old):
    actions = old.shape[1]
    if shape == "refine":  # old (a, b | c) -> new (a2 = 2a, 2a+1; b; x: 2 | c)
        q1 = old.reshape(64, -1, actions)
        q = np.repeat(q1, 2, axis=0)                  # a2 -> a2 // 2
        q = np.broadcast_to(q[:, :, None, :], q.shape[:2] + (2, actions))  # x
        q = np.ascontiguousarray(q).reshape(-1, actions)
        return q, q.copy(), q.copy()
    if shape == "refine-any":  # the same, with old feature d (4 values) under `any`
        q1 = old.reshape(64, -1, 4, actions)
        lo1, hi1 = q1.min(axis=2), q1.max(axis=2)
        out = []
        for t in (lo1, hi1):
            t = np.repeat(t, 2, axis=0)
            t = np.broadcast_to(t[:, :, None, :], t.shape[:2] + (2, actions))
            out.append(np.ascontiguousarray(t).reshape(-1, actions))
        lo, hi = out
        return midrange(lo, hi), lo, hi
    if shape == "coarsen":  # old (a: 256, b | c) -> new (a2 = a // 2; b; x: 2 | c)
        q1 = old.reshape(128, 2, -1, actions)
        out = []
        for t in (q1.min(axis=1), q1.max(axis=1)):
            t = np.broadcast_to(t[:, :, None, :], t.shape[:2] + (2, actions))
            out.append(np.ascontiguousarray(t).reshape(-1, actions))
        lo, hi = out
        return midrange(lo, hi), lo, hi
    if shape == "refine-wide":  # old (a, b | c) -> new (a; b2 = 2b, 2b+1 | c)
        q = np.repeat(old.reshape(64, -1, actions), 2, axis=1).reshape(-1, actions)
        return q, q.copy(), q.copy()
    if shape == "actuator":  # old (s | c: 8) -> new (s | c2 = 2c, 2c+1)
        q = np.repeat(old, 2, axis=1)
        return q, q.copy(), q.copy()
    if shape == "permute":  # old (a, b | c) -> new (b, a | c)
        q = np.ascontiguousarray(old.reshape(64, -1, actions).transpose(1, 0, 2))
        q = q.reshape(-1, actions)
        return q, q.copy(), q.copy()
    if shape == "shift":  # new b reads old b + 3; the last three b are uncovered
        q1 = old.reshape(64, -1, actions)
        lo = np.full_like(q1, np.nan)
        lo[:, :-3] = q1[:, 3:]
        q = np.where(np.isnan(lo), 0.0, lo)
        return q.reshape(-1, actions), lo.reshape(-1, actions), lo.reshape(-1, actions).copy()
    if shape == "window":  # new b reads old b - 1 .. b + 1 (within the domain)
        q1 = old.reshape(64, -1, actions)
        lo, hi = q1.copy(), q1.copy()
        for t, f in ((lo, np.minimum), (hi, np.maximum)):
            t[:, 1:] = f(t[:, 1:], q1[:, :-1])
            t[:, :-1] = f(t[:, :-1], q1[:, 1:])
        return midrange(lo, hi).reshape(-1, actions), lo.reshape(-1, actions), hi.reshape(-1, actions)
    if shape == "straddle":  # new (a, b | c) reads old (a, b | c + a % 4)
        q1 = old.reshape(64, -1, actions)
        c = np.arange(4)[None, None, :] + (np.arange(64) % 4)[:, None, None]
        q = np.take_along_axis(q1, np.broadcast_to(c, (64, q1.shape[1], 4)), axis=2)
        q = q.reshape(-1, 4)
        return q, q.copy(), q.copy()
    if shape == "gray":  # new (a, g | c) reads old (a, b | c) where g = b ^ (b >> 1)
        q1 = old.reshape(64, -1, actions)
        b = np.arange(q1.shape[1])
        q = np.empty_like(q1)
        q[:, b ^ (b >> 1)] = q1
        q = q.reshape(-1, actions)
        return q, q.copy(), q.copy()
    if shape == "wrap":  # new (a, b, o | c) reads old (a, (b - o) mod B | c)
        q1 = old.reshape(64, -1, actions)
        b = q1.shape[1]
        q = q1[:, (np.arange(b)[:, None] - np.arange(4)[None, :]) % b, :].reshape(-1, actions)
        return q, q.copy(), q.copy()
    if shape == "cap":  # new b < B/2 reads old b; every new b >= B/2 reads all old b >= B/2
        q1 = old.reshape(64, -1, actions)
        k = q1.shape[1] // 2
        lo, hi = q1.copy(), q1.copy()
        lo[:, k:] = q1[:, k:].min(axis=1, keepdims=True)
        hi[:, k:] = q1[:, k:].max(axis=1, keepdims=True)
        return midrange(lo, hi).reshape(-1, actions), lo.reshape(-1, actions), hi.reshape(-1, actions)
    if shape == "mode":  # new (a, b) reads old (a, b) at a = 0, old (a, b // 2) elsewhere
        q1 = old.reshape(64, -1, actions)
        q = q1[:, np.arange(q1.shape[1]) // 2]
        q[0] = q1[0]
        q = q.reshape(-1, actions)
        return q, q.copy(), q.copy()
    if shape == "refine3":  # old (a, b | c) -> new (a3 = 3a, 3a+1, 3a+2; b | c)
        q = np.repeat(old.reshape(32, -1, actions), 3, axis=0).reshape(-1, actions)
        return q, q.copy(), q.copy()
    if shape == "broadcast-first":  # new (x: 4, a, b | c): four copies of the old table
        q = np.ascontiguousarray(np.broadcast_to(old, (4,) + old.shape)).reshape(-1, actions)
        return q, q.copy(), q.copy()
    if shape == "broadcast-action":  # new (s | c, k: 4): each old value four times in a row
        q = np.repeat(old, 4, axis=1)
        return q, q.copy(), q.copy()
    if shape == "any-action":  # old (s | c, m: 4) -> new (s | c): m under `any`
        t = old.reshape(old.shape[0], 4, 4)
        lo, hi = t.min(axis=2), t.max(axis=2)
        return midrange(lo, hi), lo, hi
    if shape in ("window2d", "window3d"):  # each axis within 20 of the new value, one at a time
        axes = 2 if shape == "window2d" else 3
        side = 1 << (((old.shape[0]).bit_length() - 1) // axes)
        t = old.reshape((side,) * (axes - 1) + (-1, actions))
        out = []
        for f, fill in ((np.min, np.inf), (np.max, -np.inf)):
            r = t
            for axis in reversed(range(axes)):
                pad = [(0, 0)] * (axes + 1)
                pad[axis] = (20, 20)
                r = f(sliding_window_view(np.pad(r, pad, constant_values=fill), 41, axis=axis),
                      axis=-1)
            out.append(r.reshape(-1, actions))
        lo, hi = out
        return midrange(lo, hi), lo, hi
    if shape == "any16":  # old (a, b, d: 16 | c) -> new (a, b | c): d under `any`
        t = old.reshape(-1, 16, actions)
        lo, hi = t.min(axis=1), t.max(axis=1)
        return midrange(lo, hi), lo, hi
    if shape == "joint":
        return migrate("refine", old)
    if shape == "window-abs":
        return migrate("window", old)
    if shape in ("identity", "merge"):  # merge: ab = a * B + b orders the pairs as before
        return old, old.copy(), old.copy()
    raise SystemExit(f"unknown shape {shape}")


def main():
    if len(sys.argv) not in (4, 5) or (len(sys.argv) == 5 and sys.argv[4] != "--fsync"):
        raise SystemExit(__doc__)
    shape, path, outdir = sys.argv[1:4]
    durable = len(sys.argv) == 5
    start = time.perf_counter()
    old = np.load(path).astype(np.float64)
    loaded = time.perf_counter()
    q, lo, hi = migrate(shape, old)
    computed = time.perf_counter()
    os.makedirs(outdir, exist_ok=True)
    for name, array in (("q", q), ("lo", lo), ("hi", hi)):
        with open(os.path.join(outdir, name + ".npy"), "wb") as f:
            np.save(f, array)
            if durable:
                f.flush()
                os.fsync(f.fileno())
    if durable:
        directory = os.open(outdir, os.O_RDONLY)
        os.fsync(directory)
        os.close(directory)
    stored = time.perf_counter()
    print(f"load {loaded - start:.3f} s, compute {computed - loaded:.3f} s, "
          f"store {stored - computed:.3f} s, total {stored - start:.3f} s")


if __name__ == "__main__":
    main()
