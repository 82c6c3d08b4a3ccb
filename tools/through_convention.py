#!/usr/bin/env python3
"""How many ground-truth forks follow the paint rule of `LaneGraph::with_through_lines`.

Reads the `<crop>_gt.geojson` files that `dagmap eval --predictions DIR` writes. At each fork
(a boundary starting on another's interior) it applies the rule of
`crates/dagmap-graph/src/through.rs` (30 m heading chords; a taper when the lines are under
5 m apart 60 m on, where the bending line goes on; otherwise a gore, where the straighter one
goes on) and counts the forks where the ground truth's parent is the line the rule keeps.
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


def parent_goes_on(parent, at, child):
    """Whether the rule keeps the parent's own continuation after arc `at`."""
    h_in = chord(parent, at - HEADING_M, at)
    d_parent = turn(h_in, chord(parent, at, at + HEADING_M))
    d_child = turn(h_in, chord(child, 0.0, HEADING_M))
    taper = (
        child.length >= PROBE_M
        and parent.length - at >= PROBE_M
        and parent.distance(child.interpolate(PROBE_M)) < TAPER_MAX_M
    )
    parent_straighter = d_parent <= d_child
    return (not parent_straighter) if taper else parent_straighter


def main(dirs):
    for d in dirs:
        forks = agree = 0
        for path in sorted(glob.glob(os.path.join(d, "*_gt.geojson"))):
            feats = json.load(open(path))["features"]
            lines = [
                LineString(f["geometry"]["coordinates"])
                for f in feats
                if f["geometry"]["type"] == "LineString"
            ]
            for i, child in enumerate(lines):
                start = Point(child.coords[0])
                for k, parent in enumerate(lines):
                    if k == i or parent.distance(start) >= 0.3:
                        continue
                    at = parent.project(start)
                    if 1.0 < at < parent.length - 1.0:
                        forks += 1
                        agree += parent_goes_on(parent, at, child)
        print(f"{d}: {agree} of {forks} ground-truth forks follow the paint rule")


if __name__ == "__main__":
    main(sys.argv[1:])
