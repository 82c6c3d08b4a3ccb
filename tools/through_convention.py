#!/usr/bin/env python3
"""How many ground-truth forks and merges follow the paint rule of `LaneGraph::with_through_lines`.

Reads the `<crop>_gt.geojson` files that `dagmap eval --predictions DIR` writes. At each fork
(a boundary starting on another's interior) and each merge (one ending on another's interior,
read backwards, as the Rust does) it applies the rule of `crates/dagmap-graph/src/through.rs`
(30 m heading chords; a taper when the lines are under 5 m apart 60 m on, where the bending
line goes on; otherwise a gore, where the straighter one goes on) and counts the events where
the ground truth's through line is the one the rule keeps. Events with less than 30 m of
through line before a fork (after a merge) are left out, as the Rust leaves them alone.
Needs shapely (`pip install shapely`). Analysis only: the tool never reads this.

    python3 tools/through_convention.py DIR [DIR ...]
"""
import glob
import json
import math
import os
import sys

from shapely.geometry import LineString, Point

HEADING_M, PROBE_M, TAPER_MAX_M = 30.0, 60.0, 5.0


def chord(line, s0, s1):
    a = line.interpolate(max(0.0, min(line.length, s0)))
    b = line.interpolate(max(0.0, min(line.length, s1)))
    return math.atan2(b.y - a.y, b.x - a.x)


def turn(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def first_goes_on(incoming, a, b):
    """`incoming` ends at the event, `a` and `b` leave it: whether the rule keeps `a`."""
    h_in = chord(incoming, incoming.length - HEADING_M, incoming.length)
    d_a = turn(h_in, chord(a, 0.0, HEADING_M))
    d_b = turn(h_in, chord(b, 0.0, HEADING_M))
    taper = (
        a.length >= PROBE_M
        and b.length >= PROBE_M
        and min(a.distance(b.interpolate(PROBE_M)), b.distance(a.interpolate(PROBE_M)))
        < TAPER_MAX_M
    )
    a_straighter = d_a <= d_b
    return (not a_straighter) if taper else a_straighter


def piece(line, s0, s1, backwards=False):
    """The part of `line` between arcs `s0` and `s1`, optionally reversed."""
    pts = [line.interpolate(s0)]
    pts += [Point(c) for c in line.coords if s0 < line.project(Point(c)) < s1]
    pts.append(line.interpolate(s1))
    if backwards:
        pts.reverse()
    return LineString(pts)


def main(dirs):
    for d in dirs:
        counts = {"fork": [0, 0], "merge": [0, 0]}
        for path in sorted(glob.glob(os.path.join(d, "*_gt.geojson"))):
            feats = json.load(open(path))["features"]
            lines = [
                LineString(f["geometry"]["coordinates"])
                for f in feats
                if f["geometry"]["type"] == "LineString"
            ]
            for i, line in enumerate(lines):
                for kind, end in (("fork", 0), ("merge", -1)):
                    point = Point(line.coords[end])
                    for k, other in enumerate(lines):
                        if k == i or other.distance(point) >= 0.3:
                            continue
                        at = other.project(point)
                        if not 1.0 < at < other.length - 1.0:
                            continue
                        if kind == "fork":
                            if at < HEADING_M:
                                continue
                            keep = first_goes_on(
                                piece(other, 0.0, at),
                                piece(other, at, other.length),
                                line,
                            )
                        else:
                            if other.length - at < HEADING_M:
                                continue
                            keep = first_goes_on(
                                piece(other, at, other.length, backwards=True),
                                piece(other, 0.0, at, backwards=True),
                                LineString(list(line.coords)[::-1]),
                            )
                        counts[kind][0] += 1
                        counts[kind][1] += keep
        print(
            f"{d}: {counts['fork'][1]} of {counts['fork'][0]} ground-truth forks and "
            f"{counts['merge'][1]} of {counts['merge'][0]} merges follow the paint rule"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
