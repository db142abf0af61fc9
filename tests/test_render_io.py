"""Rendered files (OpenEXR, PNG, GIF, MP4), the render config, the run-folder runner,
the `clfluid render` and `clfluid bench render` commands and the figure layouts."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from clfluid.config.loader import ConfigError
from clfluid.config.render import (
    RenderConfig,
    load_render_config,
    render_config_from_dict,
)
from clfluid.io.frames import FrameError, write_frame
from clfluid.render import animation, images, layout
from clfluid.render import runner as render_runner
from clfluid.io.selection import FrameSelectionError, parse_frames, select_frames
from clfluid.render.runner import RenderError, render_run
from clfluid.sim.runner import RunFolderError

REPO = Path(__file__).resolve().parents[1]
TINY = ["image.width=20", "image.height=14"]


def _rgba(rng, h=9, w=12):
    a = rng.uniform(0.0, 1.5, (h, w, 4)).astype(np.float32)
    a[..., 3] = rng.uniform(0.0, 1.0, (h, w))
    return a


def _meta():
    return {"frame": 7, "camera": {"projection": "orthographic", "yaw_deg": 10.0, "elevation_deg": 0.0,
                                   "zoom": 1.0, "fov_deg": 30.0, "origin": [1, 2, -3], "forward": [0, 0, 1],
                                   "volume_shape_zyx": [4, 5, 6]}, "voxel_size_m": 0.02}


def test_exr_has_rgba_float_channels_and_camera_metadata(tmp_path, rng):
    import OpenEXR

    a = _rgba(rng)
    p = images.write_exr(tmp_path / "f.exr", a, _meta())
    with OpenEXR.File(str(p), separate_channels=True) as f:
        chans = f.channels()
        assert sorted(chans) == ["A", "B", "G", "R"]
        assert all(chans[c].pixels.dtype == np.float32 for c in "RGBA")
        hdr = f.header()
        assert hdr["frame"] == 7 and hdr["cameraProjection"] == "orthographic" and hdr["cameraYaw"] == 10.0
        assert list(hdr["volumeShape"]) == [4, 5, 6]
        assert np.array_equal(chans["G"].pixels, a[..., 1])
    assert np.array_equal(images.read_exr(p), a)
    assert images.read_exr_meta(p)["camera"]["yaw_deg"] == 10.0
    assert not list(tmp_path.glob(".*"))  # no temporary left behind


def test_png_is_srgb_with_straight_alpha_readable_by_imageio(tmp_path):
    import imageio.v3 as iio

    a = np.zeros((2, 3, 4), np.float32)
    a[0, 0] = (0.5, 0.5, 0.5, 1.0)             # linear 0.5 -> sRGB 0.7354 -> 188
    a[0, 1] = (0.25, 0.0, 0.0, 0.5)            # premultiplied: straight red 0.5 -> 188, alpha 128
    a[0, 2] = (0.25, 0.25, 0.25, 1.0)          # exposure +1 makes it 0.5 -> 188
    px = images.write_png(tmp_path / "f.png", a, _meta(), exposure=0.0)
    got = iio.imread(tmp_path / "f.png")
    assert got.shape == (2, 3, 4) and got.dtype == np.uint8 and np.array_equal(got, px)
    assert tuple(got[0, 0]) == (188, 188, 188, 255)
    assert tuple(got[0, 1]) == (188, 0, 0, 128)
    assert tuple(got[1, 0]) == (0, 0, 0, 0)
    assert tuple(images.write_png(tmp_path / "g.png", a, _meta(), exposure=1.0)[0, 2]) == (188, 188, 188, 255)
    assert np.allclose(images.read_png(tmp_path / "f.png"), got / 255.0)
    assert images.read_png_meta(tmp_path / "f.png")["frame"] == 7
    v = np.linspace(0, 1, 11)
    assert np.allclose(images.srgb_to_linear(images.linear_to_srgb(v)), v)


def test_read_errors_name_the_file(tmp_path):
    with pytest.raises(images.ImageError, match="not found"):
        images.read_exr(tmp_path / "missing.exr")
    (tmp_path / "bad.exr").write_bytes(b"not an exr")
    with pytest.raises(images.ImageError, match="bad.exr"):
        images.read_exr(tmp_path / "bad.exr")


def test_gif_and_mp4_are_readable_by_imageio(tmp_path, rng):
    import imageio.v3 as iio

    frames = [rng.integers(0, 255, (15, 21, 4), dtype=np.uint8) for _ in range(4)]  # odd sizes
    animation.write_gif(tmp_path / "a.gif", frames, fps=10)
    gif = iio.imread(tmp_path / "a.gif")
    assert gif.shape[:3] == (4, 15, 21)
    animation.write_mp4(tmp_path / "a.mp4", frames, fps=10)
    mp4 = iio.imread(tmp_path / "a.mp4")
    assert mp4.shape == (4, 16, 22, 3)     # padded to even sizes for yuv420p
    with pytest.raises(ValueError, match="one size"):
        animation.write_gif(tmp_path / "b.gif", [frames[0], frames[0][:5]])


def test_render_config_defaults_overrides_and_errors(tmp_path):
    cfg = load_render_config(None)
    assert isinstance(cfg, RenderConfig) and (cfg.image.width, cfg.image.height) == (512, 512)
    assert load_render_config(None, ["camera.yaw=30"]).camera.yaw == 30.0
    example = load_render_config(REPO / "experiments" / "renders" / "default.yaml")
    assert example.light == cfg.light and example.march == cfg.march and example.scene == cfg.scene
    assert render_config_from_dict({"animation": {"gif": True}}).animation.gif
    with pytest.raises(ConfigError, match="camera.projection"):
        load_render_config(None, ["camera.projection=fisheye"])
    with pytest.raises(ConfigError, match="unknown key"):
        load_render_config(None, ["smoke.colour=1"])
    with pytest.raises(ConfigError, match=r"background\[3\]"):
        load_render_config(None, ["background=[0, 0, 0, 2]"])
    with pytest.raises(ConfigError, match="light.direction"):
        load_render_config(None, ["light.direction=[0, 0, 0]"])
    with pytest.raises(ConfigError, match="animation"):
        load_render_config(None, ["output.png=false", "animation.gif=true"])


def _run_folder(path, n=3, shape=(5, 8, 9), bad=None):
    rng = np.random.default_rng(3)
    for i in range(n):
        d = np.zeros(shape, np.float32)
        d[1:4, 2:6, 2 + i:5 + i] = rng.uniform(0.5, 1.0, (3, 4, 3))
        if i == bad:
            d[0, 0, 0] = np.nan
        write_frame(path / "frames" / f"density_{i:04d}.exr", d, voxel_size=0.05, frame=i, time=0.1 * i)
    (path / "run.json").write_text(json.dumps({"kind": "simulation", "config": {"name": "tiny"}}))
    return path


def test_render_run_writes_images_and_record(rt, tmp_path):
    run = _run_folder(tmp_path / "run")
    cfg = load_render_config(None, TINY + ["animation.gif=true"])
    rec = render_run(run, tmp_path / "out", cfg, rt, frames=slice(0, 3, 2), progress=False)
    out = tmp_path / "out"
    names = sorted(p.name for p in (out / "images").iterdir())
    assert names == ["frame_0000.exr", "frame_0000.png", "frame_0002.exr", "frame_0002.png"]
    assert (out / "animation.gif").is_file()
    saved = json.loads((out / "render.json").read_text())
    assert saved["frames"]["indices"] == [0, 2] and rec["frames"]["indices"] == [0, 2]
    assert saved["source"]["run_dir"] == str(run.resolve()) and saved["source"]["kind"] == "simulation"
    assert [p["frame"] for p in saved["timings"]["per_frame_ms"]] == [0, 2]
    assert all(p["light_ms"] >= 0 and p["view_ms"] > 0 for p in saved["timings"]["per_frame_ms"])
    assert saved["config"]["image"] == {"width": 20, "height": 14}
    img = images.read_exr(out / "images" / "frame_0002.exr")
    assert img.shape == (14, 20, 4)
    assert images.read_exr_meta(out / "images" / "frame_0002.exr")["frame"] == 2
    a, b = images.read_png(out / "images" / "frame_0000.png"), images.read_png(out / "images" / "frame_0002.png")
    assert np.abs(a - b).max() > 0.05      # the smoke moved
    # a second run refuses the non-empty folder and leaves it as it was
    with pytest.raises(RunFolderError, match="not empty"):
        render_run(run, out, cfg, rt, progress=False)
    assert sorted(p.name for p in (out / "images").iterdir()) == names
    rec = render_run(run, out, cfg, rt, frames=[1], overwrite=True, progress=False)
    assert sorted(p.name for p in (out / "images").iterdir()) == ["frame_0001.exr", "frame_0001.png"]


def test_render_draws_the_runs_obstacles_and_box_where_they_project(rt, tmp_path):
    """scene.obstacles draws the obstacles of the run's own config (run.json) and
    changes exactly the pixels they cover; scene.box the outermost ring of pixels of
    this front view; every other pixel is unchanged."""
    run = _run_folder(tmp_path / "run", n=1)              # (nz, ny, nx) = (5, 8, 9), h = 0.05
    rec = json.loads((run / "run.json").read_text())
    # the solid cells: x 5..7, y 1..2, every z (test_render's obstacle_boxes test)
    rec["config"]["obstacles"] = [{"centre": [0.325, 0.1, 0.125], "half_size": [0.06, 0.06, 0.2]}]
    (run / "run.json").write_text(json.dumps(rec))
    size = ["image.width=18", "image.height=16"]          # half a voxel per pixel, the box fills the image

    def image(name, *sets):
        render_run(run, tmp_path / name, load_render_config(None, size + list(sets)), rt, progress=False)
        return images.read_exr(tmp_path / name / "images" / "frame_0000.exr")

    plain = image("plain")
    with_obstacles = image("obstacles", "scene.obstacles=true")
    with_box = image("box", "scene.box=true")
    # pixel (col, row) looks along z at x = (col + 0.5) / 2, y = 8 - (row + 0.5) / 2 voxels
    x = (np.arange(18) + 0.5) / 2
    y = 8 - (np.arange(16) + 0.5) / 2
    covered = ((y > 1) & (y < 3))[:, None] & ((x > 5) & (x < 8))[None, :]
    np.testing.assert_array_equal(np.any(with_obstacles != plain, axis=-1), covered)
    assert np.all(with_obstacles[covered, 3] == 1.0)
    ring = np.ones((16, 18), bool)
    ring[1:-1, 1:-1] = False
    np.testing.assert_array_equal(np.any(with_box != plain, axis=-1), ring)
    saved = json.loads((tmp_path / "obstacles" / "render.json").read_text())
    assert saved["scene"] == {"obstacles_voxels": [[5.0, 1.0, 0.0, 8.0, 3.0, 5.0]], "box": False}
    del rec["config"]["obstacles"]                        # a run without obstacles (an interpolation's)
    (run / "run.json").write_text(json.dumps(rec))
    np.testing.assert_array_equal(image("none", "scene.obstacles=true"), plain)


def test_render_run_validates_before_writing(rt, tmp_path):
    run = _run_folder(tmp_path / "run", bad=2)
    cfg = load_render_config(None, TINY)
    with pytest.raises(FrameSelectionError, match=r"\[7\] not in the run folder"):
        render_run(run, tmp_path / "o1", cfg, rt, frames=[0, 7], progress=False)
    with pytest.raises(RenderError, match="no frames"):
        render_run(tmp_path, tmp_path / "o2", cfg, rt, progress=False)
    with pytest.raises(RunFolderError, match="outside the run folder"):
        render_run(run, run / "renders", cfg, rt, progress=False)
    with pytest.raises(FrameError, match="NaN"):         # found at frame 2, after 0 and 1
        render_run(run, tmp_path / "o3", cfg, rt, progress=False)
    assert not any(p.exists() for p in (tmp_path / "o1", tmp_path / "o2", tmp_path / "o3", run / "renders"))
    assert not list(tmp_path.glob(".o3*"))                # the staging folder is gone too


def test_a_failed_image_write_in_the_writer_thread_stops_the_render_and_leaves_nothing(rt, tmp_path, monkeypatch):
    run = _run_folder(tmp_path / "run")
    cfg = load_render_config(None, TINY)
    real = images.write_png
    written = []

    def flaky(path, rgba, meta, **kw):
        if meta["frame"] == 1:
            raise OSError("disk full")
        written.append(meta["frame"])
        return real(path, rgba, meta, **kw)

    monkeypatch.setattr(render_runner, "write_png", flaky)     # the name the runner calls
    with pytest.raises(OSError, match="disk full"):
        render_run(run, tmp_path / "out", cfg, rt, progress=False)
    assert written[0] == 0 and 1 not in written            # in order; the failed frame never landed
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob(".out*"))


def test_a_slice_past_the_last_frame_is_refused_not_cut_short():
    available = {i: f"density_{i:04d}.exr" for i in range(90)}
    assert select_frames(available, parse_frames("0:90:10")) == list(range(0, 90, 10))
    assert select_frames(available, parse_frames("::30")) == [0, 30, 60]
    assert select_frames(available, parse_frames("-10:")) == list(range(80, 90))
    with pytest.raises(FrameSelectionError, match=r"0:200:10 reaches past the run's 90 frames .* only 9 of them"):
        select_frames(available, parse_frames("0:200:10"))
    with pytest.raises(FrameSelectionError, match="reaches past"):
        select_frames(available, parse_frames("95:"))


def test_parse_frames():
    assert parse_frames("0:90:10") == slice(0, 90, 10)
    assert parse_frames("::2") == slice(None, None, 2)
    assert parse_frames("3,5") == [3, 5]
    for bad in ("a:b", "1:2:0", "1:2:3:4", ""):
        with pytest.raises(FrameSelectionError, match="--frames"):
            parse_frames(bad)


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "clfluid", *args], check=False, cwd=REPO, capture_output=True,
                          text=True, timeout=timeout)


def test_render_command(tmp_path):
    run = _run_folder(tmp_path / "run")
    res = _cli("render", str(run), "--out", str(tmp_path / "out"), "--frames", "1:", "--no-progress",
               *[a for s in TINY for a in ("--set", s)])
    assert res.returncode == 0, res.stderr
    assert "complete: 2 images" in res.stdout
    assert (tmp_path / "out" / "images" / "frame_0002.png").is_file()
    res = _cli("render", str(run), "--out", str(tmp_path / "o2"), "--frames", "x")
    assert res.returncode == 2 and "--frames" in res.stderr
    res = _cli("render", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o3"))
    assert res.returncode == 2 and "not found" in res.stderr
    res = _cli("render", str(run), "--out", str(tmp_path / "o4"), "--set", "camera.zoom=-1")
    assert res.returncode == 2 and "camera.zoom" in res.stderr
    assert not (tmp_path / "o2").exists() and not (tmp_path / "o4").exists()


def test_bench_render_prints_passes_and_the_numpy_ratio(tmp_path):
    out = tmp_path / "bench.json"
    res = _cli("bench", "render", "--resolution", "12,10,6", "--image", "24", "--repeats", "1", "--json", str(out))
    assert res.returncode == 0, res.stderr
    assert "(12, 10, 6)" in res.stdout and "NumPy" in res.stdout
    (grid,) = json.loads(out.read_text())["grids"]
    assert grid["grid"] == [12, 10, 6] and grid["image"] == [24, 24]
    assert grid["light_ms"] > 0 and grid["view_ms"] > 0 and grid["ratio"] > 0


def test_layout_strip_and_grid(tmp_path, rng):
    pngs = []
    for i in range(3):
        p = tmp_path / f"{i}.png"
        images.write_png(p, _rgba(rng, 10, 16), {"frame": i})
        pngs.append(p)
    fig = layout.strip(pngs, labels=["a", "b", "c"], title="strip")
    assert len(fig.axes) == 3
    assert {t.get_text() for ax in fig.axes for t in ax.texts} == {"a", "b", "c"}
    g = layout.grid([images.read_png(p) for p in pngs] + [rng.integers(0, 255, (10, 16, 3), dtype=np.uint8)],
                    2, 3, labels=list("wxyz"), row_labels=["r0", "r1"], col_labels=["c0", "c1", "c2"])
    assert len(g.axes) == 6
    texts = {t.get_text() for ax in g.axes for t in ax.texts}
    assert {"w", "z", "r1", "c2"} <= texts
    g.savefig(tmp_path / "grid.png")
    assert (tmp_path / "grid.png").stat().st_size > 0
    with pytest.raises(ValueError, match="labels"):
        layout.strip(pngs, labels=["a"])
    with pytest.raises(ValueError, match="do not fit"):
        layout.grid(pngs, 1, 2)
