"""clfluid.io.pipeline (reader/writer threads) and the interpolation runner's frame
loop: threaded and serial I/O give the same frames, writer and reader errors surface and
leave nothing half-written."""

import json

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.config.interpolation import load_interpolation_config
from clfluid.io.pipeline import FrameReader, FrameWriter, SerialReader, SerialWriter
from clfluid.deform.runner import run_interpolation
from clfluid.io.frames import FrameError, frame_name, list_frames, read_frame, write_frame
from clfluid.io.run_folder import write_json

SHAPE = (4, 20, 16)  # (nz, ny, nx)


def _plume_frames(root, name, x0, slope, count=6, time=lambda k: 0.1 * k):
    """A run folder of `count` frames: a Gaussian column in x around x0 + slope * y;
    frame k carries the time ``time(k)``."""
    nz, ny, nx = SHAPE
    y = np.arange(ny)[:, None] + 0.5
    x = np.arange(nx)[None, :] + 0.5
    folder = root / name
    for k in range(count):
        img = np.exp(-0.5 * ((x - (x0 + 0.1 * k) - slope * y) / 1.5) ** 2)
        d = np.broadcast_to(img, SHAPE) * np.linspace(0.6, 1.0, nz)[:, None, None]
        write_frame(folder / "frames" / frame_name(k), d.astype(np.float32), voxel_size=0.04, frame=k,
                    time=time(k))
    write_json(folder / "run.json", {"kind": "simulation", "probe": {"mean_speed_m_s": 1.0}})
    return folder


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipeline_inputs")
    return _plume_frames(root, "a", 5.0, 0.0), _plume_frames(root, "b", 4.0, 0.3)


#: the paper's setting (rows + MLS) and the default (tracked curves + tube)
METHODS = {"mls": "{method: rows, threshold: 0.02, per_frame: %s}", "tube": "{method: track, per_frame: %s}"}


def _config(tmp_path, a, b, per_frame=True, method="mls", **extra):
    auto = METHODS[method] % str(per_frame).lower()
    text = (f"name: pipe\ninputs: {{first: {a}, second: {b}}}\n"
            f"centre_lines: {{first: auto, second: auto, {'control_points: 8, ' if method == 'mls' else ''}auto: {auto}}}\n"
            f"deformation: {extra.pop('deformation', f'{{method: {method}}}')}\n"
            f"t: {extra.pop('t', '{kind: ramp, start: 0.0, end: 1.0}')}\n"
            # by default fractional frames of the first input
            f"speed: {extra.pop('speed', '{mode: paper, v1: 2.0, v2: 1.0}')}\n")
    for k, v in extra.items():
        text += f"{k}: {v}\n"
    path = tmp_path / "interp.yaml"
    path.write_text(text)
    return load_interpolation_config(path)


def _lines(rec):
    """What a run recorded of its centre lines (MLS control points, or tube curves)."""
    c = rec["centre_lines"]
    if "curves_first" in c:
        return [c["curves_first"], c["curves_second"]]
    return [c["control_points_first"], c["control_points_second"]]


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


@pytest.mark.parametrize("writer_cls", [FrameWriter, SerialWriter])
def test_writer_lets_go_of_written_frames_unless_it_recycles_them(writer_cls):
    """The simulator hands the writer a new array per frame and never takes one back: the
    writer must not keep them all (it did: every frame of a run stayed in host memory)."""
    for recycle in (False, True):
        opts = {"recycle": True} if recycle else {}      # without: as the simulator and the renderer make it
        w = writer_cls(depth=2, write=lambda target, host, **kw: None, **opts)
        arrays = [np.full(4, k, np.float32) for k in range(6)]
        for k, a in enumerate(arrays):
            w.put(k, a)
        w.flush()
        kept = []
        while (b := w.free_buffer()) is not None:
            kept.append(b)
        w.close()
        if recycle:
            assert sorted(int(b[0]) for b in kept) == list(range(6))
        else:
            assert kept == []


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


