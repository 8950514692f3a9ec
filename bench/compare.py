#!/usr/bin/env python3
"""The reference side of `facenorm bench`: the same work through OpenCV and
scikit-image, timed the same way (median of N runs, ms per image).

    python3 -m venv bench/.venv
    bench/.venv/bin/pip install opencv-python-headless scikit-image
    bench/.venv/bin/python bench/compare.py --faces ../shared/data/faces/frl_london_neutral \
        --threads 2 --out bench/reference.json
    ./target/release/facenorm bench --reference bench/reference.json

Rows (keys of the JSON, read by `facenorm bench --reference`):
  opencv.decode               cv2.imread of 001_03.jpg, 1 thread
  opencv.warp_affine          cv2.warpAffine, similarity map, bilinear, 4 channels, 1350² → 1024²
  opencv.pipeline.similarity  decode + similarity fit + warpAffine + accumulate, per image, over the set
  opencv.pipeline.tps         decode + TPS map evaluated at every pixel (numpy) + cv2.remap + accumulate
  opencv.tps_shape            cv2.createThinPlateSplineShapeTransformer warpImage (needs a contrib build; skipped if absent)
  skimage.tps                 skimage.transform.ThinPlateSplineTransform + skimage.transform.warp
  opencv.tps_grid8            TPS map on an 8 px grid, cv2.resize upsampled, cv2.remap; its max map error is printed

The maps are fitted the way facenorm fits them: the dlib 68 points of each
face (dlib68_wide.csv) to the ibug68 template placed on the canvas, which
this script reads from templates/ibug68.txt (its `x y` point lines).
Kept out of CI: it needs a virtual environment with network access.
"""
import argparse
import csv
import json
import math
import os
import statistics
import sys
import time

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def median_ms(fn, runs):
    t = []
    for _ in range(runs):
        s = time.perf_counter()
        fn()
        t.append((time.perf_counter() - s) * 1e3)
    return statistics.median(t)


def read_dlib(faces):
    rows = []
    with open(os.path.join(faces, "dlib68_wide.csv"), newline="") as f:
        for r in csv.DictReader(f):
            pts = np.array([[float(r[f"x{i}"]), float(r[f"y{i}"])] for i in range(68)])
            rows.append((os.path.join(faces, r["image"]), pts))
    rows.sort()
    return rows


def read_template(size):
    """ibug68's points, scaled and centred onto a size² canvas as
    facenorm's `--size` placement does (aspect kept, pixel centres)."""
    pts, w, h, body = [], None, None, False
    with open(os.path.join(ROOT, "templates", "ibug68.txt")) as f:
        for line in f:
            s = line.split("#")[0].split()
            if not s:
                continue
            if s[0] == "canvas:":
                w, h = (float(v) for v in s[1].split("x"))
            elif s[0] == "points:":
                body = True
            elif body:
                pts.append([float(s[0]), float(s[1])])
    p = np.array(pts[-68:])
    if w is None:
        w, h = p[:, 0].max() + 1, p[:, 1].max() + 1
    s = min(size / w, size / h)
    ox, oy = (size - s * w) / 2, (size - s * h) / 2
    return s * (p + 0.5) + [ox, oy] - 0.5


