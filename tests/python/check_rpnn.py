"""Independent NumPy forward pass of the m34 appearance network, written from
docs/rpnn.md §3, compared with rpnn-predict's output.

usage: check_rpnn.py MODEL_DIR STENCIL_PREFIX APPEARANCE.npy [REL_TOL]

Reads MODEL_DIR/weights.safetensors with its own parser (no safetensors package), evaluates every
(voxel, channel) stencil of PREFIX_stencils.npy in float64 and checks that APPEARANCE.npy (N, 3)
agrees to REL_TOL (default 1e-5) relative. Exits non-zero on any disagreement.
"""

import json
import struct
import sys

import numpy as np

NAMES = ["W1", "b1", "W2", "b2", "A", "P", "p", "Q", "q", "D1", "d1", "D2", "d2", "D3", "d3"]


def read_safetensors(path):
    with open(path, "rb") as f:
        blob = f.read()
    (n,) = struct.unpack("<Q", blob[:8])
    header = json.loads(blob[8 : 8 + n].decode("utf-8"))
    data = blob[8 + n :]
    tensors = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        assert info["dtype"] == "F32", (name, info["dtype"])
        begin, end = info["data_offsets"]
        tensors[name] = np.frombuffer(data[begin:end], dtype="<f4").reshape(info["shape"]).astype(np.float64)
    return tensors


def relu(x):
    return np.maximum(x, 0.0)


def octants(level):
    """level: (B, 9, 3, 6, 2) -> (B, 8, 60); octant j = 4 zh + 2 yh + xh, halves per docs/rpnn.md §3.2."""
    halves = {9: ([0, 1, 2, 3, 4], [8, 7, 6, 5, 4]), 3: ([0, 1], [2, 1]), 6: ([0, 1, 2], [5, 4, 3])}
    out = []
    for zh in range(2):
        for yh in range(2):
            for xh in range(2):
                part = level[:, halves[9][zh]][:, :, halves[3][yh]][:, :, :, halves[6][xh]]
                out.append(part.reshape(level.shape[0], 60))
    return np.stack(out, axis=1)


def m34(t, stencils):
    """stencils: (B, 9 levels, 9, 3, 6, 2) -> (B,)"""
    batch = stencils.shape[0]
    h = np.zeros((batch, 480))
    for level in range(9):
        k = 2.0**level
        x = octants(stencils[:, level] * (k / 128.0))  # (B, 8, 60)
        e = relu(relu(x @ t["W1"] + t["b1"]) @ t["W2"] + t["b2"])
        u = e.reshape(batch, 480)
        a = relu(u @ t["A"] + h @ t["P"] + t["p"])
        h = relu(a @ t["Q"] + t["q"] + h)
    chunks = h.reshape(batch, 8, 60)
    d = relu(relu(relu(chunks @ t["D1"] + t["d1"]) @ t["D2"] + t["d2"]) @ t["D3"] + t["d3"])
    return d[:, :, 0].sum(axis=1)


def main():
    model, prefix, appearance = sys.argv[1:4]
    tol = float(sys.argv[4]) if len(sys.argv) > 4 else 1e-5
    t = read_safetensors(f"{model}/weights.safetensors")
    assert sorted(t) == sorted(NAMES), sorted(t)
    count = sum(v.size for v in t.values())
    assert count == 706861, count
    stencils = np.load(f"{prefix}_stencils.npy").astype(np.float64)
    n = stencils.shape[0]
    assert stencils.shape == (n, 3, 9, 9, 3, 6, 2), stencils.shape
    want = m34(t, stencils.reshape(n * 3, 9, 9, 3, 6, 2)).reshape(n, 3)
    got = np.load(appearance)
    assert got.dtype == np.float32 and got.shape == (n, 3), (got.dtype, got.shape)
    if not (want > 0).mean() > 0.5:
        print(f"check_rpnn: only {(want > 0).mean():.2f} of the outputs are positive; the check means little")
        sys.exit(1)
    diff = np.abs(got.astype(np.float64) - want)
    rel = diff / np.maximum(np.abs(want), 1e-3 * np.abs(want).max())
    worst = np.unravel_index(np.argmax(rel), rel.shape)
    print(f"check_rpnn: {n} voxels x 3 channels, max relative difference {rel.max():.3e} at {worst} "
          f"(got {got[worst]}, want {want[worst]})")
    if rel.max() > tol:
        sys.exit(1)


if __name__ == "__main__":
    main()
