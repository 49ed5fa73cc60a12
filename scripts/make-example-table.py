#!/usr/bin/env python3
"""Writes a seeded, plausible crossroad@1 Q-table as .npy (shape (|S|, |A|) = (72, 3)).

A stand-in for a trained controller where none is at hand: the value of a state falls with
the cars close to the light in the lane that has red, and switching costs a little. Values
are deterministic for a given --seed. `qlab` trains real controllers on the simulator.
"""
import argparse

import numpy as np

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("out", help="output .npy file")
parser.add_argument("--seed", type=int, default=7)
args = parser.parse_args()

rng = np.random.default_rng(args.seed)
dist = np.arange(6)                      # 0: no car within 5 squares, else square of the first car
near = np.where(dist == 0, 0.0, 6.0 - dist)  # closeness of the first car, 0..5
q = np.empty((6, 6, 2, 3))
for dv in range(6):
    for dh in range(6):
        for g in range(2):                    # 0: V green, 1: H green
            waiting = near[dh] if g == 0 else near[dv]   # cars queued at red
            moving = near[dv] if g == 0 else near[dh]
            for a, cmd in enumerate(["GV", "GH", "N"]):
                switches = (cmd == "GV" and g == 1) or (cmd == "GH" and g == 0)
                value = -2.0 * waiting - 0.5 * moving
                value += (1.5 * waiting - 1.0 * moving - 2.0) if switches else 0.0
                q[dv, dh, g, a] = value + rng.normal(0.0, 0.3)
np.save(args.out, q.reshape(72, 3).astype(np.float64))
