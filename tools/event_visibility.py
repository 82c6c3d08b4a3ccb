#!/usr/bin/env python3
"""Where the ground truth's forks and merges become visible, and which boundaries lie on
another one (issue 19): a property of a dataset's ground truth, no model.

    python3 tools/event_visibility.py DATASET[:PART] [DATASET[:PART] ...]

PART is a part of split 0 (`train`, `val`, `test`); without it, every crop. For each crop's
`gt/*.json` (the whole ground truth, in the crop's pixel frame at 5 cm/px):

- **parting**: for each fork, the distance along the branch from its fork point to where the
  branch is first more than 0.3 m (two paint widths) from its parent; for each merge, the same
  from the merge point back along the merging boundary to its target. A branch that never
  gets that far from its parent is counted as "never parts": no picture of the paint can show
  such an event, and an event metric with a 5 m radius can only match it by chance.
- **coincident boundaries**: boundaries with at least half their length within 0.5 m of
  another boundary. Of two such lines one predicted polyline can be assigned to only one
  (the paper's topology metric), so each is a boundary the topology figure cannot give back.

Procedural highways (`dagmap synth --areas N`) draw every branch out of a gore taper, so
their events part a few metres after the event point and no boundary lies on another; the
crops of real maps (`--map`, CommonRoad lanelets) do not all.
"""
import json
import math
import os
import sys

PART_M = 0.3
COINCIDENT_M = 0.5
STEP_M = 0.5


def densify(line, step):
    out = [line[0]]
    for (ax, ay), (bx, by) in zip(line, line[1:]):
        n = max(1, int(math.hypot(bx - ax, by - ay) / step))
        for k in range(1, n + 1):
            out.append((ax + (bx - ax) * k / n, ay + (by - ay) * k / n))
    return out


def seg_dist(p, a, b):
    (px, py), (ax, ay), (bx, by) = p, a, b
    dx, dy = bx - ax, by - ay
    ll = dx * dx + dy * dy
    t = 0.0 if ll == 0 else max(0.0, min(1.0, ((px - ax) * dx + (py - ay) * dy) / ll))
    return math.hypot(px - ax - t * dx, py - ay - t * dy)


def line_dist(p, line):
    return min(seg_dist(p, a, b) for a, b in zip(line, line[1:]))


def parting(seq, other):
    """Arc length along `seq` to its first point more than PART_M from `other`; None: never."""
    s = 0.0
    for i, p in enumerate(seq):
        if i:
            s += math.hypot(p[0] - seq[i - 1][0], p[1] - seq[i - 1][1])
        if line_dist(p, other) > PART_M:
            return s
    return None


def near_share(line, others):
    """Share of `line`'s length within COINCIDENT_M of any of `others`."""
    pts = densify(line, 1.0)
    boxes = []
    for o in others:
        xs, ys = [q[0] for q in o], [q[1] for q in o]
        boxes.append((min(xs) - COINCIDENT_M, max(xs) + COINCIDENT_M,
                      min(ys) - COINCIDENT_M, max(ys) + COINCIDENT_M, o))
    near = 0
    for p in pts:
        for x0, x1, y0, y1, o in boxes:
            if x0 <= p[0] <= x1 and y0 <= p[1] <= y1 and line_dist(p, o) <= COINCIDENT_M:
                near += 1
                break
    return near / len(pts)


def crops_of(dataset, part):
    manifest = json.load(open(os.path.join(dataset, "manifest.json")))
    areas = None
    if part:
        split = manifest["splits"][0]
        if part not in split:
            sys.exit(f"{dataset}: split 0 has no part {part!r} (it has {sorted(split)})")
        areas = set(split[part])
    for crop in manifest["crops"]:
        if areas is None or crop["area"] in areas:
            yield crop


def lines_of(graph, mpp):
    lines = {}
    for v in graph["vertices"]:
        x, y = v["position"]
        lines.setdefault(v["boundary"], []).append((x * mpp, y * mpp))
    return lines


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for arg in sys.argv[1:]:
        dataset, _, part = arg.partition(":")
        parts = {"fork": [], "merge": []}
        never = {"fork": 0, "merge": 0}
        n_boundaries = coincident = crops = 0
        for crop in crops_of(dataset, part):
            crops += 1
            mpp = crop["grid"]["metres_per_pixel"]
            graph = json.load(open(os.path.join(dataset, crop["ground_truth"])))
            lines = {k: v for k, v in lines_of(graph, mpp).items() if len(v) >= 2}
            for b in graph["boundaries"]:
                line = lines.get(b["id"])
                if line is None:
                    continue
                n_boundaries += 1
                others = [o for k, o in lines.items() if k != b["id"]]
                if others and near_share(line, others) >= 0.5:
                    coincident += 1
                dense = densify(line, STEP_M)
                for kind, other, seq in (
                    ("fork", b.get("parent"), dense),
                    ("merge", b.get("merges_into"), dense[::-1]),
                ):
                    if other is None or other not in lines:
                        continue
                    s = parting(seq, lines[other])
                    if s is None:
                        never[kind] += 1
                    else:
                        parts[kind].append(s)
        print(f"{dataset}{':' + part if part else ''}: {crops} crops, {n_boundaries} boundaries, "
              f"{coincident} coincident ({100.0 * coincident / max(1, n_boundaries):.0f}%)")
        for kind in ("fork", "merge"):
            s = sorted(parts[kind])
            total = len(s) + never[kind]
            if total == 0:
                continue
            med = s[len(s) // 2] if s else float("nan")
            within5 = sum(1 for v in s if v <= 5.0)
            print(f"  {kind}s {total}: never part {never[kind]} ({100.0 * never[kind] / total:.0f}%); "
                  f"of the others, parting {PART_M} m after a median {med:.1f} m, "
                  f"within 5 m {within5} of {len(s)}")


if __name__ == "__main__":
    main()