@pytest.mark.parametrize("method", ["mls", "tube"])
@pytest.mark.parametrize("per_frame", [True, False])
def test_threaded_and_serial_io_give_the_same_frames(rt, tmp_path, inputs, per_frame, method):
    cfg = _config(tmp_path, *inputs, per_frame=per_frame, method=method)
    recs = {}
    for threads in (True, False):
        out = tmp_path / f"out_{threads}"
        recs[threads] = run_interpolation(cfg, out, rt, progress=False, io_threads=threads)
        assert [p.name for p in list_frames(out)] == [frame_name(k) for k in range(recs[threads]["frames"]["count"])]
    a, b = (list_frames(tmp_path / f"out_{t}") for t in (True, False))
    assert len(a) == 6
    for pa, pb in zip(a, b):
        np.testing.assert_array_equal(read_frame(pa).density, read_frame(pb).density)
    assert _lines(recs[True]) == _lines(recs[False])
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
    from clfluid.io.run_folder import RunFolder

    real = RunFolder.write_frame

    def flaky(self, index, density, **kw):
        if index == 3:
            raise OSError("disk full (test)")
        return real(self, index, density, **kw)

    monkeypatch.setattr(RunFolder, "write_frame", flaky)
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


class _Seq:
    """Just what frame_loop._load_plan asks of an input sequence."""

    def __init__(self, n):
        self.n = n

    def __len__(self):
        return self.n

    def split(self, index):
        from clfluid.deform.sequences import InputSequence
        return InputSequence.split(self, index)


@pytest.mark.parametrize("lookahead", [0, 1, 2, 3])
@pytest.mark.parametrize("rate", [0.4, 1.0, 1.7, 2.5])
def test_load_plan_keeps_every_frame_until_its_warp_under_lookahead(lookahead, rate):
    """Replay the runner's queue order: loads for frame k + L are queued after frame k's
    warp (L = lookahead; L = 0: at frame k's start), the queue is in order. Every frame
    must find both its input frames in the slots the plan names when its warp runs."""
    from clfluid.deform.frame_loop import _load_plan

    n_out = 40
    seqs = (_Seq(int(np.ceil(rate * n_out)) + 2), _Seq(n_out))
    indices = (rate * np.arange(n_out), np.arange(n_out, dtype=float))
    protect = max(1, lookahead)
    loads, plan = _load_plan(seqs, indices, 2 * protect + 1, protect)
    content = [{}, {}]                  # slot -> frame index, per sequence
    done = 0

    def issue(f):
        nonlocal done
        for j, i, slot in loads[done:plan[f][-1][0]]:
            content[j][slot] = i
        done = plan[f][-1][0]

    for f in range(min(lookahead, n_out)):
        issue(f)
    for k in range(n_out):
        if lookahead == 0:
            issue(k)
        for j, (_, lo, hi, w) in enumerate(plan[k]):
            i0, s = seqs[j].split(indices[j][k])
            assert content[j][lo] == i0 and s == w
            if w:
                assert content[j][hi] == i0 + 1
        if lookahead and k + lookahead < n_out:
            issue(k + lookahead)
    assert done == len(loads)
    # each input frame is read once when played forward
    for j in range(2):
        read = [i for jj, i, _ in loads if jj == j]
        assert len(read) == len(set(read))
    with pytest.raises(ValueError, match="capacity"):
        _load_plan(seqs, indices, 2 * protect - 1, protect)


