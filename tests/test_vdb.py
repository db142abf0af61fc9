"""OpenVDB frames (clfluid.io.formats.vdb): the round trip, two readers independent of the
writer (OpenVDB itself through Debian's python3-openvdb, and tinyvdb), the orientation in
world space, clear errors with nothing left on disk, and Blender rendering an exported
sequence (slow)."""

import json
import shlex
import shutil
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from clfluid.errors import DiskFullError
from clfluid.io.formats.vdb import VdbError, export_vdb_sequence, read_vdb, write_vdb
from clfluid.io.frames import FrameError, list_frames, read_frame
from tests.test_faults import small_disk  # noqa: F401  (a fixture: a 160 KiB tmpfs)

REPO = Path(__file__).resolve().parents[1]
CLIENTS = REPO / "tests" / "clients"
#: Debian's python3-openvdb is built for the system Python (NumPy 1), not this environment's
SYSTEM_PYTHON = "/usr/bin/python3"


@lru_cache(maxsize=1)
def openvdb_python():
    """The system Python when it can import pyopenvdb, else None."""
    if not Path(SYSTEM_PYTHON).is_file():
        return None
    r = subprocess.run([SYSTEM_PYTHON, "-c", "import pyopenvdb"], capture_output=True)
    return SYSTEM_PYTHON if r.returncode == 0 else None


needs_openvdb = pytest.mark.skipif(openvdb_python() is None, reason="OpenVDB's Python module (Debian python3-openvdb) "
                                   "is not installed for /usr/bin/python3")


