#!/usr/bin/env python3
"""Open a region's crop images with GDAL (through rasterio) and print the CRS and the affine
transform GDAL reads from the files dagmap writes beside each PNG (.pgw, .prj, .png.aux.xml),
beside the crop's grid from plan.json (docs/survey.md, "GIS-ready rasters").

Usage: python -m venv v && v/bin/pip install rasterio && v/bin/python tests/gdal_check.py REGION
"""
import json, sys, rasterio
from rasterio.transform import Affine
region = sys.argv[1]
plan = json.load(open(f"{region}/plan.json"))
for c in plan["crops"][:3]:
    k = c["index"]
    with rasterio.open(f"{region}/crops/{k:05d}.png") as ds:
        t = ds.transform
        g = c["grid"]
        print(k, ds.crs.to_epsg() if ds.crs else None, ds.width, ds.height, [round(v, 4) for v in (t.c, t.f, t.a, t.b, t.d, t.e)])
        # world of pixel corner (0,0) and (w,h) by rasterio vs our grid origin
        print("  corner (0,0):", t * (0, 0), " corner (w,h):", t * (ds.width, ds.height))
    print("  grid:", {k2: g[k2] for k2 in g if k2 != "width" and k2 != "height"})
