#!/usr/bin/python3
"""Writes one scaling case of the transfer benchmark: an old schema, a new schema, the relation
between them, and a seeded random old Q-table as .npy, for a given number of target pairs.

Shapes (N target pairs, N a power of two >= 2^16):
  refine      a finer sensor plus a feature the old controller did not have:
              old (a: 64, b: N/1024 | c: 4), new (a2: 128, b, x: 2 | c: 4);
              a: old.a == new.a2 / 2, b and c: same, x read by no rule (broadcast).
              About four target pairs per distinct image.
  refine-any  the same, plus an old feature d (4 values) the new controller lost: {"any": true},
              so every image holds four old pairs.
  coarsen     a coarser sensor, the same new schema as refine: old (a: 256, b: N/1024 | c: 4);
              a: old.a / 2 == new.a2, so every image holds two old pairs.
  refine-wide a finer sensor on the large feature: old (a: 64, b: N/512 | c: 4),
              new (a: 64, b2: N/256 | c: 4); b: old.b == new.b2 / 2, a and c: same.
  identity    every feature `same`: (s: N/256, t: 64 | c: 4) on both sides.
  actuator    a finer actuator beside a large sensor: old (s: N/16 | c: 8), new (s | c2: 16);
              s: same, c: old.c == new.c2 / 2. The rule over s has N/16 value sets.
  permute     the same features in another order: old (a: 64, b: N/256 | c: 4), new (b, a | c).
  shift       a recalibrated sensor: old and new (a: 64, b: N/256 | c: 4), b: old.b == new.b + 3
              (the last three values of new.b are uncovered).
  window      a noisier sensor: as shift, b: old.b >= new.b - 1 && old.b <= new.b + 1, so most
              images hold three old pairs.
  window-abs  the same window written as a distance: abs(old.b - new.b) <= 1.
  straddle    a rule reading two new features with another between them: old (a: 64, b: N/256 |
              c: 8), new (a, b | c: 4); a, b: same, c: old.c == new.c + new.a % 4.
  gray        an encoder that reports Gray code: old (a: 64, b: N/256 | c: 4), new (a, g: N/256 |
              c: 4); b: (old.b ^ (old.b >> 1)) == new.g, a and c: same. A function of old.b
              that no arithmetic step inverts, so the solver looks it up in its tabulation.
  wrap        a circular scale (an angle) recalibrated by an offset the new controller reads:
              old (a: 64, b: N/1024 | c: 4), new (a, b, o: 4 | c: 4); b: (old.b + new.o) %
              (N/1024) == new.b, a and c: same. A remainder after a step by a new feature, which
              no function of old.b alone describes.
  cap         a sensor that saturates: old and new (a: 64, b: N/256 | c: 4), b: min(old.b, B/2)
              == min(new.b, B/2) (B = N/256), a and c: same. Half of the new values of b share
              one image of half of the old ones.
  mode        a sensor with a range switch: old and new (a: 64, b: N/256 | c: 4), b: "(new.a == 0
              && old.b == new.b) || (new.a != 0 && old.b == new.b / 2)" (at a = 0 the reading is
              the old one, elsewhere it counts half-steps), a and c: same. A condition on a new
              feature that selects the mapping.
  merge       two readings packed into one code: old (a: A, b: B | c: 4), new (ab: A*B | c: 4)
              with A*B = N/4 (A = B, or A = B/2); {"old": ["a", "b"], "where": "old.a * B +
              old.b == new.ab"}, solved for a with b anywhere in its domain, then for b.
  joint       refine written as one joint rule over a and b: {"old": ["a", "b"], "where":
              "old.a == new.a2 / 2 && old.b == new.b"} (N/8 projections, each its own set).
  refine3     a sensor three times finer: old (a: 32, b: N/384 | c: 4), new (a3: 96, b | c: 4);
              a: old.a == new.a3 / 3, b and c: same (about N target pairs, b rounded down).
  broadcast-first  a new feature in front of the old ones: old (a: 64, b: N/1024 | c: 4), new
              (x: 4, a, b | c: 4), every old feature same; the table is four copies of the old.
  broadcast-action a new actuator setting no rule reads: old (s: N/16 | c: 4), new (s | c: 4,
              k: 4); every value of the old table four times in a row.
  any-action  an actuator setting the new controller lost: old (s: N/4 | c: 4, m: 4), new (s |
              c: 4); m: {"any": true}, so every image holds four old pairs of one row.
  window2d    a noisier position on two axes: old and new (x: S, y: S | c: 4) with S*S = N/4;
              x: abs(old.x - new.x) <= 20, y: abs(old.y - new.y) <= 20, c: same. Every
              image holds up to 41 x 41 old pairs; numpy folds the axes one at a time.
  window3d    a noisier position on three axes: old and new (x: S, y: S, z: N/4/S^2 | c: 4)
              with S = 2^floor(log2(N/4)/3); x, y and z each within 20 of the new value
              (`abs(old.x - new.x) <= 20`), c: same. Every image holds up to 41^3 old pairs;
              numpy folds the axes one at a time.
  any16       an old feature of 16 values the new controller lost: old (a: 64, b: N/256, d: 16 |
              c: 4), new (a, b | c: 4); d: {"any": true}. The source is 16 times the target, so
              at most 2^24 target pairs fit the 2^28 limit.

    /usr/bin/python3 bench/scale_case.py SHAPE PAIRS OUTDIR

writes OUTDIR/old.json, new.json, relation.json, old.npy (shape (|S_old|, |A_old|));
    /usr/bin/python3 bench/scale_case.py --shapes

prints the shapes' names, one per line.
"""
import json
import os
import re
import sys