@pytest.mark.parametrize("method", ["mls", "tube"])
@pytest.mark.parametrize("per_frame", [True, False])
def test_lookahead_does_not_change_the_frames(rt, tmp_path, inputs, monkeypatch, per_frame, method):
    """Loading ahead only reorders the queue: lookahead 0, 1 and 2 give the same bits."""
    from clfluid.deform import frame_loop

    cfg = _config(tmp_path, *inputs, per_frame=per_frame, method=method)
    got = {}
    for la in (0, 1, 2):
        monkeypatch.setattr(frame_loop, "LOOKAHEAD", la)
        out = tmp_path / f"la{la}"
        rec = run_interpolation(cfg, out, rt, progress=False, io_threads=la != 1)
        got[la] = ([read_frame(p).density for p in list_frames(out)], _lines(rec))
    for la in (1, 2):
        assert got[la][1] == got[0][1]
        for a, b in zip(got[0][0], got[la][0]):
            np.testing.assert_array_equal(a, b)


def test_blended_profile_is_the_profile_of_the_blended_frame(rt, rng):
    """The runner profiles each input frame once and blends mass and moment for a
    fractional frame: for non-negative fields that is the profile of the blended field
    (float64 reference), and w = 0 returns the first frame's profile unchanged."""
    from clfluid.deform.centroids import FrameKernels
    from clfluid.deform.frame_loop import blend_profiles
    from clfluid.reference import centroids as ref

    fk = FrameKernels(rt)
    a = rng.uniform(0, 1, (6, 20, 16)).astype(np.float32) ** 3
    b = np.roll(a, 4, axis=2) * 0.5
    pa = [x.astype(np.float64) for x in fk.row_centroids(cla.to_device(rt.queue, a))]
    pb = [x.astype(np.float64) for x in fk.row_centroids(cla.to_device(rt.queue, b))]
    for w in (0.25, 0.5, 0.9):
        mass, cen = blend_profiles(pa[0], pa[1], pb[0], pb[1], w)
        want_m, want_c = ref.row_centroids((1 - w) * a.astype(np.float64) + w * b.astype(np.float64))
        np.testing.assert_allclose(mass, want_m, rtol=2e-6)
        np.testing.assert_allclose(cen, want_c, rtol=2e-6)
        assert not np.allclose(cen, pa[1], rtol=1e-3)      # it moved towards b
    m0, c0 = blend_profiles(pa[0], pa[1], pb[0], pb[1], 0.0)
    np.testing.assert_array_equal(m0, pa[0])
    np.testing.assert_array_equal(c0, pa[1])
    # an empty row of both frames has mass 0 and centroid 0
    z = np.zeros(3)
    np.testing.assert_array_equal(blend_profiles(z, z, z, z, 0.5)[1], z)


def test_hand_given_lines_drive_the_tube_deformation_with_widths_measured_in_the_frames(rt, tmp_path, inputs):
    """A polyline for one input and key frames for the other: the tube curves follow
    them, with each frame's width measured in its image."""
    a, b = inputs
    text = (f"name: hand\ninputs: {{first: {a}, second: {b}}}\n"
            "centre_lines:\n  first: [[5.0, 0.5], [5.0, 19.5]]\n"
            "  second: [{frame: 0, line: [[4.0, 0.5], [10.0, 19.5]]}, {frame: 5, line: [[4.5, 0.5], [10.5, 19.5]]}]\n"
            "t: {kind: constant, value: 0.5}\nspeed: {mode: none}\n")
    path = tmp_path / "hand.yaml"
    path.write_text(text)
    rec = run_interpolation(load_interpolation_config(path), tmp_path / "out", rt, progress=False)
    first, second = rec["centre_lines"]["curves_first"], rec["centre_lines"]["curves_second"]
    assert rec["centre_lines"]["first"]["kind"] == "polyline" and rec["centre_lines"]["second"]["kind"] == "keys"
    assert np.allclose(np.asarray(first[0]["points"])[:, 0], 5.0)
    assert first[0]["end"] == "leaving"                     # it runs to the top edge
    # the plume of _plume_frames has a Gaussian cross-section of 1.5 cells
    assert 1.0 < np.median(first[0]["width"]) < 2.0
    np.testing.assert_allclose(np.asarray(second[5]["points"])[0], [4.5, 0.5], atol=1e-3)
    assert rec["diagnostics"]["max_fold_fraction"] == 0.0


