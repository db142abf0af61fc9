"""What OpenVDB itself reads in a VDB file, for tests/test_vdb.py.

Run with the system Python that has Debian's ``python3-openvdb`` (``pyopenvdb``, NumPy 1),
not clfluid's environment:

    /usr/bin/python3 tests/clients/openvdb_dump.py FRAME.vdb OUT.npz

OUT.npz holds, per grid, the voxels of its index box ``(0, 0, 0)..(nx-1, ny-1, nz-1)`` as
``[z, y, x]`` float32 (``grid_NAME``; the box is the one the ``resolution`` metadata
names, or the active box's upper corner if absent), and ``info``: JSON with each grid's
name, type, class, voxel size, world position of voxel (0, 0, 0), active box, active
voxel count, the value-weighted world centroid of its active voxels, and metadata.
"""

import json
import sys

import numpy as np
import pyopenvdb as vdb


def describe(grid):
    meta = {k: grid[k] for k in grid.metadata.keys()}
    lo, hi = grid.evalActiveVoxelBoundingBox()
    if "resolution" in meta:
        shape_xyz = tuple(int(n) for n in meta["resolution"])
    else:
        shape_xyz = tuple(int(h) + 1 for h in hi)
    dense = np.zeros(shape_xyz, dtype=np.float32)
    grid.copyToArray(dense, ijk=(0, 0, 0))
    total, centroid = 0.0, np.zeros(3)
    for item in grid.citerOnValues():   # active voxels (and tiles: a tile's centre, weighted by its count)
        lo_i, hi_i = np.asarray(item.min, float), np.asarray(item.max, float)
        weight = float(item.value) * float(np.prod(hi_i - lo_i + 1))
        centroid += weight * np.asarray(grid.transform.indexToWorld(tuple((lo_i + hi_i) / 2)))
        total += weight
    info = {
        "name": grid.name,
        "type": type(grid).__name__,
        "class": grid.gridClass,
        "voxel_size": list(grid.transform.voxelSize()),
        "world_of_voxel_000": list(grid.transform.indexToWorld((0, 0, 0))),
        "active_box": [list(lo), list(hi)],
        "active_voxels": int(grid.activeVoxelCount()),
        "centroid_world": (centroid / total).tolist() if total else None,
        "metadata": meta,
    }
    return info, np.ascontiguousarray(dense.transpose(2, 1, 0))


def main(path, out):
    grids, file_meta = vdb.readAll(path)
    infos, arrays = [], {}
    for grid in grids:
        info, dense = describe(grid)
        infos.append(info)
        arrays[f"grid_{grid.name}"] = dense
    text = json.dumps({"grids": infos, "file_metadata": file_meta, "openvdb": list(vdb.LIBRARY_VERSION)}, default=str)
    np.savez(out, info=np.array(text), **arrays)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python3 openvdb_dump.py FRAME.vdb OUT.npz")
    main(sys.argv[1], sys.argv[2])
