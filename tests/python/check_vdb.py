#!/usr/bin/python3
"""OpenVDB's own reader (pyopenvdb, OpenVDB 10) as the oracle for the .vdb files of `to-vdb`.

    check_vdb.py check SPEC.json     read every file of the spec with pyopenvdb and compare
    check_vdb.py fixtures OUT_DIR    write label grids with OpenVDB itself (for our reader)

SPEC.json: {"files": [{"path": ..., "compression": "zip"|"none", "grids": [{"name", "type"
("FloatGrid"|"Vec3SGrid"), "class", "voxel_size" [x, y, z], "background" (number or [3]),
"positions" (.npy int32 (N, 3) index x, y, z), "values" (.npy float32 (N,) or (N, 3))}]}]}.
A file must hold exactly the listed grids; each grid exactly the listed active voxels (no tiles)
with exactly the listed float32 values. Prints one JSON line of what was confirmed; exits 1 with
the first mismatch otherwise. Run with /usr/bin/python3 (Debian's python3-openvdb).
"""

import json
import sys

import numpy as np
import pyopenvdb as vdb


def fail(msg):
    print(f"check_vdb: {msg}", file=sys.stderr)
    sys.exit(1)


def check_grid(path, grid, meta, want):
    name = want["name"]
    where = f"{path}: grid {name!r}"
    if type(grid).__name__ != want["type"]:
        fail(f"{where}: type {type(grid).__name__}, expected {want['type']}")
    if grid.gridClass != want["class"]:
        fail(f"{where}: class {grid.gridClass!r}, expected {want['class']!r}")
    vs = np.array(grid.transform.voxelSize())
    if not np.array_equal(vs, np.array(want["voxel_size"], dtype=np.float64)):
        fail(f"{where}: voxel size {vs}, expected {want['voxel_size']}")
    # world = index · voxel size: no translation, no rotation.
    world = np.array(grid.transform.indexToWorld((3, 5, 7)))
    if not np.allclose(world, vs * [3, 5, 7], rtol=1e-15, atol=0):
        fail(f"{where}: index (3, 5, 7) maps to {world}, expected {vs * [3, 5, 7]}")
    bg = np.array(grid.background, dtype=np.float32)
    if not np.array_equal(bg, np.array(want["background"], dtype=np.float32)):
        fail(f"{where}: background {grid.background}, expected {want['background']}")

    ijk = np.load(want["positions"]).astype(np.int64)
    values = np.load(want["values"])
    n = len(ijk)
    if grid.activeVoxelCount() != n:
        fail(f"{where}: {grid.activeVoxelCount()} active voxels, expected {n}")
    if grid.nodeLog2Dims() != (0, 5, 4, 3):  # root, then 32³, 16³ and 8³ nodes
        fail(f"{where}: tree {grid.nodeLog2Dims()}, expected (0, 5, 4, 3)")
    got_ijk = np.empty((n, 3), np.int64)
    got_val = np.empty((n,) + values.shape[1:], np.float32)
    i = 0
    for item in grid.citerOnValues():
        if item["count"] != 1:
            fail(f"{where}: an active tile of {item['count']} voxels at {item['min']}")
        if i == n:
            fail(f"{where}: more active voxels than the {n} counted")
        got_ijk[i] = item["min"]
        got_val[i] = item["value"]
        i += 1
    if i != n:
        fail(f"{where}: iterated {i} active voxels, expected {n}")
    order_got = np.lexsort(got_ijk.T[::-1])
    order_want = np.lexsort(ijk.T[::-1])
    if not np.array_equal(got_ijk[order_got], ijk[order_want]):
        fail(f"{where}: the active voxels differ from the expected positions")
    a, b = got_val[order_got], values[order_want].astype(np.float32)
    if not np.array_equal(a, b):
        k = int(np.argwhere(a != b)[0][0])
        fail(f"{where}: value at {ijk[order_want][k]} is {a[k]}, expected {b[k]}")

    # The statistics metadata as the writer stored it (read without the tree).
    if meta.get("file_voxel_count") != n:
        fail(f"{where}: file_voxel_count {meta.get('file_voxel_count')}, expected {n}")
    if n and (tuple(meta.get("file_bbox_min", ())) != tuple(ijk.min(0)) or tuple(meta.get("file_bbox_max", ())) != tuple(ijk.max(0))):
        fail(f"{where}: file_bbox {meta.get('file_bbox_min')}..{meta.get('file_bbox_max')} differs from the voxels'")
    if not meta.get("file_mem_bytes", 0) > 0:
        fail(f"{where}: no file_mem_bytes")
    if want["type"] == "Vec3SGrid" and grid.vectorType != "invariant":
        fail(f"{where}: vector type {grid.vectorType!r}, expected 'invariant'")
    return n