def openvdb_reads(path: Path, tmp_path: Path):
    """(info, arrays) of what OpenVDB itself reads in ``path`` (tests/clients/openvdb_dump.py)."""
    out = tmp_path / f"{path.stem}.openvdb.npz"
    r = subprocess.run([openvdb_python(), str(CLIENTS / "openvdb_dump.py"), str(path), str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"OpenVDB could not read {path}:\n{r.stderr[-3000:]}"
    with np.load(out) as z:
        info = json.loads(str(z["info"]))
        arrays = {k[len("grid_"):]: z[k] for k in z.files if k.startswith("grid_")}
    return info, arrays


def tinyvdb_reads(path: Path):
    """{name: (array [z, y, x], world of voxel 0, voxel size, transform)} as tinyvdb (a C
    reader) reads ``path``, over the index box of the frame's resolution."""
    import tinyvdb

    f = tinyvdb.open(str(path))
    f.read_grids()
    out = {}
    for i in range(f.grid_count):
        g = f.grid(i)
        nx, ny, nz = (int(n) for n in g.metadata["resolution"])
        dense = g.materialize_dense((0, 0, 0), (nx, ny, nz))     # upper corner exclusive
        out[g.name] = (np.asarray(dense), tuple(dense.origin), dense.voxel_size, g.transform)
    return out


def smoke_like(rng, shape):
    """A float32 field with the structure of smoke: exact zeros over most of the grid,
    values of several magnitudes elsewhere (subnormals too)."""
    d = rng.random(shape, dtype=np.float32) ** 3
    d[rng.random(shape) < 0.6] = 0.0
    d.flat[::97] = np.float32(1e-40)
    return d


@pytest.fixture(scope="module")
def run(tmp_path_factory, rt):
    """A small wind simulation with its velocity saved (read only by the tests)."""
    from clfluid.config.simulation import load_simulation_config
    from clfluid.sim.runner import run_simulation

    out = tmp_path_factory.mktemp("vdb") / "wind"
    config = load_simulation_config(REPO / "experiments" / "simulations" / "wind_quick.yaml",
                                    ["time.steps=12", "output.save_velocity=true"])
    run_simulation(config, out, rt, progress=False)
    return out


def last_frames(run, n=2):
    return [int(p.stem.split("_")[1]) for p in list_frames(run)][-n:]


# --- the writer and its reader ---------------------------------------------------------------

def test_round_trip_is_exact_with_density_first(tmp_path, rng):
    shape = (7, 11, 13)
    d = smoke_like(rng, shape)
    vel = {n: rng.standard_normal(shape).astype(np.float32) for n in ("vx", "vy", "vz")}
    path = write_vdb(tmp_path / "density_0003.vdb", {"vz": vel["vz"], "density": d, "vx": vel["vx"], "vy": vel["vy"]},
                     voxel_size=0.02, time=0.12, frame=3, metadata={"step": 40, "source": "test"})
    fields, h, meta = read_vdb(path)
    assert list(fields) == ["density", "vz", "vx", "vy"]
    np.testing.assert_array_equal(fields["density"], d)
    for name, comp in vel.items():
        assert fields[name].dtype == np.float32
        np.testing.assert_array_equal(fields[name], comp)
    assert h == 0.02
    assert meta == {"frame": 3, "time": 0.12, "step": 40.0, "source": "test"}
    assert [p.name for p in tmp_path.iterdir()] == ["density_0003.vdb"]      # no temporary left
    # a different field reads back different: the comparison above can fail
    path2 = write_vdb(tmp_path / "b.vdb", {"density": np.roll(d, 1, axis=2)}, voxel_size=0.02, time=0, frame=0)
    assert not np.array_equal(read_vdb(path2)[0]["density"], d)


def test_an_empty_frame_and_a_full_one_round_trip(tmp_path):
    zero = np.zeros((5, 6, 9), np.float32)
    full = np.full((5, 6, 9), -2.5, np.float32)
    for name, a in (("zero", zero), ("full", full)):
        fields, h, _ = read_vdb(write_vdb(tmp_path / f"{name}.vdb", {"density": a}, voxel_size=(0.1, 0.1, 0.1),
                                          time=0, frame=0))
        np.testing.assert_array_equal(fields["density"], a)
        assert fields["density"].shape == (5, 6, 9) and h == pytest.approx(0.1)


def test_a_simulated_run_exports_and_reads_back_exactly(run, tmp_path):
    wanted = last_frames(run, 3)
    paths = export_vdb_sequence(run, tmp_path / "vdb", frames=wanted)
    assert [p.name for p in paths] == [f"density_{i:04d}.vdb" for i in wanted]
    for p, src in zip(paths, (list_frames(run)[i] for i in wanted)):
        fr = read_frame(src, velocity=True)
        fields, h, meta = read_vdb(p)
        assert list(fields) == ["density", "vx", "vy", "vz"]
        np.testing.assert_array_equal(fields["density"], fr.density)
        for name in ("vx", "vy", "vz"):
            np.testing.assert_array_equal(fields[name], fr.velocity[name])
        assert fr.density.any() and h == pytest.approx(fr.voxel_size[0], rel=1e-7)
        assert (meta["frame"], meta["time"], meta["step"]) == (fr.frame, pytest.approx(fr.time), fr.step)
    with pytest.raises(FrameError, match=r"has frames 0\.\.\d+; no frame \[99999\]"):
        export_vdb_sequence(run, tmp_path / "more", frames=[wanted[0], 99999])
    assert not (tmp_path / "more").exists()             # checked before anything is written
    assert export_vdb_sequence(run, tmp_path / "none", frames=[]) == []


# --- independent readers ------------------------------------------------------------------

@needs_openvdb
def test_openvdb_itself_reads_the_values_voxel_size_grids_and_metadata(run, tmp_path):
    index = last_frames(run, 1)[0]
    fr = read_frame(list_frames(run)[index], velocity=True)
    path = export_vdb_sequence(run, tmp_path, frames=[index])[0]
    info, arrays = openvdb_reads(path, tmp_path)
    grids = {g["name"]: g for g in info["grids"]}
    assert list(grids) == ["density", "vx", "vy", "vz"]
    expected = {"density": fr.density, **fr.velocity}
    h = fr.voxel_size[0]
    for name, g in grids.items():
        assert g["type"] == "FloatGrid"
        assert arrays[name].shape == fr.density.shape
        np.testing.assert_array_equal(arrays[name], expected[name], err_msg=f"grid {name}")
        assert g["voxel_size"] == pytest.approx([h] * 3, rel=1e-12)
        assert g["world_of_voxel_000"] == pytest.approx([h / 2] * 3, rel=1e-12)
        assert g["metadata"]["time"] == pytest.approx(fr.time) and g["metadata"]["frame"] == fr.frame
        assert g["metadata"]["resolution"] == list(fr.density.shape[::-1])
    assert grids["density"]["class"] == "fog volume"
    assert grids["density"]["active_voxels"] == np.count_nonzero(fr.density)


def test_tinyvdb_reads_the_values_and_transform(tmp_path, rng):
    # tinyvdb 0.9 reads at most 64 leaves (8^3 voxels each) of a grid, of OpenVDB's own
    # files too, so it checks small fields here; OpenVDB above checks a simulated frame
    shape = (7, 11, 13)
    fields = {"density": smoke_like(rng, shape), "vx": rng.standard_normal(shape).astype(np.float32)}
    h = 0.0096
    path = write_vdb(tmp_path / "density_0000.vdb", fields, voxel_size=h, time=0.5, frame=0)
    got = tinyvdb_reads(path)
    assert list(got) == ["density", "vx"]
    for name, (a, origin, vs, transform) in got.items():
        np.testing.assert_array_equal(a, fields[name], err_msg=name)
        assert transform["voxel_size"] == pytest.approx((h,) * 3, rel=1e-12)
        assert transform["translation"] == pytest.approx((h / 2,) * 3, rel=1e-12)
        # the dense box it hands out carries them as float32
        assert vs == pytest.approx(h, rel=1e-7) and origin == pytest.approx((h / 2,) * 3, rel=1e-7)


def blob_field():
    """A (nz, ny, nx) = (6, 10, 14) field holding one blob of two cells at high x, high y,
    low z, with unequal values so its centroid is not a cell centre."""
    a = np.zeros((6, 10, 14), np.float32)
    a[1, 8, 11] = 1.0
    a[1, 8, 12] = 3.0
    return a


def test_the_blob_lands_at_high_x_high_y_low_z_in_world_metres(tmp_path):
    a, h = blob_field(), 0.05
    path = write_vdb(tmp_path / "blob.vdb", {"density": a}, voxel_size=h, time=0, frame=0)
    size = np.array([14, 10, 6]) * h                    # the domain in metres, (x, y, z)
    expected = np.array([(11.5 * 1 + 12.5 * 3) / 4, 8.5, 1.5]) * h
    assert expected[0] > size[0] * 0.75 and expected[1] > size[1] * 0.75 and expected[2] < size[2] * 0.33
    # tinyvdb: the world position of the voxel the blob is in
    dense, origin, vs, _ = tinyvdb_reads(path)["density"]
    k, j, i = np.argwhere(dense == 3.0)[0]
    assert np.asarray(origin) + vs * np.array([i, j, k]) == pytest.approx([12.5 * h, 8.5 * h, 1.5 * h])
    if openvdb_python() is None:
        pytest.skip("OpenVDB's own check of the world position needs python3-openvdb")
    info, _ = openvdb_reads(path, tmp_path)
    g = info["grids"][0]
    assert g["centroid_world"] == pytest.approx(expected.tolist(), rel=1e-9)
    assert g["active_box"] == [[11, 8, 1], [12, 8, 1]]


# --- clear errors, nothing half-written ---------------------------------------------------

GOOD = np.ones((3, 4, 5), np.float32)


@pytest.mark.parametrize("kwargs, expected", [
    (dict(fields={"vx": GOOD}), r"a 'density' entry, got \['vx'\]"),
    (dict(fields=GOOD), "a dict of arrays"),
    (dict(fields={"density": GOOD, "vx": np.ones((3, 4, 6))}), r"fields\['vx'\]: expected the shape .*\(3, 4, 5\), got \(3, 4, 6\)"),
    (dict(fields={"density": np.ones((4, 5), np.float32)}), "expected a 3D real array"),
    (dict(fields={"density": np.where(GOOD > 0, np.nan, 0)}), r"expected finite values, got nan at \[z, y, x\] = \(0, 0, 0\)"),
    (dict(voxel_size=0), "voxel_size: expected a positive"),
    (dict(voxel_size="big"), "voxel_size: expected a positive"),
    (dict(frame=-1), "frame: expected an integer >= 0"),
    (dict(time=float("inf")), "time: expected a finite number"),
    (dict(metadata={"frame": 2}), "key 'frame' is written by clfluid"),
    (dict(metadata={"file_bbox_min": 2}), "key 'file_bbox_min' is written by clfluid or OpenVDB"),
    (dict(metadata={"tags": [1, 2]}), r"metadata\['tags'\]: expected a str, bool, float or int"),
    (dict(metadata={"big": 2 ** 60}), r"metadata\['big'\]"),
    (dict(name="frame.exr"), r"ending in \.vdb, got suffix '\.exr'"),
])
def test_bad_arguments_are_refused_and_nothing_is_written(tmp_path, kwargs, expected):
    args = dict(fields={"density": GOOD}, voxel_size=0.1, time=0.0, frame=0, metadata=None) | kwargs
    name = args.pop("name", "density_0000.vdb")
    with pytest.raises(VdbError, match=expected):
        write_vdb(tmp_path / name, args.pop("fields"), **args)
    assert list(tmp_path.iterdir()) == []


def test_missing_damaged_and_foreign_files_are_clear_errors(tmp_path):
    with pytest.raises(VdbError, match="nope.vdb: VDB frame file not found"):
        read_vdb(tmp_path / "nope.vdb")
    good = write_vdb(tmp_path / "good.vdb", {"density": GOOD}, voxel_size=0.1, time=0, frame=0)
    data = good.read_bytes()
    cut = tmp_path / "cut.vdb"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(VdbError, match="cut.vdb: not a readable OpenVDB file"):
        read_vdb(cut)
    text = tmp_path / "text.vdb"
    text.write_text("not a volume\n" * 10)
    with pytest.raises(VdbError, match="text.vdb: not a readable OpenVDB file"):
        read_vdb(text)


def test_a_vdb_without_a_density_grid_or_clfluid_metadata_is_refused(tmp_path):
    import xuvdb

    other = xuvdb.VdbGrid.from_dense(np.ones((2, 3, 4), np.float32), name="temperature")
    xuvdb.write_vdb(tmp_path / "t.vdb", [other])
    with pytest.raises(VdbError, match=r"no 'density' grid \(has \['temperature'\]\)"):
        read_vdb(tmp_path / "t.vdb")
    dens = xuvdb.VdbGrid.from_dense(np.ones((2, 3, 4), np.float32), name="density")
    xuvdb.write_vdb(tmp_path / "d.vdb", [dens])
    with pytest.raises(VdbError, match="has no frame, time, resolution metadata; not a clfluid VDB frame"):
        read_vdb(tmp_path / "d.vdb")
    meta = {"frame": 0.0, "time": 0.0, "resolution": np.array([2.0, 3.0, 4.0])}
    double = xuvdb.VdbGrid.from_dense(np.ones((2, 3, 4), np.float64), name="density", voxel_size=(0.1,) * 3,
                                      origin_world=(0.05,) * 3)
    double.metadata.update(meta)
    xuvdb.write_vdb(tmp_path / "f8.vdb", [double])
    with pytest.raises(VdbError, match="grid 'density' holds float64 values; expected float32"):
        read_vdb(tmp_path / "f8.vdb")


def test_a_full_disk_is_a_disk_full_error_and_leaves_nothing(small_disk, rng):  # noqa: F811
    big = rng.random((40, 40, 40), dtype=np.float32)       # 256 KB of active voxels > the 160 KiB disk
    with pytest.raises(DiskFullError, match="density_0000.vdb: no space left on device"):
        write_vdb(small_disk / "density_0000.vdb", {"density": big}, voxel_size=0.1, time=0, frame=0)
    assert list(small_disk.iterdir()) == []


def test_without_xuvdb_the_error_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "xuvdb", None)       # what `import xuvdb` meets where it is not installed
    with pytest.raises(VdbError, match=r"pip install 'clfluid\[vdb\]'"):
        write_vdb(tmp_path / "a.vdb", {"density": GOOD}, voxel_size=0.1, time=0, frame=0)
    assert list(tmp_path.iterdir()) == []


# --- Blender ------------------------------------------------------------------------------

def documented_blender_command():
    """The Blender command of docs/renderers.md (its one line starting ``blender -b``)."""
    lines = [ln.strip() for ln in (REPO / "docs" / "renderers.md").read_text().splitlines()
             if ln.strip().startswith("blender -b")]
    assert len(lines) == 1, f"docs/renderers.md: expected one `blender -b ...` line, got {lines}"
    return shlex.split(lines[0], comments=True)


def region_means(png: Path):
    import imageio.v3 as iio

    img = iio.imread(png)[..., :3].astype(float).mean(axis=2)
    h, w = img.shape
    centre = img[h // 3: 2 * h // 3, w // 3: 2 * w // 3].mean()
    c = max(2, min(h, w) // 8)
    corners = np.mean([img[:c, :c].mean(), img[:c, -c:].mean(), img[-c:, :c].mean(), img[-c:, -c:].mean()])
    return centre, corners


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("blender") is None, reason="Blender is not installed (apt-get install blender)")
def test_blender_imports_the_sequence_and_renders_smoke(tmp_path):
    import time

    box = tmp_path / "root"                 # the documented command runs from a repository root
    shutil.copytree(CLIENTS, box / "tests" / "clients")
    sim = subprocess.run([sys.executable, "-m", "clfluid", "simulate", "experiments/simulations/wind_quick.yaml",
                          "--out", str(box / "runs" / "wind"), "--set", "time.steps=30", "--no-progress"],
                         cwd=REPO, capture_output=True, text=True, timeout=600)
    assert sim.returncode == 0, sim.stderr[-3000:]
    argv = documented_blender_command()
    vdb_dir, png = box / argv[argv.index("--") + 1], box / argv[argv.index("--") + 2]
    export_vdb_sequence(box / "runs" / "wind", vdb_dir)
    t0 = time.perf_counter()
    r = subprocess.run(argv, cwd=box, capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - t0
    assert r.returncode == 0 and png.is_file(), f"{shlex.join(argv)} exited {r.returncode}:\n{r.stdout[-3000:]}\n{r.stderr[-2000:]}"
    report = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("blender_render: "))[16:])
    assert report["sequence_length"] == len(list_frames(box / "runs" / "wind")) and report["grids"] == ["density"]
    # the simulation's y-up is Blender's z-up: Blender's box (the voxel centres of the 8^3
    # leaves that hold smoke) is the frame's, in metres, turned +90 degrees about x
    fr = read_frame(list_frames(box / "runs" / "wind")[-1])
    h = fr.voxel_size[0]
    leaf_lo = [(idx.min() // 8 * 8 + 0.5) * h for idx in np.nonzero(fr.density)]        # z, y, x
    leaf_hi = [(idx.max() // 8 * 8 + 7.5) * h for idx in np.nonzero(fr.density)]
    expected_lo = [leaf_lo[2], -leaf_hi[0], leaf_lo[1]]
    expected_hi = [leaf_hi[2], -leaf_lo[0], leaf_hi[1]]
    lo, hi = report["bounds_world"]
    assert lo == pytest.approx(expected_lo, abs=1e-6) and hi == pytest.approx(expected_hi, abs=1e-6), (lo, hi)
    centre, corners = region_means(png)
    print(f"Blender: {wall:.1f} s wall for `{shlex.join(argv)}`, render {report['render_s']} s; "
          f"centre {centre:.1f} vs corners {corners:.1f}")
    assert centre > corners + 10, f"{png}: no smoke in the centre ({centre:.1f}) against the corners ({corners:.1f})"
    # the same scene with a density of 0: the centre is the background, so the check above can fail
    empty = box / "empty.png"
    r = subprocess.run([*argv[:argv.index("--") + 2], str(empty), "--density", "0"], cwd=box, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:]
    centre0, corners0 = region_means(empty)
    assert abs(centre0 - corners0) < 2, (centre0, corners0)
