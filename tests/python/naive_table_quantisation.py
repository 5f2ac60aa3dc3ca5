"""How much of the naive baseline's error is its mixture table's coarseness (docs/optimize.md §6).

    .venv/bin/python tests/python/naive_table_quantisation.py out/<v>/optimize [steps ...]

From the run's target.npy and the mixture table its optimize.json names, with a CIEDE2000 of its
own (Sharma, Wu and Dalal 2005), independent of `metrics`:

- the share of the targets inside the convex hull (linear RGB) of the measured mixtures: whether
  the printer's gamut, as homogeneous mixtures, holds them;
- the mean ΔE2000 from each target to the nearest measured mixture: report.json's `naive_table`,
  checked, where the run's baseline picked from the measured table (optimize.json's naive_steps
  absent, 0 or the table's own steps); a run with `--naive-steps N` picked from the table
  interpolated on 1/N (in K/S or in appearance, as `--naive-interpolation` says), and its
  `naive_table` is shown beside the grid-1/N line of the same space below, which interpolates
  over scipy's Delaunay triangulation rather than optimize-print's Kuhn
  triangulation (the grid's points are degenerate for Delaunay, so the two differ a little);
- for finer simplex grids (default 8, 12, 16), the same against a table interpolated from the
  measured one, piecewise-linearly over the fractions, either of the appearance itself or of its
  Kubelka-Munk K/S = (1 - R)^2 / 2R. An estimate of what a finer or interpolating table would
  leave, not a measurement: the two interpolations bracket a curve that is steep near white.
"""
import json
import sys
from pathlib import Path

import numpy as np
from scipy.interpolate import LinearNDInterpolator
from scipy.spatial import Delaunay


def lab(rgb):
    m = np.array([[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750],
                  [0.0193339, 0.1191920, 0.9503041]])
    xyz = rgb @ m.T / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(np.maximum(xyz, 0)), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], -1)


def de2000(l1, l2):
    L1, a1, b1 = np.moveaxis(l1, -1, 0)
    L2, a2, b2 = np.moveaxis(l2, -1, 0)
    cbar = (np.hypot(a1, b1) + np.hypot(a2, b2)) / 2
    g = 0.5 * (1 - np.sqrt(cbar**7 / (cbar**7 + 25.0**7)))
    a1p, a2p = (1 + g) * a1, (1 + g) * a2
    c1p, c2p = np.hypot(a1p, b1), np.hypot(a2p, b2)
    h1 = np.degrees(np.arctan2(b1, a1p)) % 360
    h2 = np.degrees(np.arctan2(b2, a2p)) % 360
    zero = c1p * c2p == 0
    dh = h2 - h1
    dh = np.where(dh > 180, dh - 360, np.where(dh < -180, dh + 360, dh))
    dh = np.where(zero, 0, dh)
    dH = 2 * np.sqrt(c1p * c2p) * np.sin(np.radians(dh / 2))
    lbar, cbarp, hsum = (L1 + L2) / 2, (c1p + c2p) / 2, h1 + h2
    hbar = np.where(zero, hsum, np.where(np.abs(h1 - h2) <= 180, hsum / 2,
                                         np.where(hsum < 360, (hsum + 360) / 2, (hsum - 360) / 2)))
    t = (1 - 0.17 * np.cos(np.radians(hbar - 30)) + 0.24 * np.cos(np.radians(2 * hbar))
         + 0.32 * np.cos(np.radians(3 * hbar + 6)) - 0.20 * np.cos(np.radians(4 * hbar - 63)))
    rt = -np.sin(np.radians(60 * np.exp(-(((hbar - 275) / 25) ** 2)))) * 2 * np.sqrt(cbarp**7 / (cbarp**7 + 25.0**7))
    sl = 1 + 0.015 * (lbar - 50) ** 2 / np.sqrt(20 + (lbar - 50) ** 2)
    sc, sh = 1 + 0.045 * cbarp, 1 + 0.015 * cbarp * t
    dl, dc = (L2 - L1) / sl, (c2p - c1p) / sc
    return np.sqrt(dl**2 + dc**2 + (dH / sh) ** 2 + rt * dc * (dH / sh))


def nearest_de(targets_lab, table_lab, block=256):
    best = np.full(len(targets_lab), np.inf)
    for j in range(0, len(table_lab), block):
        best = np.minimum(best, de2000(targets_lab[:, None, :], table_lab[None, j:j + block, :]).min(1))
    return best


def grid(steps):
    s = steps
    return np.array([[c, m, y, k, s - c - m - y - k] for c in range(s + 1) for m in range(s + 1 - c)
                     for y in range(s + 1 - c - m) for k in range(s + 1 - c - m - y)], float) / s


run = Path(sys.argv[1])
summary = json.loads((run / "optimize.json").read_text())
table_file = json.loads(Path(summary["mixtures"]).read_text())
table = table_file["mixtures"]
naive_steps = summary.get("naive_steps", 0)
refined_run = naive_steps not in (0, table_file["steps"])
naive_space = {"appearance": "appearance", "ks": "K/S"}[summary.get("naive_interpolation", "appearance")]
steps = [int(s) for s in sys.argv[2:]] or sorted({8, 12, 16} | ({naive_steps} if refined_run else set()))
fractions = np.array([m["fractions"] for m in table])
appearance = np.array([m["appearance"] for m in table])
target = np.load(run / "target.npy").astype(np.float64)
judged = np.load(run / "judged.npy")
target_lab = lab(target[judged])

inside = Delaunay(appearance).find_simplex(target) >= 0
print(f"{len(target)} targets; inside the hull of the {len(table)} measured mixtures: {inside.mean():.3f}")
measured = nearest_de(target_lab, lab(appearance))
report = json.loads((run / "report.json").read_text()).get("naive_table")
print(f"nearest measured mixture: ΔE2000 mean {measured.mean():.2f}, p95 {np.percentile(measured, 95):.2f}"
      + (f" (report.json naive_table: {report['mean']:.2f})" if report and not refined_run else ""))
if report and not refined_run:
    assert abs(report["mean"] - measured.mean()) < 0.01, "report.json naive_table disagrees"

km = lambda r: (1 - r) ** 2 / (2 * r)
km_inverse = lambda q: 1 + q - np.sqrt(q * q + 2 * q)
linear = LinearNDInterpolator(fractions[:, :4], appearance)
ks = LinearNDInterpolator(fractions[:, :4], km(np.maximum(appearance, 1e-4)))
for s in steps:
    g = grid(s)[:, :4]
    for name, values in [("appearance", linear(g)), ("K/S", km_inverse(np.maximum(ks(g), 0)))]:
        d = nearest_de(target_lab, lab(values))
        beside = (f" (report.json naive_table: {report['mean']:.2f})"
                  if report and refined_run and s == naive_steps and name == naive_space else "")
        print(f"grid 1/{s} ({len(g)} mixtures), interpolated in {name}: ΔE2000 mean {d.mean():.2f}, "
              f"p95 {np.percentile(d, 95):.2f}{beside}")
