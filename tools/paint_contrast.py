#!/usr/bin/env python3
"""Paint contrast of the ground-truth lines in BEV rasters, to set synthetic scans beside real
ones (docs/synth.md, "Side by side with the real logs").

    python3 tools/paint_contrast.py RASTER.png GT [RASTER.png GT ...]

RASTER.png is an 8-bit lowest-return PNG at any resolution (0: no return) with its grid in
RASTER.png.json (`dagmap rasterize`, a synthetic crop). GT is the ground truth in the same
world frame, GeoJSON LineStrings (`dagmap convert`), or a `dagmap synth` graph JSON
(`gt/<crop>.json`, in the crop's pixels); lines marked `none` (no paint) are left out, as the evaluation leaves them
out. Each line is sampled every half pixel. A sample's pixel is "on the line";
the pixels 0.4, 0.6 and 0.8 m to either side across it are "beside". Only pixels with a return
count. Printed per raster, and over all pairs given: the returns on and beside the lines, their
mean intensities and the ratio of the two, and the share of on-line returns brighter than the
90th percentile of the beside returns (10% when the lines are not brighter at all). Needs numpy
and Pillow.
"""
import json
import sys

import numpy as np
from PIL import Image

BESIDE_M = (0.4, 0.6, 0.8)


def grid_of(raster_path):
    with open(raster_path + ".json") as f:
        g = json.load(f)["grid"]
    yaw = g["yaw"]
    u = np.array([np.cos(yaw), np.sin(yaw)])
    v = np.array([u[1], -u[0]])
    return np.array(g["origin"]), g["metres_per_pixel"], u, v


def lines_of(gt_path):
    with open(gt_path) as f:
        doc = json.load(f)
    if doc.get("type") == "FeatureCollection":
        out = []
        for feat in doc["features"]:
            geom = feat.get("geometry") or {}
            painted = (feat.get("properties") or {}).get("marking") != "none"
            if geom.get("type") == "LineString" and painted:
                out.append(np.array(geom["coordinates"], dtype=float)[:, :2])
        return out, False
    # A dagmap graph: vertices with their boundary, edges parent -> child. A boundary's line
    # is its vertices along the edges (a fork's branch starts at the fork vertex).
    verts = doc["vertices"]
    children = {}
    parent = {}
    for p, c in doc["edges"]:
        children.setdefault(p, []).append(c)
        parent[c] = p
    unpainted = {m["id"] for m in doc["boundaries"] if m.get("marking") == "none"}
    out = []
    for b in {v["boundary"] for v in verts}:
        if doc["boundaries"][b]["id"] in unpainted:
            continue
        own = [i for i, v in enumerate(verts) if v["boundary"] == b]
        head = next(i for i in own if parent.get(i) is None or verts[parent[i]]["boundary"] != b)
        chain = [parent[head]] if head in parent else []
        cur = head
        while cur is not None:
            chain.append(cur)
            cur = next((c for c in children.get(cur, []) if verts[c]["boundary"] == b), None)
        if len(chain) >= 2:
            out.append(np.array([verts[i]["position"] for i in chain], dtype=float))
    return out, True


def samples(raster_path, gt_path):
    img = np.asarray(Image.open(raster_path).convert("L"), dtype=np.uint8)
    h, w = img.shape
    origin, mpp, u, v = grid_of(raster_path)
    lines, in_pixels = lines_of(gt_path)
    if in_pixels:
        # Lines in pixels: the same sampling on a grid of one unit per pixel.
        origin, mpp, u, v = np.zeros(2), 1.0, np.array([1.0, 0.0]), np.array([0.0, 1.0])
        scale = grid_of(raster_path)[1]
    else:
        scale = 1.0

    def values(pts):
        d = pts - origin
        col = np.floor(d @ u / mpp).astype(int)
        row = np.floor(d @ v / mpp).astype(int)
        ok = (col >= 0) & (row >= 0) & (col < w) & (row < h)
        # One value per pixel: a pixel sampled twice counts once.
        keys = np.unique(row[ok] * w + col[ok])
        vals = img.reshape(-1)[keys]
        return keys, vals

    on_keys, beside_keys = [], []
    for line in lines:
        seg = np.diff(line, axis=0)
        lens = np.linalg.norm(seg, axis=1)
        for a, d, n in zip(line[:-1], seg, lens):
            if n <= 0:
                continue
            k = max(int(np.ceil(n / (0.5 * mpp))), 1)
            t = (np.arange(k) + 0.5) / k
            pts = a + t[:, None] * d
            normal = np.array([-d[1], d[0]]) / n
            on_keys.append(values(pts)[0])
            for off in BESIDE_M:
                for s in (-1.0, 1.0):
                    beside_keys.append(values(pts + s * off / scale * normal)[0])
    flat = img.reshape(-1)
    on = np.unique(np.concatenate(on_keys)) if on_keys else np.zeros(0, int)
    beside = np.unique(np.concatenate(beside_keys)) if beside_keys else np.zeros(0, int)
    beside = np.setdiff1d(beside, on)
    on_v, beside_v = flat[on], flat[beside]
    return on_v[on_v > 0].astype(float), beside_v[beside_v > 0].astype(float)


def row(name, on, beside):
    if len(on) == 0 or len(beside) == 0:
        return f"| {name} | {len(on)} | - | {len(beside)} | - | - | - |"
    p90 = np.percentile(beside, 90)
    return (
        f"| {name} | {len(on)} | {on.mean():.1f} | {len(beside)} | {beside.mean():.1f} | "
        f"{on.mean() / beside.mean():.2f} | {100 * (on > p90).mean():.1f}% |"
    )


def main(args):
    if len(args) < 2 or len(args) % 2:
        sys.exit(__doc__)
    print("| raster | returns on the lines | mean | beside (0.4-0.8 m) | mean | ratio | on-line above the beside p90 |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    all_on, all_beside = [], []
    for raster, gt in zip(args[::2], args[1::2]):
        on, beside = samples(raster, gt)
        all_on.append(on)
        all_beside.append(beside)
        print(row(f"`{raster}`", on, beside))
    if len(all_on) > 1:
        print(row(f"all {len(all_on)}", np.concatenate(all_on), np.concatenate(all_beside)))


if __name__ == "__main__":
    main(sys.argv[1:])
