#!/usr/bin/env python3
"""Write the LAS files of the bad-input corpus (tests/corpus/): a small good cloud and broken
copies of it. Run from anywhere: `python3 tests/corpus/make_las.py`; the bytes are fixed."""
import math
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))


def header(n_points, count_field=None, offset=227, bounds=(0, 40, 0, 20, 0, 1)):
    """A LAS 1.2 public header block, point format 1 (28-byte records)."""
    minx, maxx, miny, maxy, minz, maxz = bounds
    h = b"LASF"
    h += struct.pack("<HH", 0, 0) + bytes(16)
    h += struct.pack("<BB", 1, 2)
    h += b"dagmap corpus".ljust(32, b"\0") + b"make_las.py".ljust(32, b"\0")
    h += struct.pack("<HHHI I", 1, 2026, 227, offset, 0)
    h += struct.pack("<BH", 1, 28)
    count = n_points if count_field is None else count_field
    h += struct.pack("<I", count) + struct.pack("<5I", count, 0, 0, 0, 0)
    h += struct.pack("<3d", 0.01, 0.01, 0.01) + struct.pack("<3d", 0.0, 0.0, 0.0)
    h += struct.pack("<6d", maxx, minx, maxy, miny, maxz, minz)
    assert len(h) == 227, len(h)
    return h


def header14(n_points):
    """The LAS 1.4 form of `header` (375 bytes): the 64-bit point count is `n_points`."""
    h = bytearray(header(0))
    h[25] = 4
    struct.pack_into("<H", h, 94, 375)
    struct.pack_into("<I", h, 96, 375)
    h += struct.pack("<Q", 0)  # start of waveform data
    h += struct.pack("<QI", 0, 0)  # first EVLR, EVLR count
    h += struct.pack("<Q", n_points) + struct.pack("<15Q", *([0] * 15))
    assert len(h) == 375, len(h)
    return bytes(h)


def points():
    """A 40 m x 20 m road: asphalt (intensity 20) with two painted lines (200) at y = 5, 15."""
    out = []
    for i in range(0, 400, 4):
        for j in range(0, 200, 4):
            x, y = i * 0.1, j * 0.1
            paint = abs(y - 5.0) < 0.15 or abs(y - 15.0) < 0.15
            out.append((x, y, 0.2 + 0.01 * math.sin(x), 200 if paint else 20))
    return out


def record(x, y, z, intensity):
    return struct.pack(
        "<iiiHBBbBHd",
        round(x / 0.01), round(y / 0.01), round(z / 0.01), intensity, 0b00001001, 2, 0, 0, 1, 0.0,
    )


def write(name, data):
    with open(os.path.join(HERE, name), "wb") as f:
        f.write(data)


def main():
    pts = points()
    body = b"".join(record(*p) for p in pts)
    good = header(len(pts)) + body
    write("good.las", good)
    # Class 9: cut inside the header; cut inside the points; a header announcing 2^32 - 1 points.
    write("truncated_header.las", good[:100])
    write("truncated_points.las", good[: 227 + 28 * 1000 + 11])
    small = header(100) + body[: 28 * 100]
    write("huge_count.las", header(100, count_field=0xFFFFFFFF) + body[: 28 * 100])
    # LAS 1.4 announcing 10^12 points (the reader used to seek past the largest file: EINVAL).
    write("huge_count_14.las", header14(10**12) + body[: 28 * 100])
    # NaN coordinates are impossible in LAS (integers); a scale of NaN is not.
    bad_scale = bytearray(small)
    struct.pack_into("<d", bad_scale, 131, float("nan"))
    write("nan_scale.las", bytes(bad_scale))


if __name__ == "__main__":
    main()