def test_volume_space_matches_the_view_plane_for_smoke_without_depth_motion(rt, tmp_path, inputs):
    """The inputs' plumes do not move in depth: the volume tube map, on 3D curves lifted
    by the smoke's depth, gives nearly the view-plane tube's frames, without folds."""
    got = {}
    for space in ("view-plane", "volume"):
        cfg = _config(tmp_path, *inputs, method="tube", deformation=f"{{method: tube, space: {space}}}")
        rec = run_interpolation(cfg, tmp_path / space, rt, progress=False)
        got[space] = [read_frame(p).density.astype(np.float64) for p in list_frames(tmp_path / space)]
        assert rec["diagnostics"]["max_fold_fraction"] == 0.0
    assert "curves_3d" in rec["centre_lines"] and len(rec["centre_lines"]["curves_3d"]) == len(got["volume"])
    for a, b in zip(got["view-plane"], got["volume"]):
        assert np.abs(a - b).sum() / a.sum() < 0.1


def test_volume_space_needs_the_tube_method(tmp_path, inputs):
    from clfluid.config.loader import ConfigError

    with pytest.raises(ConfigError, match="deformation.space.*volume needs method: tube"):
        _config(tmp_path, *inputs, method="mls", deformation="{method: mls, space: volume}")


@pytest.mark.parametrize("method", ["mls", "tube"])
@pytest.mark.parametrize("per_frame", [True, False])
def test_row_order_warps_with_empty_rows_skipped_give_the_same_frames(rt, tmp_path, inputs, monkeypatch,
                                                                       per_frame, method):
    """The row-order warps (large fields: clfluid.deform.warp.ROW_ORDER_MIN_CELLS), here
    forced on these small ones: the row occupancy of every loaded and every fractional
    (blended) input frame, and the same frames bit for bit."""
    from clfluid.deform import warp

    cfg = _config(tmp_path, *inputs, per_frame=per_frame, method=method)
    run_interpolation(cfg, tmp_path / "columns", rt, progress=False)
    monkeypatch.setattr(warp, "ROW_ORDER_MIN_CELLS", 0)
    calls = []
    rows_kernel = warp.SliceWarp._occupancy
    monkeypatch.setattr(warp.SliceWarp, "_occupancy",
                        lambda self, occ, shape: calls.append(rows_kernel(self, occ, shape)) or calls[-1])
    run_interpolation(cfg, tmp_path / "rows", rt, progress=False)
    assert calls and all(c is not None for c in calls)        # every frame's warp took the row order
    a, b = list_frames(tmp_path / "columns"), list_frames(tmp_path / "rows")
    assert len(a) == len(b) > 0
    for pa, pb in zip(a, b):
        np.testing.assert_array_equal(read_frame(pa).density, read_frame(pb).density)


def test_same_time_indices_pair_frames_of_the_same_simulated_time():
    from clfluid.deform.schedules import same_time_indices

    (i1, i2), step = same_time_indices([0.1, 0.2], [10, 5])
    assert step == 0.2
    np.testing.assert_array_equal(i1, [1, 3, 5, 7, 9])        # frame i at (i + 1) 0.1 s
    np.testing.assert_array_equal(i2, [0, 1, 2, 3, 4])
    (i1, i2), step = same_time_indices([0.15, 0.1], [4, 12])
    np.testing.assert_allclose(i1, [0, 1, 2, 3]) and np.testing.assert_allclose(i2, [0.5, 2, 3.5, 5])
    assert same_time_indices([0.1, 0.1], [5, 7]) is None         # the same interval: frame k with frame k
    assert same_time_indices([0.1, None], [5, 7]) is None        # not known: frame k with frame k
    assert len(same_time_indices([0.1, 0.2], [10, 5], frames=3)[0][0]) == 3


