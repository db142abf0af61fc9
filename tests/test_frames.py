"""OpenEXR frame files: layout, round trip, atomic writes, clear errors."""

import numpy as np
import OpenEXR
import pytest

from clfluid.io.frames import FrameError, list_frames, read_frame, write_frame


def test_round_trip_keeps_values_layout_and_header(tmp_path, rng):
    d = rng.random((7, 11, 13), dtype=np.float32)
    vel = tuple(rng.standard_normal((7, 11, 13)).astype(np.float32) for _ in range(3))
    path = write_frame(tmp_path / "frames" / "density_0003.exr", d, voxel_size=0.02, frame=3, time=0.12,
                       step=3, velocity=vel)
    f = read_frame(path, velocity=True)
    np.testing.assert_array_equal(f.density, d)
    for name, comp in zip(("vx", "vy", "vz"), vel):
        np.testing.assert_array_equal(f.velocity[name], comp)
    assert (f.frame, f.step) == (3, 3)
    assert f.time == pytest.approx(0.12)
    assert f.voxel_size == pytest.approx((0.02,) * 3)
    # the documented raw layout: rows k*ny + j, columns x
    with OpenEXR.File(str(path)) as exr:
        raw = exr.channels()["density"].pixels
        assert raw.dtype == np.float32 and raw.shape == (7 * 11, 13)
        assert raw[2 * 11 + 5, 4] == d[2, 5, 4]
        assert list(exr.header()["volumeShape"]) == [7, 11, 13]
    assert list_frames(tmp_path) == [path]


def test_no_temporary_files_are_left_behind(tmp_path):
    write_frame(tmp_path / "density_0000.exr", np.zeros((2, 3, 4), np.float32), voxel_size=1, frame=0, time=0)
    assert [p.name for p in tmp_path.iterdir()] == ["density_0000.exr"]


def test_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(ValueError, match="velocity vy"):
        write_frame(tmp_path / "density_0000.exr", np.zeros((2, 3, 4), np.float32), voxel_size=1, frame=0,
                    time=0, velocity=(np.zeros((2, 3, 4)), np.zeros((2, 3, 5)), np.zeros((2, 3, 4))))
    assert list(tmp_path.iterdir()) == []


def test_missing_and_truncated_frames_are_clear_errors(tmp_path):
    with pytest.raises(FrameError, match="not found"):
        read_frame(tmp_path / "nope.exr")
    path = write_frame(tmp_path / "density_0000.exr", np.ones((4, 5, 6), np.float32), voxel_size=1, frame=0, time=0)
    data = path.read_bytes()
    bad = tmp_path / "density_0001.exr"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(FrameError, match="density_0001.exr"):
        read_frame(bad)


def test_atomic_writes_get_the_usual_permissions_not_mkstemps_0600(tmp_path):
    import os

    from clfluid.io.atomic import atomic_write_bytes

    old = os.umask(0o022)
    try:
        path = atomic_write_bytes(tmp_path / "x.json", b"{}")
    finally:
        os.umask(old)
    assert path.read_bytes() == b"{}"
    assert (path.stat().st_mode & 0o777) == 0o644


def test_a_staged_folder_replaces_the_output_whole_or_not_at_all(tmp_path):
    import pytest

    from clfluid.io.atomic import staged_folder

    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(RuntimeError):
        with staged_folder(out) as stage:
            (stage / "half.txt").write_text("half")
            raise RuntimeError("broken input")
    assert [p.name for p in tmp_path.iterdir()] == ["out"]          # no .out.partial left
    assert [p.name for p in out.iterdir()] == ["old.txt"]
    with staged_folder(out) as stage:
        (stage / "new.txt").write_text("new")
    assert [p.name for p in out.iterdir()] == ["new.txt"]


@pytest.mark.parametrize("codec", ["zip", "zips", "piz", "rle", "none"])
def test_a_truncated_exr_is_told_from_a_whole_one_by_its_chunk_table(tmp_path, rng, codec):
    """clfluid.io.exr.exr_is_whole (what write_exr checks before it renames a frame into
    place): a whole frame passes; cut anywhere, in the header, the offset table or the
    last chunk, it does not; and OpenEXR itself cannot read the cut file."""
    from clfluid.io.exr import exr_is_whole

    dens = rng.random((6, 40, 24)).astype(np.float32)
    path = write_frame(tmp_path / "density_0000.exr", dens, voxel_size=0.1, frame=0, time=0.0, codec=codec)
    assert exr_is_whole(path)
    data = path.read_bytes()
    for cut in (4, 40, len(data) // 3, len(data) - 200, len(data) - 1):
        bad = tmp_path / f"cut_{cut}.exr"
        bad.write_bytes(data[:cut])
        assert not exr_is_whole(bad), cut
        with pytest.raises(FrameError):
            read_frame(bad)
