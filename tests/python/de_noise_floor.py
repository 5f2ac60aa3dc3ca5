"""The ΔE2000 that Config D's own Monte Carlo noise alone gives: D against D plus Gaussian noise
of D's per-voxel standard error, which is what a perfect prediction would score against D.

    .venv/bin/python tests/python/de_noise_floor.py out/<v>/config-d/appearance.npy ...

Writes each noisy copy to a temporary folder and prints `metrics`' ΔE2000 mean of each (the metrics tool does
the CIEDE2000, so this check shares only the noise model with the pipeline).
"""
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

root = Path(__file__).resolve().parents[2]
metrics = root / "target/release/metrics"
rng = np.random.default_rng(1)
with tempfile.TemporaryDirectory() as tmp:
    for path in map(Path, sys.argv[1:]):
        d = np.load(path)
        stderr = np.load(path.with_name(path.stem + ".stderr.npy"))
        noisy = path.parent.name + ".npy"
        np.save(Path(tmp) / noisy, (d + rng.standard_normal(d.shape) * stderr).astype(np.float32))
        out = Path(tmp) / "m.json"
        subprocess.run([metrics, "--reference", path, "--prediction", Path(tmp) / noisy, "--json", out],
                       check=True, capture_output=True)
        m = json.loads(out.read_text())
        print(f"{path}: mean stderr {stderr.mean():.4f}, ΔE2000 of the noise alone {m['de2000']['mean']:.2f}")