def test_inputs_saved_at_different_intervals_are_paired_by_simulated_time(rt, tmp_path, inputs):
    """speed.mode none means the same simulated time from both inputs: a run saved every
    frame and one saved every other frame are paired at the same times (the finer one at
    every other frame), and the run records it; with t = 0 each output frame is the
    first input's frame of that time (identity map)."""
    import json

    a, b = inputs
    for folder, every in ((a, 1), (b, 2)):
        rec = json.loads((folder / "run.json").read_text())
        rec["config"] = {"time": {"dt": 0.05, "save_every": every}}
        (folder / "run.json").write_text(json.dumps(rec))
    try:
        cfg = _config(tmp_path, a, b, method="mls", speed="{mode: none}", t="{kind: constant, value: 0.0}")
        rec = run_interpolation(cfg, tmp_path / "out", rt, progress=False)
    finally:
        for folder in (a, b):
            rec0 = json.loads((folder / "run.json").read_text())
            rec0.pop("config", None)
            (folder / "run.json").write_text(json.dumps(rec0))
    assert rec["speed"]["aligned_by"] == "simulated time"
    assert rec["speed"]["input_frame_interval_s"] == [0.05, 0.1] and rec["speed"]["frame_interval_s"] == 0.1
    assert rec["source_index"]["first"] == [1.0, 3.0, 5.0] and rec["source_index"]["second"] == [0.0, 1.0, 2.0]
    out = [read_frame(p).density for p in list_frames(tmp_path / "out")]
    assert len(out) == 3
    for k, i in enumerate((1, 3, 5)):
        np.testing.assert_allclose(out[k], read_frame(list_frames(a)[i]).density, atol=1e-5)


@pytest.mark.parametrize("speed, every", [("{mode: none}", (1, 2)), ("{mode: paper, v1: 2.0, v2: 1.0}", (1, 1))])
def test_interpolated_frames_carry_the_inputs_simulated_time(rt, tmp_path, speed, every):
    """Output frame k carries the simulated time it stands for, as the simulations'
    frames do (step times dt): with speed.mode none that of the input frames it was made
    from (inputs saved every step and every other step: the first input's frames 1, 3,
    5 and the second's 0, 1, 2); the speed modes re-time the inputs, and frame k stands
    for the inputs' frame k. An interpolation of interpolations goes on from the times
    its inputs recorded."""
    dt = 0.05
    runs = []
    for name, x0, e in zip("ab", (5.0, 4.0), every):
        folder = _plume_frames(tmp_path, name, x0, 0.2, count=6, time=lambda k, e=e: (k + 1) * e * dt)
        write_json(folder / "run.json", {"kind": "simulation", "probe": {"mean_speed_m_s": 1.0},
                                         "config": {"time": {"dt": dt, "save_every": e}}})
        runs.append(folder)
    a, b = runs
    cfg = _config(tmp_path, a, b, method="tube", speed=speed, t="{kind: constant, value: 0.3}")
    rec = run_interpolation(cfg, tmp_path / "out", rt, progress=False)
    times = [read_frame(p).time for p in list_frames(tmp_path / "out")]
    assert len(times) >= 3
    if speed == "{mode: none}":
        for k, (i, j) in enumerate(zip(rec["source_index"]["first"], rec["source_index"]["second"])):
            assert times[k] == read_frame(list_frames(a)[int(i)]).time == read_frame(list_frames(b)[int(j)]).time
    else:           # paper: the first input at half its speed, frame k at the inputs' frame k
        assert rec["source_index"]["first"][1] == 0.5
        assert times == [read_frame(p).time for p in list_frames(b)][:len(times)]
    np.testing.assert_array_equal(np.float32(times), np.float32(rec["frames"]["time_s"]))   # a float32 in OpenEXR
    again = _config(tmp_path, tmp_path / "out", tmp_path / "out", method="tube", speed="{mode: none}",
                    t="{kind: constant, value: 0.5}")
    run_interpolation(again, tmp_path / "again", rt, progress=False)
    assert [read_frame(p).time for p in list_frames(tmp_path / "again")] == times