def similarity(src, dst):
    """Least-squares similarity (Umeyama, no reflection) mapping src → dst, 2×3."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    cov = b.T @ a / len(src)
    u, d, vt = np.linalg.svd(cov)
    sgn = np.diag([1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ sgn @ vt
    scale = (d * np.diag(sgn)).sum() / (a ** 2).sum() * len(src)
    t = md - scale * r @ ms
    return np.hstack([scale * r, t[:, None]])


def tps_fit(ctrl, target):
    """Thin-plate map ctrl → target (r² log r), exact. Returns a function of (x, y) arrays."""
    n = len(ctrl)
    d2 = ((ctrl[:, None, :] - ctrl[None, :, :]) ** 2).sum(-1)
    k = np.where(d2 > 0, 0.5 * d2 * np.log(np.maximum(d2, 1e-300)), 0.0)
    p = np.hstack([np.ones((n, 1)), ctrl])
    a = np.zeros((n + 3, n + 3))
    a[:n, :n], a[:n, n:], a[n:, :n] = k, p, p.T
    b = np.zeros((n + 3, 2))
    b[:n] = target
    sol = np.linalg.solve(a, b)
    w, aff = sol[:n], sol[n:]

    def f(x, y):
        u = aff[0, 0] + aff[1, 0] * x + aff[2, 0] * y
        v = aff[0, 1] + aff[1, 1] * x + aff[2, 1] * y
        for (cx, cy), (wu, wv) in zip(ctrl, w):
            r2 = (x - cx) ** 2 + (y - cy) ** 2
            g = 0.5 * r2 * np.log(np.maximum(r2, 1e-300))
            u += wu * g
            v += wv * g
        return u, v

    return f


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--faces", default=os.path.join(ROOT, "..", "shared", "data", "faces", "frl_london_neutral"))
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--images", type=int, default=0, help="faces in the pipeline rows (0: all)")
    ap.add_argument("--out", default=os.path.join(HERE, "reference.json"))
    a = ap.parse_args()
    cv2.setNumThreads(a.threads)
    size = a.size
    faces = read_dlib(a.faces)
    if a.images:
        faces = faces[: a.images]
    tmpl = read_template(size)
    out = {}
    path0, pts0 = faces[0]

    cv2.setNumThreads(1)
    out["opencv.decode"] = median_ms(lambda: cv2.imread(path0, cv2.IMREAD_COLOR), a.runs)
    cv2.setNumThreads(a.threads)
    img = cv2.cvtColor(cv2.imread(path0, cv2.IMREAD_COLOR), cv2.COLOR_BGR2BGRA)
    # Backward map canvas → source, as facenorm's; warpAffine takes it with WARP_INVERSE_MAP.
    m = similarity(tmpl, pts0)
    out["opencv.warp_affine"] = median_ms(
        lambda: cv2.warpAffine(img, m, (size, size), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP), a.runs)

    gy, gx = np.mgrid[0:size, 0:size].astype(np.float64)

    def pipeline(mode):
        acc = np.zeros((size, size, 4), np.float64)
        for p, pts in faces:
            im = cv2.cvtColor(cv2.imread(p, cv2.IMREAD_COLOR), cv2.COLOR_BGR2BGRA)
            if mode == "similarity":
                w = cv2.warpAffine(im, similarity(tmpl, pts), (size, size),
                                   flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
            else:
                u, v = tps_fit(tmpl, pts)(gx, gy)
                w = cv2.remap(im, u.astype(np.float32), v.astype(np.float32), cv2.INTER_LINEAR)
            acc += w
        return acc

    n = len(faces)
    runs_p = max(1, min(a.runs, 3))
    out["opencv.pipeline.similarity"] = median_ms(lambda: pipeline("similarity"), runs_p) / n
    sub = faces[: max(1, min(n, 10))]
    saved, faces = faces, sub
    out["opencv.pipeline.tps"] = median_ms(lambda: pipeline("tps"), 1) / len(sub)
    faces = saved

    # Single-image TPS variants on face 0.
    f = tps_fit(tmpl, pts0)
    try:
        tr = cv2.createThinPlateSplineShapeTransformer()
        matches = [cv2.DMatch(i, i, 0) for i in range(68)]
        tr.estimateTransformation(pts0.reshape(1, -1, 2).astype(np.float32),
                                  tmpl.reshape(1, -1, 2).astype(np.float32), matches)
        out["opencv.tps_shape"] = median_ms(lambda: tr.warpImage(img), max(1, min(a.runs, 3)))
    except AttributeError:
        print("note: cv2.createThinPlateSplineShapeTransformer absent (needs opencv-contrib); skipped", file=sys.stderr)

    try:
        from skimage.transform import ThinPlateSplineTransform, warp

        rgb = img[:, :, :3].astype(np.float64) / 255.0
        # Maps canvas → source: warp's inverse map.
        if hasattr(ThinPlateSplineTransform, "from_estimate"):
            t = ThinPlateSplineTransform.from_estimate(tmpl, pts0)
        else:
            t = ThinPlateSplineTransform()
            t.estimate(tmpl, pts0)
        out["skimage.tps"] = median_ms(lambda: warp(rgb, t, output_shape=(size, size), order=1), 1)
    except (ImportError, AttributeError) as e:
        print(f"note: scikit-image TPS unavailable ({e}); skipped", file=sys.stderr)

    gx8, gy8 = (gx / 8).astype(np.float32), (gy / 8).astype(np.float32)

    def grid8():
        # The map at every 8th pixel centre, bilinearly interpolated (node
        # i at pixel 8i) by cv2.remap of the node grid, then the image remap.
        step = 8
        n = size // step + 2
        yy, xx = np.mgrid[0:n, 0:n].astype(np.float64) * step
        u, v = f(xx, yy)
        uu = cv2.remap(u.astype(np.float32), gx8, gy8, cv2.INTER_LINEAR)
        vv = cv2.remap(v.astype(np.float32), gx8, gy8, cv2.INTER_LINEAR)
        return cv2.remap(img, uu, vv, cv2.INTER_LINEAR), uu, vv

    out["opencv.tps_grid8"] = median_ms(lambda: grid8(), a.runs)
    _, uu, vv = grid8()
    ue, ve = f(gx, gy)
    err = float(np.sqrt((uu - ue) ** 2 + (vv - ve) ** 2).max())
    print(f"opencv.tps_grid8: max map error {err:.3f} px", file=sys.stderr)

    with open(a.out, "w") as fh:
        json.dump(out, fh, indent=1, sort_keys=True)
    for k, v in sorted(out.items()):
        print(f"{k:32s} {v:9.2f} ms")
    print(f"wrote {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