import numpy as np


def feature(name, size):
    return {"name": name, "type": "int", "min": 0, "max": size - 1}


def schema(name, state, action):
    return {"name": name, "version": 1,
            "state": [feature(n, s) for n, s in state],
            "action": [feature(n, s) for n, s in action]}


def case(shape, pairs):
    if shape in ("refine", "refine-any"):
        b = pairs // 1024
        old_state = [("a", 64), ("b", b)] + ([("d", 4)] if shape == "refine-any" else [])
        old = schema("scale_old", old_state, [("c", 4)])
        new = schema("scale_new", [("a2", 128), ("b", b), ("x", 2)], [("c", 4)])
        rules = [{"old": "a", "where": "old.a == new.a2 / 2"},
                 {"old": "b", "same": "b"}, {"old": "c", "same": "c"}]
        if shape == "refine-any":
            rules.append({"old": "d", "any": True})
    elif shape == "coarsen":
        b = pairs // 1024
        old = schema("scale_old", [("a", 256), ("b", b)], [("c", 4)])
        new = schema("scale_new", [("a2", 128), ("b", b), ("x", 2)], [("c", 4)])
        rules = [{"old": "a", "where": "old.a / 2 == new.a2"},
                 {"old": "b", "same": "b"}, {"old": "c", "same": "c"}]
    elif shape == "refine-wide":
        b = pairs // 512
        old = schema("scale_old", [("a", 64), ("b", b)], [("c", 4)])
        new = schema("scale_new", [("a", 64), ("b2", 2 * b)], [("c", 4)])
        rules = [{"old": "a", "same": "a"}, {"old": "b", "where": "old.b == new.b2 / 2"},
                 {"old": "c", "same": "c"}]
    elif shape == "identity":
        state = [("s", pairs // 256), ("t", 64)]
        old = schema("scale_old", state, [("c", 4)])
        new = schema("scale_new", state, [("c", 4)])
        rules = [{"old": n, "same": n} for n in ("s", "t", "c")]
    elif shape == "actuator":
        old = schema("scale_old", [("s", pairs // 16)], [("c", 8)])
        new = schema("scale_new", [("s", pairs // 16)], [("c2", 16)])
        rules = [{"old": "s", "same": "s"}, {"old": "c", "where": "old.c == new.c2 / 2"}]
    elif shape in ("permute", "shift", "window", "window-abs"):
        b = pairs // 256
        old = schema("scale_old", [("a", 64), ("b", b)], [("c", 4)])
        new_state = [("b", b), ("a", 64)] if shape == "permute" else [("a", 64), ("b", b)]
        new = schema("scale_new", new_state, [("c", 4)])
        b_rule = {"permute": {"old": "b", "same": "b"},
                  "shift": {"old": "b", "where": "old.b == new.b + 3"},
                  "window": {"old": "b", "where": "old.b >= new.b - 1 && old.b <= new.b + 1"},
                  "window-abs": {"old": "b", "where": "abs(old.b - new.b) <= 1"}}
        rules = [{"old": "a", "same": "a"}, b_rule[shape], {"old": "c", "same": "c"}]
    elif shape == "straddle":
        b = pairs // 256
        old = schema("scale_old", [("a", 64), ("b", b)], [("c", 8)])
        new = schema("scale_new", [("a", 64), ("b", b)], [("c", 4)])
        rules = [{"old": "a", "same": "a"}, {"old": "b", "same": "b"},
                 {"old": "c", "where": "old.c == new.c + new.a % 4"}]
    elif shape == "gray":
        b = pairs // 256
        old = schema("scale_old", [("a", 64), ("b", b)], [("c", 4)])
        new = schema("scale_new", [("a", 64), ("g", b)], [("c", 4)])
        rules = [{"old": "a", "same": "a"}, {"old": "b", "where": "(old.b ^ (old.b >> 1)) == new.g"},
                 {"old": "c", "same": "c"}]
    elif shape == "wrap":
        b = pairs // 1024
        old = schema("scale_old", [("a", 64), ("b", b)], [("c", 4)])
        new = schema("scale_new", [("a", 64), ("b", b), ("o", 4)], [("c", 4)])
        rules = [{"old": "a", "same": "a"}, {"old": "b", "where": f"(old.b + new.o) % {b} == new.b"},
                 {"old": "c", "same": "c"}]
    elif shape == "cap":
        b = pairs // 256
        old = schema("scale_old", [("a", 64), ("b", b)], [("c", 4)])
        new = schema("scale_new", [("a", 64), ("b", b)], [("c", 4)])
        rules = [{"old": "a", "same": "a"},
                 {"old": "b", "where": f"min(old.b, {b // 2}) == min(new.b, {b // 2})"},
                 {"old": "c", "same": "c"}]
    elif shape == "mode":
        b = pairs // 256
        old = schema("scale_old", [("a", 64), ("b", b)], [("c", 4)])
        new = schema("scale_new", [("a", 64), ("b", b)], [("c", 4)])
        rules = [{"old": "a", "same": "a"},
                 {"old": "b", "where": "(new.a == 0 && old.b == new.b) || "
                                       "(new.a != 0 && old.b == new.b / 2)"},
                 {"old": "c", "same": "c"}]
    elif shape == "merge":
        log2 = (pairs // 4).bit_length() - 1
        a, b = 1 << (log2 // 2), 1 << (log2 - log2 // 2)
        old = schema("scale_old", [("a", a), ("b", b)], [("c", 4)])
        new = schema("scale_new", [("ab", a * b)], [("c", 4)])
        rules = [{"old": ["a", "b"], "where": f"old.a * {b} + old.b == new.ab"},
                 {"old": "c", "same": "c"}]
    elif shape == "joint":
        b = pairs // 1024
        old = schema("scale_old", [("a", 64), ("b", b)], [("c", 4)])
        new = schema("scale_new", [("a2", 128), ("b", b), ("x", 2)], [("c", 4)])
        rules = [{"old": ["a", "b"], "where": "old.a == new.a2 / 2 && old.b == new.b"},
                 {"old": "c", "same": "c"}]
    elif shape == "refine3":
        b = pairs // 384
        old = schema("scale_old", [("a", 32), ("b", b)], [("c", 4)])
        new = schema("scale_new", [("a3", 96), ("b", b)], [("c", 4)])
        rules = [{"old": "a", "where": "old.a == new.a3 / 3"},
                 {"old": "b", "same": "b"}, {"old": "c", "same": "c"}]
    elif shape == "broadcast-first":
        b = pairs // 1024
        old = schema("scale_old", [("a", 64), ("b", b)], [("c", 4)])
        new = schema("scale_new", [("x", 4), ("a", 64), ("b", b)], [("c", 4)])
        rules = [{"old": n, "same": n} for n in ("a", "b", "c")]
    elif shape == "broadcast-action":
        old = schema("scale_old", [("s", pairs // 16)], [("c", 4)])
        new = schema("scale_new", [("s", pairs // 16)], [("c", 4), ("k", 4)])
        rules = [{"old": "s", "same": "s"}, {"old": "c", "same": "c"}]
    elif shape == "any-action":
        old = schema("scale_old", [("s", pairs // 4)], [("c", 4), ("m", 4)])
        new = schema("scale_new", [("s", pairs // 4)], [("c", 4)])
        rules = [{"old": "s", "same": "s"}, {"old": "c", "same": "c"}, {"old": "m", "any": True}]
    elif shape == "window2d":
        side = 1 << (((pairs // 4).bit_length() - 1) // 2)
        old = schema("scale_old", [("x", side), ("y", pairs // 4 // side)], [("c", 4)])
        new = schema("scale_new", [("x", side), ("y", pairs // 4 // side)], [("c", 4)])
        rules = [{"old": "x", "where": "abs(old.x - new.x) <= 20"},
                 {"old": "y", "where": "abs(old.y - new.y) <= 20"}, {"old": "c", "same": "c"}]
    elif shape == "window3d":
        side = 1 << (((pairs // 4).bit_length() - 1) // 3)
        sizes = [("x", side), ("y", side), ("z", pairs // 4 // side // side)]
        old = schema("scale_old", sizes, [("c", 4)])
        new = schema("scale_new", sizes, [("c", 4)])
        rules = [{"old": v, "where": f"abs(old.{v} - new.{v}) <= 20"} for v in "xyz"]
        rules.append({"old": "c", "same": "c"})
    elif shape == "any16":
        b = pairs // 256
        old = schema("scale_old", [("a", 64), ("b", b), ("d", 16)], [("c", 4)])
        new = schema("scale_new", [("a", 64), ("b", b)], [("c", 4)])
        rules = [{"old": n, "same": n} for n in ("a", "b", "c")] + [{"old": "d", "any": True}]
    else:
        raise SystemExit(f"unknown shape {shape}")
    relation = {"from": "scale_old@1", "to": "scale_new@1", "rules": rules}
    return old, new, relation


# The shapes listed above (a name indented by two spaces), so that the list cannot drift.
SHAPES = tuple(re.findall(r"^  ([a-z][a-z0-9-]*) ", __doc__, re.M))


def main():
    if sys.argv[1:] == ["--shapes"]:
        print("\n".join(SHAPES))
        return
    if len(sys.argv) != 4:
        raise SystemExit(__doc__)
    shape, pairs, outdir = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    if pairs < 1 << 16 or pairs & (pairs - 1):
        raise SystemExit("PAIRS must be a power of two >= 65536")
    old, new, relation = case(shape, pairs)
    os.makedirs(outdir, exist_ok=True)
    for name, doc in (("old", old), ("new", new), ("relation", relation)):
        with open(os.path.join(outdir, name + ".json"), "w") as f:
            json.dump(doc, f, indent=1)
    states = int(np.prod([f["max"] + 1 for f in old["state"]]))
    actions = int(np.prod([f["max"] + 1 for f in old["action"]]))
    rng = np.random.default_rng(20261216)
    np.save(os.path.join(outdir, "old.npy"), rng.uniform(-10, 10, (states, actions)))


if __name__ == "__main__":
    main()
