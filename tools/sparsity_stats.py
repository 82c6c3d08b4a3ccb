#!/usr/bin/env python3
"""Sparsity of BEV rasters at 5 cm/px, to set synthetic scans beside real ones (docs/synth.md).

    python3 tools/sparsity_stats.py A.png [B.png ...]

For each 8-bit lowest-return PNG (0: no return), over the 1 m cells (20 x 20 px) holding at
least one return: the share of their pixels with a return ("fill"), and the median and 90th
percentile of the returns' intensity. Needs numpy and Pillow.
"""
import sys

import numpy as np
from PIL import Image


def stats(path):
    a = np.asarray(Image.open(path).convert("L"), dtype=np.uint8)
    h, w = (a.shape[0] // 20) * 20, (a.shape[1] // 20) * 20
    a = a[:h, :w]
    seen = a > 0
    per_cell = seen.reshape(h // 20, 20, w // 20, 20).sum(axis=(1, 3))
    occupied = per_cell > 0
    fill = per_cell[occupied].sum() / (occupied.sum() * 400.0)
    v = a[seen]
    return occupied.sum(), fill, int(np.median(v)), int(np.percentile(v, 90))


print("| raster | 1 m cells with a return | fill of those cells | intensity median | p90 |")
print("|---|---:|---:|---:|---:|")
for p in sys.argv[1:]:
    n, fill, med, p90 = stats(p)
    print(f"| `{p}` | {n} | {100 * fill:.1f}% | {med} | {p90} |")
