"""What OpenVDB itself reads in a VDB file, for tests/test_vdb.py.

Run with the system Python that has Debian's ``python3-openvdb`` (``pyopenvdb``, NumPy 1),
not clfluid's environment:

    /usr/bin/python3 tests/clients/openvdb_dump.py FRAME.vdb OUT.npz

OUT.npz holds, per grid, the voxels of its index box ``(0, 0, 0)..(nx-1, ny-1, nz-1)`` as
``[z, y, x]`` float32 (``grid_NAME``; the box is the one the ``resolution`` metadata
names, or the active box's upper corner if absent), and ``info``: JSON with each grid's
name, type, class, voxel size, world position of voxel (0, 0, 0), active box, active
voxel count, the value-weighted world centroid of its voxels, and metadata.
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
    # the value-weighted mean index of the voxels, then OpenVDB's own (affine) index -> world map
    total = float(dense.sum(dtype=np.float64))
    centroid = None
    if total:
        ijk = [float((dense.sum(axis=tuple(b for b in range(3) if b != a), dtype=np.float64) * np.arange(n)).sum()
                     / total) for a, n in enumerate(dense.shape)]
        centroid = list(grid.transform.indexToWorld(tuple(ijk)))
    info = {
        "name": grid.name,
        "type": type(grid).__name__,
        "class": grid.gridClass,
        "voxel_size": list(grid.transform.voxelSize()),
        "world_of_voxel_000": list(grid.transform.indexToWorld((0, 0, 0))),
        "active_box": [list(lo), list(hi)],
        "active_voxels": int(grid.activeVoxelCount()),
        "centroid_world": centroid,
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
