#!/usr/bin/python3
"""The user's alternative to `qmigrate`: the crossroad@1 -> crossroad@2 migration by hand in numpy.

Reads a crossroad@1 Q-table as .npy (shape (72, 3): states dist_v x dist_h x green, actions
GV, GH, N), computes for every crossroad@2 pair (occ_v x occ_h x green, actions C, N; shape
(2097152, 2)) the interval [lo, hi] of the old Q-values over the image of
migrations/crossroad-1-to-2.json and its midrange, fully vectorized, and writes q.npy, lo.npy
and hi.npy into OUTDIR. The relation is hand-coded here (which is the point of the comparison:
no schema or relation files, no validation, no lineage):

    green  same green
    dist_v == lowest_bit(occ_v & 31)      dist_h == lowest_bit(occ_h & 31)
    act N: cmd in {N, GV if green == V, GH if green == H}; act C: cmd == (GH if green == V else GV)

Prints the seconds spent loading, computing and storing.

    /usr/bin/python3 bench/numpy_migrate.py old.npy OUTDIR
"""
import argparse
import os
import time

import numpy as np

GV, GH, N = 0, 1, 2  # crossroad@1 action digits
V, H = 0, 1          # green digits


def lowest_bit(x):
    """1-based index of the least significant set bit, 0 for 0 (vectorized)."""
    x = np.asarray(x, dtype=np.int64)
    low = x & -x
    return np.where(x == 0, 0, np.log2(np.maximum(low, 1)).astype(np.int64) + 1)


def migrate(old):
    q1 = old.reshape(6, 6, 2, 3)  # [dist_v, dist_h, green, cmd]
    # Per (dist_v, dist_h, green, act) the image's min and max: act C has one old action,
    # act N two.
    lo = np.empty((6, 6, 2, 2))
    hi = np.empty((6, 6, 2, 2))
    change = np.stack([q1[:, :, V, GH], q1[:, :, H, GV]], axis=2)  # green V -> GH, H -> GV
    keep = np.stack([q1[:, :, V, GV], q1[:, :, H, GH]], axis=2)    # the command that keeps green
    none = q1[:, :, :, N]
    lo[..., 0] = hi[..., 0] = change
    lo[..., 1] = np.minimum(none, keep)
    hi[..., 1] = np.maximum(none, keep)

    dist = lowest_bit(np.arange(1024) & 31)  # occ -> distance reading
    index = (dist[:, None, None, None], dist[None, :, None, None],
             np.arange(2)[None, None, :, None], np.arange(2)[None, None, None, :])
    new_lo = lo[index].reshape(1024 * 1024 * 2, 2)
    new_hi = hi[index].reshape(1024 * 1024 * 2, 2)
    q = (new_lo + new_hi) / 2
    overflow = ~np.isfinite(q)
    if overflow.any():
        q[overflow] = new_lo[overflow] / 2 + new_hi[overflow] / 2
    return q, new_lo, new_hi


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("old", help="crossroad@1 Q-table, .npy of shape (72, 3)")
    parser.add_argument("outdir", help="directory for q.npy, lo.npy, hi.npy")
    args = parser.parse_args()

    start = time.perf_counter()
    old = np.load(args.old).astype(np.float64)
    if old.shape != (72, 3):
        raise SystemExit(f"{args.old}: expected shape (72, 3), got {old.shape}")
    loaded = time.perf_counter()
    q, lo, hi = migrate(old)
    computed = time.perf_counter()
    os.makedirs(args.outdir, exist_ok=True)
    for name, array in (("q", q), ("lo", lo), ("hi", hi)):
        np.save(os.path.join(args.outdir, name + ".npy"), array)
    stored = time.perf_counter()
    print(f"load {loaded - start:.3f} s, compute {computed - loaded:.3f} s, "
          f"store {stored - computed:.3f} s, total {stored - start:.3f} s")


if __name__ == "__main__":
    main()
