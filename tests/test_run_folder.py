"""clfluid.io.run_folder.RunFolder and the frame formats behind it (clfluid.io.formats):
round trips through real files, the checks every reader relies on, fractional frames,
format detection, Zarr opened lazily by xarray and Dask, and `clfluid export`."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from clfluid.config.loader import ConfigError
from clfluid.config.simulation import load_simulation_config
from clfluid.io.formats import FormatError, FrameError, get_format
from clfluid.io.run_folder import RunFolder, split_index, write_json

REPO = Path(__file__).resolve().parents[1]
SHAPE = (5, 7, 6)          # (nz, ny, nx): no two sides alike, so a transposed read cannot pass
LOSSLESS = [("exr", "zip"), ("exr", "none"), ("exr", "piz"), ("exr", "rle"), ("zarr", "lz4"), ("zarr", "zstd"), ("zarr", "none")]


def _frames(rng, n=4):
    return [rng.uniform(0, 2, SHAPE).astype(np.float32) for _ in range(n)]


def _write_run(folder, frames, fmt="exr", codec=None, velocity=None, record=True):
    out = RunFolder(folder, format=fmt, codec=codec)
    out.format.prepare(folder)
    for k, d in enumerate(frames):
        out.write_frame(k, d, voxel_size=0.05, time=0.25 * (k + 1), step=2 * (k + 1),
                        velocity=None if velocity is None else velocity[k])
    if record:
        out.write_record({"kind": "simulation", "status": "complete", "provenance": {"clfluid": "test"},
                          "frames": out.frames_record(len(frames), channels=["density"] + (
                              ["vx", "vy", "vz"] if velocity else []))})
    return out


@pytest.mark.parametrize("fmt,codec", LOSSLESS)
def test_lossless_round_trip_keeps_every_value_and_the_metadata(tmp_path, rng, fmt, codec):
    frames = _frames(rng)
    vel = [tuple(rng.normal(size=SHAPE).astype(np.float32) for _ in range(3)) for _ in frames]
    _write_run(tmp_path / "r", frames, fmt, codec, velocity=vel)
    back = RunFolder(tmp_path / "r")                 # format told from run.json and the files
    assert back.format.name == fmt and back.indices() == [0, 1, 2, 3]
    for k, d in enumerate(frames):
        fr = back.read(k, velocity=True)
        np.testing.assert_array_equal(fr.density, d)
        for name, comp in zip(("vx", "vy", "vz"), vel[k]):
            np.testing.assert_array_equal(fr.velocity[name], comp)
        assert fr.density.dtype == np.float32 and fr.density.shape == SHAPE
        assert fr.voxel_size == pytest.approx((0.05,) * 3) and fr.time == pytest.approx(0.25 * (k + 1))
        assert fr.step == 2 * (k + 1)


@pytest.mark.parametrize("codec", ["zip-half", "piz-half"])
def test_half_float_codecs_are_lossy_within_half_precision(tmp_path, rng, codec):
    frames = _frames(rng, 2)
    _write_run(tmp_path / "r", frames, "exr", codec)
    got = RunFolder(tmp_path / "r").density(1)
    err = np.abs(got - frames[1])
    assert err.max() > 0                                        # lossy, as declared
    assert np.all(err <= np.abs(frames[1]) * 2.0 ** -11 + 1e-7)  # half: 11 significant bits
    assert codec in get_format("exr").lossy and "zip" not in get_format("exr").lossy


@pytest.mark.parametrize("fmt", ["exr", "zarr"])
def test_format_is_detected_from_the_files_without_a_record(tmp_path, rng, fmt):
    frames = _frames(rng, 2)
    _write_run(tmp_path / "r", frames, fmt, record=False)
    rf = RunFolder(tmp_path / "r")
    assert rf.format.name == fmt and len(rf) == 2
    np.testing.assert_array_equal(rf.density(1), frames[1])
    with pytest.raises(FrameError, match="no frames"):
        RunFolder(tmp_path).indices()


@pytest.mark.parametrize("fmt", ["exr", "zarr"])
def test_reads_are_checked_for_shape_and_finite_values(tmp_path, rng, fmt):
    frames = _frames(rng, 3)
    frames[2][1, 2, 3] = np.nan
    out = _write_run(tmp_path / "r", frames[:3], fmt)
    rf = RunFolder(tmp_path / "r")
    rf.read(0)
    with pytest.raises(FrameError, match="NaN"):
        rf.read(2)
    assert np.isnan(rf.read(2, check=False).density[1, 2, 3])
    if fmt == "exr":                     # a frame of another shape (a store holds one shape by construction)
        out.write_frame(1, np.zeros((5, 7, 5), np.float32), voxel_size=0.05, time=0.5)
        with pytest.raises(FrameError, match=r"density_0001\.exr.*shape"):
            RunFolder(tmp_path / "r").blend(0.5)


@pytest.mark.parametrize("fmt", ["exr", "zarr"])
def test_fractional_frames_blend_the_two_neighbours(tmp_path, rng, fmt):
    frames = _frames(rng, 3)
    _write_run(tmp_path / "r", frames, fmt)
    rf = RunFolder(tmp_path / "r")
    np.testing.assert_array_equal(rf.blend(1), frames[1])
    want = (0.75 * frames[0].astype(np.float64) + 0.25 * frames[1]).astype(np.float32)
    got = rf.blend(0.25)
    np.testing.assert_array_equal(got, want)
    assert np.abs(got - frames[0]).max() > 0.01 and np.abs(got - frames[1]).max() > 0.01
    np.testing.assert_array_equal(rf.blend(7.5), frames[2])       # clamped to the last frame
    assert split_index(0.9999, 3, 1e-3) == (1, 0.0) and split_index(1.5, 3)[0] == 1


def test_zarr_frame_cut_short_is_not_counted(tmp_path, rng):
    import zarr

    frames = _frames(rng, 3)
    _write_run(tmp_path / "r", frames[:2], "zarr")
    g = zarr.open_group(str(tmp_path / "r" / "frames.zarr"), mode="r+")
    g["density"].resize((3, *SHAPE))
    g["density"][2] = frames[2]                # the density of frame 2 written, its time not: cut short
    assert RunFolder(tmp_path / "r").indices() == [0, 1]
    with pytest.raises(FrameError, match="frame 2 is not in the store"):
        RunFolder(tmp_path / "r").read(2)


@pytest.mark.parametrize("codec", ["lz4", "zstd", "none"])
def test_zarr_chunks_written_directly_are_the_bytes_zarr_writes(tmp_path, rng, codec):
    """The direct chunk path (numcodecs' Blosc, the chunk files) against zarr-python's
    own: the same files byte for byte, each reading what the other wrote."""
    import zarr

    from clfluid.io.formats.zarr_store import _Chunks

    frames = _frames(rng, 3)
    _write_run(tmp_path / "direct", frames, "zarr", codec)
    g = zarr.open_group(str(tmp_path / "direct" / "frames.zarr"), mode="r")
    assert all(_Chunks.of(g[name]) is not None for name in ("density", "time", "step"))
    # the same frames through zarr's setitem, into a store made by clfluid's own create
    _write_run(tmp_path / "byzarr", frames[:1], "zarr", codec, record=False)
    h = zarr.open_group(str(tmp_path / "byzarr" / "frames.zarr"), mode="r+")
    for name in ("density", "time", "step"):
        h[name].resize((3, *h[name].shape[1:]))
    with zarr.config.set({"array.write_empty_chunks": True}):
        for k, d in enumerate(frames):
            h["density"][k], h["time"][k], h["step"][k] = d, 0.25 * (k + 1), 2 * (k + 1)
    for name in ("density", "time", "step"):
        for k in range(3):
            key = "/".join(["c", str(k)] + ["0"] * (g[name].ndim - 1))
            a = (tmp_path / "direct" / "frames.zarr" / name / key).read_bytes()
            b = (tmp_path / "byzarr" / "frames.zarr" / name / key).read_bytes()
            assert a == b, (name, k)
    for k, d in enumerate(frames):     # zarr reads the direct chunks, the direct path zarr's
        np.testing.assert_array_equal(g["density"][k], d)
        np.testing.assert_array_equal(RunFolder(tmp_path / "byzarr").density(k), d)
    assert list(g["time"][:]) == [0.25, 0.5, 0.75] and list(g["step"][:]) == [2, 4, 6]


def test_zarr_store_sized_by_the_frame_count_it_was_told(tmp_path, rng):
    import zarr

    frames = _frames(rng, 3)
    fmt = get_format("zarr")
    fmt.prepare(tmp_path / "r", frames=5)
    for k, d in enumerate(frames):
        fmt.write(tmp_path / "r", k, d, voxel_size=0.05, time=0.1 * k)
    g = zarr.open_group(str(tmp_path / "r" / "frames.zarr"), mode="r")
    assert g["density"].shape[0] == g["time"].shape[0] == g["step"].shape[0] == 5
    assert fmt.indices(tmp_path / "r") == [0, 1, 2]
    with pytest.raises(FrameError, match="frame 3 is not in the store"):
        fmt.read(tmp_path / "r", 3)
    fmt.write(tmp_path / "r", 6, frames[0], voxel_size=0.05, time=0.6)      # past the count: grows
    assert zarr.open_group(str(tmp_path / "r" / "frames.zarr"), mode="r")["time"].shape == (7,)
    np.testing.assert_array_equal(fmt.read(tmp_path / "r", 6).density, frames[0])


def test_zarr_store_of_another_layout_is_read_through_zarr(tmp_path, rng):
    """A store chunked otherwise (two frames a chunk, written by another tool) is not
    one the direct path knows: it is read, and written, through zarr-python."""
    import zarr

    from clfluid.io.formats.zarr_store import _Chunks

    frames = _frames(rng, 3)
    store = tmp_path / "r" / "frames.zarr"
    g = zarr.open_group(str(store), mode="w", zarr_format=3,
                        attributes={"writer": "other", "voxel_size_m": 0.05, "volume_shape_zyx": list(SHAPE)})
    g.create_array("density", shape=(3, *SHAPE), chunks=(2, *SHAPE), dtype="float32", fill_value=0.0,
                   dimension_names=("frame", "z", "y", "x"))
    g.create_array("time", shape=(3,), chunks=(3,), dtype="float64", fill_value=np.nan)
    g.create_array("step", shape=(3,), chunks=(3,), dtype="int64", fill_value=-1)
    g["density"][:] = np.stack(frames)
    g["time"][:] = [0.1, 0.2, 0.3]
    g["step"][:] = [1, 2, 3]
    assert _Chunks.of(g["density"]) is None and _Chunks.of(g["time"]) is None
    rf = RunFolder(tmp_path / "r")
    assert rf.format.name == "zarr" and rf.indices() == [0, 1, 2]
    np.testing.assert_array_equal(rf.density(1), frames[1])
    new = rng.uniform(0, 2, SHAPE).astype(np.float32)
    get_format("zarr").write(tmp_path / "r", 1, new, voxel_size=0.05, time=0.2, step=2)
    np.testing.assert_array_equal(zarr.open_group(str(store), mode="r")["density"][1], new)
    np.testing.assert_array_equal(zarr.open_group(str(store), mode="r")["density"][0], frames[0])


def test_zarr_run_opens_lazily_with_xarray_and_dask(tmp_path, rng):
    xr = pytest.importorskip("xarray")
    da = pytest.importorskip("dask.array")
    frames = _frames(rng, 3)
    _write_run(tmp_path / "r", frames, "zarr")
    store = tmp_path / "r" / "frames.zarr"
    ds = xr.open_zarr(store, consolidated=False)
    assert ds["density"].dims == ("frame", "z", "y", "x") and ds["density"].chunks[0] == (1, 1, 1)
    assert ds.attrs["voxel_size_m"] == 0.05
    np.testing.assert_array_equal(ds["density"].isel(frame=2).values, frames[2])
    np.testing.assert_allclose(ds["time"].values, [0.25, 0.5, 0.75])
    arr = da.from_zarr(str(store), component="density")
    assert arr.chunksize == (1, *SHAPE)
    np.testing.assert_array_equal(arr.sum(axis=0).compute(), np.sum(frames, axis=0, dtype=np.float32))


def test_xarray_labels_a_zarr_run_in_seconds_and_metres(tmp_path, rng):
    """xarray finds the coordinates: every frame's time in seconds (along ``frame``) and
    the cell centres in metres, from the voxel size the frames were written with."""
    xr = pytest.importorskip("xarray")
    frames = _frames(rng, 3)
    _write_run(tmp_path / "r", frames, "zarr")
    ds = xr.open_zarr(tmp_path / "r" / "frames.zarr", consolidated=False)
    assert set(ds.coords) == {"time", "z", "y", "x"} and set(ds["density"].coords) == {"time", "z", "y", "x"}
    assert ds["time"].dims == ("frame",) and ds["time"].attrs["units"] == "s"
    np.testing.assert_array_equal(ds["time"].values, [0.25, 0.5, 0.75])
    for name, n in zip("zyx", SHAPE):
        assert ds[name].dims == (name,) and ds[name].attrs["units"] == "m"
        np.testing.assert_allclose(ds[name].values, 0.05 * (np.arange(n) + 0.5), rtol=1e-15)
    by_time = ds.swap_dims(frame="time")["density"]
    np.testing.assert_array_equal(by_time.sel(time=0.5).sel(x=0.125, y=0.275, z=0.175, method="nearest").values, frames[1][3, 5, 2])
    assert RunFolder(tmp_path / "r").indices() == [0, 1, 2]


def test_unknown_format_or_codec_is_refused_naming_the_key(tmp_path):
    with pytest.raises(FormatError, match="format: expected one of exr, zarr"):
        get_format("tiff")
    with pytest.raises(FormatError, match="zarr format takes one of lz4, zstd, none, got 'zip'"):
        RunFolder(tmp_path, format="zarr", codec="zip")
    cfg = tmp_path / "c.yaml"
    cfg.write_text("output: {format: zarr, codec: piz}\n")
    with pytest.raises(ConfigError, match=r"output\.codec.*lz4, zstd, none"):
        load_simulation_config(cfg)
    cfg.write_text("output: {format: zarr, codec: zstd}\n")
    assert load_simulation_config(cfg).output.codec == "zstd"


def test_vdb_format_slot(tmp_path, rng):
    """The ``vdb`` format (clfluid/io/formats/vdb.py, written apart): registered, and once
    its module is there a round trip through RunFolder keeps the values."""
    try:
        fmt = get_format("vdb")
    except FormatError as exc:
        assert "vdb" in str(exc)
        pytest.skip(f"vdb format module not in this checkout: {exc}")
    frames = _frames(rng, 2)
    _write_run(tmp_path / "r", frames, "vdb")
    rf = RunFolder(tmp_path / "r")
    assert rf.format is fmt and rf.indices() == [0, 1]
    np.testing.assert_array_equal(rf.density(1), frames[1])


# -- clfluid export ------------------------------------------------------------------

def clfluid(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "clfluid", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


def test_export_exr_to_zarr_and_back_is_exact(tmp_path, rng):
    frames = _frames(rng, 4)
    _write_run(tmp_path / "run", frames, "exr")
    res = clfluid("export", str(tmp_path / "run"), "--format", "zarr", "--out", str(tmp_path / "z"), "--no-progress")
    assert res.returncode == 0, res.stderr
    assert RunFolder(tmp_path / "z").format.name == "zarr"
    res = clfluid("export", str(tmp_path / "z"), "--format", "exr", "--out", str(tmp_path / "back"), "--no-progress")
    assert res.returncode == 0, res.stderr
    for k in range(4):                               # the same files, byte for byte
        name = f"frames/density_{k:04d}.exr"
        assert (tmp_path / "back" / name).read_bytes() == (tmp_path / "run" / name).read_bytes()
    rec = RunFolder(tmp_path / "back").record
    assert rec["export"]["source_format"] == "zarr" and rec["frames"]["format"] == "exr"
    res = clfluid("export", str(tmp_path / "run"), "--format", "zarr", "--codec", "zstd", "--frames", "1,3",
                  "--out", str(tmp_path / "some"), "--no-progress")
    assert res.returncode == 0, res.stderr
    some = RunFolder(tmp_path / "some")
    assert some.indices() == [1, 3]
    np.testing.assert_array_equal(some.density(3), frames[3])


def test_export_refuses_bad_input_and_leaves_nothing(tmp_path, rng):
    _write_run(tmp_path / "run", _frames(rng, 3), "exr")
    res = clfluid("export", "--help")
    assert res.returncode == 0 and "--frames" in res.stdout and "zarr" in res.stdout
    for args, msg in [(["--format", "zarr", "--codec", "piz"], "lz4, zstd, none"),
                      (["--format", "exr", "--frames", "0:9"], "reaches past"),
                      (["--format", "exr", "--frames", "5"], "not in the run folder")]:
        res = clfluid("export", str(tmp_path / "run"), "--out", str(tmp_path / "o"), *args)
        assert res.returncode == 2 and msg in res.stderr and "Traceback" not in res.stderr, res.stderr
        assert not (tmp_path / "o").exists()
    res = clfluid("export", str(tmp_path / "nope"), "--format", "zarr", "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "not found" in res.stderr


def test_export_failing_half_way_leaves_the_output_as_it_was(tmp_path, rng, monkeypatch):
    from clfluid.io.export import export_run

    frames = _frames(rng, 4)
    _write_run(tmp_path / "run", frames, "exr")
    export_run(tmp_path / "run", tmp_path / "o", format="zarr", frames=[0], progress=False)
    real = RunFolder.write_frame

    def failing(self, index, density, **kw):
        if index == 2:
            raise OSError("disk trouble (test)")
        return real(self, index, density, **kw)

    monkeypatch.setattr(RunFolder, "write_frame", failing)
    with pytest.raises(OSError, match="disk trouble"):
        export_run(tmp_path / "run", tmp_path / "o", format="zarr", overwrite=True, progress=False)
    assert RunFolder(tmp_path / "o").indices() == [0]                  # the earlier export, untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o", "run"]  # no staging folder left


# -- the runs themselves in another format ----------------------------------------------

SIM = """
name: fmt
grid: {resolution: [12, 12, 6], cell_size: 0.05}
time: {dt: 0.05, steps: 4}
sources: [{shape: sphere, centre: [0.3, 0.1, 0.15], radius: 0.08}]
"""


def test_simulation_and_interpolation_write_zarr_with_the_same_values(rt, tmp_path):
    from clfluid.config.interpolation import load_interpolation_config
    from clfluid.config.simulation import simulation_config_from_dict
    from clfluid.deform.runner import run_interpolation
    from clfluid.sim.runner import run_simulation
    import yaml

    base = yaml.safe_load(SIM)
    runs = {}
    for fmt in ("exr", "zarr"):
        for name, wind in (("a", 0.0), ("b", 0.8)):
            cfg = simulation_config_from_dict({**base, "wind": {"strength": {"kind": "constant", "value": wind}},
                                               "output": {"format": fmt}})
            run_simulation(cfg, tmp_path / f"{name}_{fmt}", rt, progress=False, warm_up_steps=0)
        icfg = tmp_path / f"i_{fmt}.yaml"
        icfg.write_text(f"inputs: {{first: {tmp_path / f'a_{fmt}'}, second: {tmp_path / f'b_{fmt}'}}}\n"
                        "t: {kind: ramp, start: 0.0, end: 1.0}\n"
                        f"output: {{format: {fmt}}}\n")
        rec = run_interpolation(load_interpolation_config(icfg), tmp_path / f"i_{fmt}", rt, progress=False)
        assert rec["frames"]["format"] == fmt
        runs[fmt] = [RunFolder(tmp_path / f"{n}_{fmt}") for n in ("a", "b", "i")]
    for e, z in zip(runs["exr"], runs["zarr"]):
        assert z.format.name == "zarr" and e.format.name == "exr" and e.indices() == z.indices() == [0, 1, 2, 3]
        for k in e.indices():
            np.testing.assert_array_equal(z.density(k), e.density(k))
    assert np.abs(runs["zarr"][0].density(3) - runs["zarr"][1].density(3)).max() > 0   # the inputs differ


def test_writer_flush_waits_for_every_queued_frame_and_raises_its_error(tmp_path, rng):
    """What the simulator relies on before a checkpoint: after flush() every frame put so
    far is on disk; a failed write surfaces at the flush, not later."""
    from clfluid.io.pipeline import FrameWriter

    frames = _frames(rng, 5)
    out = RunFolder(tmp_path / "r", format="zarr")
    w = FrameWriter(depth=2, write=out.write_frame)
    for k, d in enumerate(frames[:4]):
        w.put(k, d, voxel_size=0.05, time=float(k))
    w.flush()
    assert RunFolder(tmp_path / "r").indices() == [0, 1, 2, 3]
    w.put(4, frames[4][0], voxel_size=0.05, time=4.0)      # not a volume: the write fails
    with pytest.raises(ValueError, match="expected a 3D array"):
        w.flush()
    w.abort()
    assert w.wait_s >= 0 and w.busy_s > 0


def test_render_reads_a_zarr_run_as_it_reads_the_exr_one(rt, tmp_path, rng):
    from clfluid.config.render import load_render_config
    from clfluid.render.images import read_exr
    from clfluid.render.runner import render_run

    frames = []
    for i in range(3):                  # a lit box of smoke moving along x, in empty space
        d = np.zeros(SHAPE, np.float32)
        d[1:4, 2:5, i:i + 3] = rng.uniform(0.5, 1.0, (3, 3, 3))
        frames.append(d)
    cfg = load_render_config(None, ["image.width=24", "image.height=20", "output.png=false"])
    images = {}
    for fmt in ("exr", "zarr"):
        _write_run(tmp_path / fmt, frames, fmt)
        rec = render_run(tmp_path / fmt, tmp_path / f"img_{fmt}", cfg, rt, frames=[0, 2], progress=False)
        assert rec["frames"]["indices"] == [0, 2]
        images[fmt] = [read_exr(tmp_path / f"img_{fmt}" / "images" / f"frame_{i:04d}.exr") for i in (0, 2)]
    for a, b in zip(images["exr"], images["zarr"]):
        np.testing.assert_array_equal(a, b)
    assert np.abs(images["zarr"][0] - images["zarr"][1]).max() > 0      # the frames differ, so do the images


def test_an_interrupted_zarr_simulation_resumes_to_the_frames_of_an_uninterrupted_one(rt, tmp_path):
    import yaml

    from clfluid.config.simulation import simulation_config_from_dict
    from clfluid.sim.runner import run_simulation

    cfg = simulation_config_from_dict({**yaml.safe_load(SIM), "output": {"format": "zarr", "checkpoint_every": 2}})
    run_simulation(cfg, tmp_path / "whole", rt, progress=False, warm_up_steps=0)
    rec = run_simulation(cfg, tmp_path / "cut", rt, progress=False, warm_up_steps=0, max_steps=3)
    assert rec["status"] == "interrupted" and RunFolder(tmp_path / "cut").indices() == [0, 1, 2]
    import zarr          # the store was sized for the run's 4 frames; the unwritten slot is not counted

    assert zarr.open_group(str(tmp_path / "cut" / "frames.zarr"), mode="r")["time"].shape == (4,)
    rec = run_simulation(cfg, tmp_path / "cut", rt, progress=False, warm_up_steps=0, resume=True)
    assert rec["status"] == "complete" and rec["frames"]["format"] == "zarr"
    whole, cut = RunFolder(tmp_path / "whole"), RunFolder(tmp_path / "cut")
    assert cut.indices() == whole.indices() == [0, 1, 2, 3]
    for k in whole.indices():
        np.testing.assert_array_equal(cut.density(k), whole.density(k))
        assert cut.read(k).time == whole.read(k).time


def test_overwrite_in_another_format_leaves_only_the_new_frames(rt, tmp_path):
    import yaml

    from clfluid.config.simulation import simulation_config_from_dict
    from clfluid.sim.runner import run_simulation

    base = yaml.safe_load(SIM)
    run_simulation(simulation_config_from_dict(base), tmp_path / "r", rt, progress=False, warm_up_steps=0)
    assert RunFolder(tmp_path / "r").format.name == "exr"
    run_simulation(simulation_config_from_dict({**base, "output": {"format": "zarr"}}), tmp_path / "r", rt,
                   progress=False, warm_up_steps=0, overwrite=True)
    assert not list((tmp_path / "r" / "frames").glob("*.exr"))
    rf = RunFolder(tmp_path / "r")
    assert rf.format.name == "zarr" and rf.indices() == [0, 1, 2, 3]
