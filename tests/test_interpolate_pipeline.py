"""clfluid.deform.pipeline (reader/writer threads) and the interpolation runner's frame
loop: threaded and serial I/O give the same frames, writer and reader errors surface and
leave nothing half-written."""

import json

import numpy as np
import pytest

from clfluid.config.interpolation import load_interpolation_config
from clfluid.deform import pipeline
from clfluid.deform.pipeline import FrameReader, FrameWriter, SerialReader, SerialWriter
from clfluid.deform.runner import run_interpolation
from clfluid.io.frames import FrameError, frame_name, list_frames, read_frame, write_frame
from clfluid.io.run_folder import write_json

SHAPE = (4, 20, 16)  # (nz, ny, nx)


def _plume_frames(root, name, x0, slope, count=6):
    """A run folder of `count` frames: a Gaussian column in x around x0 + slope * y."""
    nz, ny, nx = SHAPE
    y = np.arange(ny)[:, None] + 0.5
    x = np.arange(nx)[None, :] + 0.5
    folder = root / name
    for k in range(count):
        img = np.exp(-0.5 * ((x - (x0 + 0.1 * k) - slope * y) / 1.5) ** 2)
        d = np.broadcast_to(img, SHAPE) * np.linspace(0.6, 1.0, nz)[:, None, None]
        write_frame(folder / "frames" / frame_name(k), d.astype(np.float32), voxel_size=0.04, frame=k,
                    time=0.1 * k)
    write_json(folder / "run.json", {"kind": "simulation", "probe": {"mean_speed_m_s": 1.0}})
    return folder


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipeline_inputs")
    return _plume_frames(root, "a", 5.0, 0.0), _plume_frames(root, "b", 4.0, 0.3)


def _config(tmp_path, a, b, per_frame=True, **extra):
    text = (f"name: pipe\ninputs: {{first: {a}, second: {b}}}\n"
            f"centre_lines: {{first: auto, second: auto, control_points: 8, auto: {{per_frame: {str(per_frame).lower()}}}}}\n"
            "t: {kind: ramp, start: 0.0, end: 1.0}\n"
            "speed: {mode: paper, v1: 2.0, v2: 1.0}\n")   # fractional frames of the first input
    for k, v in extra.items():
        text += f"{k}: {v}\n"
    path = tmp_path / "interp.yaml"
    path.write_text(text)
    return load_interpolation_config(path)


def test_writer_writes_every_frame_in_order(tmp_path, rng):
    w = FrameWriter(depth=2)
    frames = [rng.uniform(size=SHAPE).astype(np.float32) for _ in range(7)]
    paths = [tmp_path / "frames" / frame_name(k) for k in range(7)]
    for k, (p, f) in enumerate(zip(paths, frames)):
        w.put(p, f.copy(), voxel_size=0.04, frame=k, time=float(k))
    w.close()
    assert w.written == paths
    for k, (p, f) in enumerate(zip(paths, frames)):
        got = read_frame(p)
        assert got.frame == k
        np.testing.assert_array_equal(got.density, f)
    assert sorted(q.name for q in (tmp_path / "frames").iterdir()) == [p.name for p in paths]


@pytest.mark.parametrize("writer_cls", [FrameWriter, SerialWriter])
def test_writer_error_surfaces_and_stops_writing(tmp_path, rng, writer_cls):
    w = writer_cls(depth=2)
    good = rng.uniform(size=SHAPE).astype(np.float32)
    paths = [tmp_path / frame_name(k) for k in range(5)]
    with pytest.raises(ValueError, match="expected a 3D array"):
        for k, p in enumerate(paths):      # frame 2 is not a volume: write_frame refuses it
            w.put(p, good if k != 2 else good[0], voxel_size=0.04, frame=k, time=0.0)
        w.close()
    w.abort()
    assert w.written == paths[:2]
    assert sorted(p.name for p in tmp_path.iterdir()) == [p.name for p in paths[:2]]  # no temporaries