def check(spec_path):
    with open(spec_path) as f:
        spec = json.load(f)
    summary = {"files": 0, "grids": 0, "voxels": 0, "library": ".".join(map(str, vdb.LIBRARY_VERSION))}
    for entry in spec["files"]:
        path = entry["path"]
        grids, file_meta = vdb.readAll(path)
        metas = {m.name: m.metadata for m in vdb.readAllGridMetadata(path)}
        names = sorted(g.name for g in grids)
        want_names = sorted(g["name"] for g in entry["grids"])
        if names != want_names:
            fail(f"{path}: grids {names}, expected {want_names}")
        by_name = {g.name: g for g in grids}
        for want in entry["grids"]:
            meta = metas[want["name"]]
            if meta.get("file_compression") != entry["compression"]:
                fail(f"{path}: grid {want['name']!r} file_compression {meta.get('file_compression')!r}, expected {entry['compression']!r}")
            summary["voxels"] += check_grid(path, by_name[want["name"]], meta, want)
            summary["grids"] += 1
        summary["files"] += 1
    print(json.dumps(summary))


def fixtures(out):
    """Label grids as OpenVDB writes them (Blosc + active mask compression, its own maps)."""
    rng = np.random.default_rng(7)
    cases = []

    # An anisotropic ScaleMap (the common case for printer voxels) over a float label grid.
    g = vdb.FloatGrid(5.0)
    g.name = "labels"
    vs = [25.4 / 600, 25.4 / 300, 0.027]
    g.transform = vdb.createLinearTransform([[vs[0], 0, 0, 0], [0, vs[1], 0, 0], [0, 0, vs[2], 0], [0, 0, 0, 1]])
    acc = g.getAccessor()
    voxels = []
    for _ in range(400):
        ijk = tuple(int(c) for c in rng.integers([3, 2, 4], [40, 20, 30]))
        label = float(rng.integers(0, 5))
        acc.setValueOn(ijk, label)
        voxels.append(ijk)
    other = vdb.FloatGrid(0.0)  # a second grid that the reader must pass over
    other.name = "density"
    other.getAccessor().setValueOn((0, 0, 0), 0.5)
    vdb.write(f"{out}/scalemap_labels.vdb", grids=[other, g])
    cases.append(("scalemap_labels.vdb", g))

    # A uniform ScaleTranslateMap with a translation, and an active 8³ tile inside a 16³ node
    # (pyopenvdb has no Int32Grid; int32 grids are tested with our own writer).
    h = vdb.FloatGrid(5.0)
    h.name = "material"
    h.transform = vdb.createLinearTransform([[0.05, 0, 0, 0], [0, 0.05, 0, 0], [0, 0, 0.05, 0], [1.0, -2.0, 0.5, 1]])
    h.fill((8, 16, 24), (15, 23, 31), 4.0, True)  # one whole leaf: stored as a tile
    hacc = h.getAccessor()
    for ijk in [(2, 3, 4), (30, 3, 9), (10, 40, 12)]:
        hacc.setValueOn(ijk, 1.0)
    h.prune()
    vdb.write(f"{out}/tile_labels.vdb", grids=[h])
    cases.append(("tile_labels.vdb", h))

    report = []
    for file, grid in cases:
        items = []
        tiles = 0
        for item in grid.citerOnValues():
            lo, hi = item["min"], item["max"]
            tiles += item["count"] > 1
            for x in range(lo[0], hi[0] + 1):
                for y in range(lo[1], hi[1] + 1):
                    for z in range(lo[2], hi[2] + 1):
                        items.append([x, y, z, int(item["value"])])
        m = grid.transform
        report.append({
            "file": file,
            "map": m.typeName,
            "voxel_size": list(m.voxelSize()),
            "translation": list(m.indexToWorld((0, 0, 0))),
            "voxels": items,
            "tiles": tiles,
        })
    with open(f"{out}/fixtures.json", "w") as f:
        json.dump(report, f)
    print(json.dumps([{k: r[k] for k in ("file", "map", "tiles")} for r in report]))


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "check":
        check(sys.argv[2])
    elif len(sys.argv) == 3 and sys.argv[1] == "fixtures":
        fixtures(sys.argv[2])
    else:
        fail(__doc__)