@pytest.mark.parametrize("reader_cls", [FrameReader, SerialReader])
def test_reader_delivers_in_plan_order_and_raises_at_the_failing_frame(reader_cls):
    def load(i):
        if i == 3:
            raise FrameError(f"frame {i} is broken")
        return np.full(2, i)

    r = reader_cls([(("s", i), (lambda i=i: load(i))) for i in range(5)], depth=2)
    assert [int(r.get(("s", i))[0]) for i in range(3)] == [0, 1, 2]
    with pytest.raises(FrameError, match="frame 3 is broken"):
        r.get(("s", 3))
    r.close()
    r2 = reader_cls([(("s", 0), lambda: 0)])
    with pytest.raises(RuntimeError, match="plan has"):
        r2.get(("s", 1))
    r2.close()


@pytest.mark.parametrize("per_frame", [True, False])
def test_threaded_and_serial_io_give_the_same_frames(rt, tmp_path, inputs, per_frame):
    cfg = _config(tmp_path, *inputs, per_frame=per_frame)
    recs = {}
    for threads in (True, False):
        out = tmp_path / f"out_{threads}"
        recs[threads] = run_interpolation(cfg, out, rt, progress=False, io_threads=threads)
        assert [p.name for p in list_frames(out)] == [frame_name(k) for k in range(recs[threads]["frames"]["count"])]
    a, b = (list_frames(tmp_path / f"out_{t}") for t in (True, False))
    assert len(a) == 6
    for pa, pb in zip(a, b):
        np.testing.assert_array_equal(read_frame(pa).density, read_frame(pb).density)
    for key in ("control_points_first", "control_points_second"):
        assert recs[True]["centre_lines"][key] == recs[False]["centre_lines"][key]
    idx = recs[True]["source_index"]["first"]
    assert idx[1] == 0.5                       # the fractional-frame blend was exercised
    # the frames are the interpolation, not a copy of an input: t = 0 gives input a's
    # frame 0 (up to the identity map's rounding), the last one differs from it
    first = read_frame(a[0]).density
    want = read_frame(list_frames(inputs[0])[0]).density
    assert np.abs(first - want).max() <= 1e-4
    assert np.abs(read_frame(a[-1]).density - want).max() > 0.1
    tm = recs[True]["timings"]
    assert tm["compute_s"] > 0 and tm["read_s"] > 0 and tm["write_s"] > 0
    on_disk = json.loads((tmp_path / "out_True" / "run.json").read_text())
    assert on_disk["timings"]["frame_loop_wall_s"] >= tm["compute_s"] * 0.999


@pytest.mark.parametrize("threads", [True, False])
def test_a_failing_write_leaves_no_output(rt, tmp_path, inputs, monkeypatch, threads):
    real = pipeline.write_frame

    def flaky(path, density, **kw):
        if kw["frame"] == 3:
            raise OSError("disk full (test)")
        return real(path, density, **kw)

    monkeypatch.setattr(pipeline, "write_frame", flaky)
    out = tmp_path / "never"
    with pytest.raises(OSError, match="disk full"):
        run_interpolation(_config(tmp_path, *inputs), out, rt, progress=False, io_threads=threads)
    assert not out.exists() and not (tmp_path / ".never.partial").exists()


def test_a_broken_input_frame_read_ahead_by_the_thread_is_reported(rt, tmp_path, inputs):
    import shutil

    broken = tmp_path / "broken"
    shutil.copytree(inputs[1], broken)
    p = list_frames(broken)[4]
    d = read_frame(p).density
    d[0, 0, 0] = np.nan
    write_frame(p, d, voxel_size=0.04, frame=4, time=0.0)
    out = tmp_path / "o"
    with pytest.raises(FrameError, match="density_0004.exr.*NaN"):
        run_interpolation(_config(tmp_path, inputs[0], broken), out, rt, progress=False, io_threads=True)
    assert not out.exists() and not (tmp_path / ".o.partial").exists()
