"""clfluid studio's server over plain HTTP (no browser: tests/test_studio_browser.py):
the token, the images against Inbetween rendered by clfluid's renderer, the curves'
projection, refusals (400) and failures (500) with the server still serving, two
clients at once, "Save as run" against clfluid interpolate, and the command line."""

import dataclasses
import io
import json
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.parse
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from clfluid.config.interpolation import load_interpolation_config
from clfluid.config.render import RenderConfig
from clfluid.deform.inbetween import Inbetween
from clfluid.io.run_folder import RunFolder
from clfluid.render.camera import make_camera
from clfluid.render.images import to_display
from clfluid.render.render import VolumeRenderer, render_frame
from clfluid.studio.bench import plume_run as bench_plume_run
from clfluid.studio.server import StudioServer
from clfluid.config.loader import ConfigError
from clfluid.studio.session import Studio, View
from clfluid.studio.sources import experiment_reference, source_config

REPO = Path(__file__).resolve().parents[1]
#: the quick grid (nz, ny, nx) of experiments/simulations/wind_quick.yaml
QUICK = (24, 48, 48)
FRAMES = 12
#: the plumes' cell size, m
VOXEL = 0.02


def plume_run(folder, slope, count=FRAMES, broken=(), source_x=0.3):
    """A procedural plume on the quick grid (clfluid bench studio's), leaning by ``slope``
    cells per row from a source at ``source_x`` of the width; frames in ``broken``
    unreadable."""
    return bench_plume_run(folder, slope, count=count, shape=QUICK, broken=broken, cell=VOXEL, source_x=source_x)


def pair_config(a, b):
    """The studio's config of two run folders, as ``clfluid studio A B`` makes it."""
    return source_config([a, b])[0]


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    root = tmp_path_factory.mktemp("studio_pair")
    return plume_run(root / "calm", 0.0), plume_run(root / "windy", 0.4)


@pytest.fixture(scope="module")
def studio(rt, pair):
    return Studio(pair_config(*pair), rt)


@pytest.fixture(scope="module")
def server(studio, tmp_path_factory):
    s = StudioServer(studio, root=tmp_path_factory.mktemp("studio_exports")).start()
    yield s
    s.stop()


def get(url, data=None):
    """``(status, headers, body bytes)`` of a GET (or a POST of ``data``)."""
    req = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"} if data else {})
    try:
        with urllib.request.urlopen(req, timeout=120) as r:
            return r.status, r.headers, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.headers, e.read()


def api(server, path, **params):
    q = urllib.parse.urlencode({"token": server.token, **params})
    return get(f"{server.base}{path}?{q}")


def pixels(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGBA"))


def rendered(density, shape, rt, *, yaw=0.0, elevation=0.0, size=384, shadows=True):
    """``density`` rendered by clfluid's renderer with the render defaults at that camera,
    as the 8-bit sRGB pixels its PNGs hold: what the studio must show. The voxel size is
    the frames' (float32 in the file, as clfluid render takes it)."""
    base = RenderConfig()
    cfg = dataclasses.replace(base, image=dataclasses.replace(base.image, width=size, height=size),
                              camera=dataclasses.replace(base.camera, yaw=yaw, elevation=elevation),
                              light=dataclasses.replace(base.light, shadows=shadows))
    h = float(np.float32(VOXEL))
    rgba, _ = render_frame(VolumeRenderer(rt, shape), density, h, cfg, make_camera(cfg.camera, cfg.image, shape))
    return to_display(rgba)


def test_every_request_needs_the_token(server):
    for path in ("/", "/api/session", "/api/image?k=0&t=0.5", "/static/studio.js"):
        status, _, body = get(server.base + path)
        assert status == 403 and b"token: missing" in body, (path, status, body)
        sep = "&" if "?" in path else "?"
        status, _, body = get(f"{server.base}{path}{sep}token=not-{server.token}")
        assert status == 403 and b"token: wrong" in body, (path, status, body)
    status, headers, body = get(server.url)
    assert status == 200 and b"<title>clfluid studio</title>" in body
    cookie = headers["set-cookie"].split(";")[0]
    req = urllib.request.Request(f"{server.base}/static/studio.js", headers={"Cookie": cookie})
    with urllib.request.urlopen(req, timeout=30) as r:     # the page's scripts come with the cookie
        assert r.status == 200 and b"ImageLoader" in r.read()
    status, _, body = api(server, "/api/session")
    info = json.loads(body)
    assert status == 200 and info["frames"] == FRAMES and info["grid_zyx"] == list(QUICK)
    assert [m["id"] for m in info["methods"]] == ["tube", "mls", "crossfade"]


@pytest.mark.parametrize("method", ["tube", "mls", "crossfade"])
def test_the_image_is_the_inbetween_rendered_by_clfluid(rt, server, pair, method):
    k, t, yaw, elevation, size = 7, 0.3, 25.0, 10.0, 160
    status, headers, body = api(server, "/api/image", k=k, t=t, method=method, yaw=yaw, elevation=elevation,
                                size=size)
    assert status == 200 and headers["content-type"] == "image/png"
    assert "render;dur=" in headers["server-timing"]
    got = pixels(body)
    if method == "crossfade":
        d1, d2 = Inbetween(pair_config(*pair), rt).inputs(k)
        density = ((1.0 - t) * d1.astype(np.float64) + t * d2.astype(np.float64)).astype(np.float32)
    else:
        cfg = server.studio.config(method)
        assert cfg.deformation.method == method
        density = Inbetween(cfg, rt).frame(k, t).density
    want = rendered(density, QUICK, rt, yaw=yaw, elevation=elevation, size=size)
    assert got.shape == want.shape == (size, size, 4)
    assert np.array_equal(got, want), f"{method}: {np.count_nonzero(got != want)} values differ"
    # another t is another image; the inputs are the inputs' frames k
    assert not np.array_equal(pixels(api(server, "/api/image", k=k, t=0.9, method=method, size=size)[2]), got)
    first = pixels(api(server, "/api/image", what="first", k=k, t=t, size=size)[2])
    assert np.array_equal(first, rendered(RunFolder(pair[0]).density(k), QUICK, rt, size=size))


def test_the_preview_is_the_render_without_shadows(rt, server, studio):
    body = api(server, "/api/image", k=4, t=0.6, size=96, shadows=0)[2]
    density, _ = studio.frame(4, 0.6, "tube")
    assert np.array_equal(pixels(body), rendered(density, QUICK, rt, size=96, shadows=False))
    assert not np.array_equal(pixels(body), pixels(api(server, "/api/image", k=4, t=0.6, size=96)[2]))


def test_the_paper_method_is_rows_and_rigid_mls(studio):
    mls, tube = studio.config("mls"), studio.config("tube")
    assert (mls.deformation.method, mls.deformation.variant, mls.centre_lines.auto.method) == ("mls", "rigid", "rows")
    assert tube is studio.base and tube.centre_lines.auto.method == "track"
    assert mls.inputs == tube.inputs and mls.speed == tube.speed


def test_curves_come_in_cells_and_in_the_images_pixels(server, studio):
    status, _, body = api(server, "/api/curves", k=6, t=0.5, size=384)
    c = json.loads(body)
    assert status == 200 and c["width"] == c["height"] == 384
    # the default camera looks along +z at the whole 48 x 48 view plane: 8 pixels a cell, y up
    for name in ("first", "second", "between"):
        cells, px = np.asarray(c[name]["cells"]), np.asarray(c[name]["pixels"])
        assert len(cells) >= 3 and cells.shape == px.shape
        np.testing.assert_allclose(px, np.column_stack([8 * cells[:, 0], 8 * (48 - cells[:, 1])]), atol=2e-3)
    _, curves = studio.frame(6, 0.5, "tube")
    np.testing.assert_allclose(c["between"]["cells"], curves[2], atol=1e-4)
    # the windy input's curve bends to +x, the calm one's stays near x = 14
    first, second = np.asarray(c["first"]["cells"]), np.asarray(c["second"]["cells"])
    assert abs(first[:, 0] - 14).max() < 1.5 and second[-1, 0] > first[-1, 0] + 5
    assert json.loads(api(server, "/api/curves", k=6, t=0.5, method="crossfade")[2])["between"] is None


BAD = [
    ("/api/image", dict(k=3, t=1.5), "t: expected a number 0.0 <= t <= 1.0, got '1.5'"),
    ("/api/image", dict(k=3, t="half"), "t: expected a number 0.0 <= t <= 1.0, got 'half'"),
    ("/api/image", dict(k=FRAMES, t=0.5), f"k: expected an integer 0 <= k <= {FRAMES - 1}, got '{FRAMES}'"),
    ("/api/image", dict(k=2.5, t=0.5), "k: expected an integer"),
    ("/api/image", dict(t=0.5), "k: missing (required)"),
    ("/api/image", dict(k=3, t=0.5, size=2048), "size: expected an integer 16 <= size <= 1024, got '2048'"),
    ("/api/image", dict(k=3, t=0.5, elevation=90), "elevation: expected a number -89.0 <= elevation <= 89.0"),
    ("/api/image", dict(k=3, t=0.5, method="optical-flow"), "method: expected one of tube, mls, crossfade"),
    ("/api/image", dict(k=3, t=0.5, what="third"), "what: expected one of between, first, second"),
    ("/api/image", dict(k=3, t=0.5, shadows="yes"), "shadows: expected one of 0, 1, got 'yes'"),
    ("/api/image", dict(k=3, t=0.5, run="/etc"), "run: unknown parameter"),
    ("/api/curves", dict(k=-1, t=0.5), "k: expected an integer 0 <= k <= 11, got '-1'"),
]


@pytest.mark.parametrize("path, params, message", BAD, ids=[m.split(":")[0] + str(i) for i, (_, _, m) in enumerate(BAD)])
def test_bad_requests_are_400_naming_the_parameter_and_the_server_serves_on(server, path, params, message):
    status, _, body = api(server, path, **params)
    assert status == 400, (status, body)
    assert message in json.loads(body)["error"]
    assert api(server, "/api/image", k=3, t=0.5, size=64)[0] == 200


@pytest.mark.parametrize("body, message", [
    (b"{not json", "body: expected a JSON object"),
    (b"[0.5]", "body: expected a JSON object"),
    (b'{"t": 2}', "t: expected a number 0.0 <= t <= 1.0, got 2"),
    (b'{"t": 0.5, "method": "crossfade"}', "method: expected tube or mls"),
    (b'{"t": 0.5, "name": "../escape"}', "name: expected a folder name"),
    (b'{"t": 0.5, "path": "/tmp/x"}', "path: unknown parameter"),
])
def test_bad_exports_are_400_and_write_nothing(server, body, message):
    before = sorted(server.exports.root.iterdir()) if server.exports.root.exists() else []
    status, _, got = get(f"{server.base}/api/export?token={server.token}", data=body)
    assert status == 400 and message in json.loads(got)["error"], got
    assert (sorted(server.exports.root.iterdir()) if server.exports.root.exists() else []) == before


def test_two_clients_at_once_get_what_one_gets_alone(server):
    views = [dict(k=k, t=t, size=96, yaw=y) for k in (1, 9) for t in (0.15, 0.85) for y in (0.0, -40.0)]
    with ThreadPoolExecutor(4) as pool:
        together = list(pool.map(lambda v: api(server, "/api/image", **v), views))
    assert all(s == 200 for s, _, _ in together)
    server.studio._images = type(server.studio._images)(16)      # forget them: computed again, one by one
    for v, (_, _, body) in zip(views, together):
        assert np.array_equal(pixels(body), pixels(api(server, "/api/image", **v)[2])), v


@pytest.fixture(scope="module")
def broken_server(rt, tmp_path_factory, pair):
    root = tmp_path_factory.mktemp("studio_broken")
    s = StudioServer(Studio(pair_config(pair[0], plume_run(root / "windy", 0.4, broken=(5,))), rt),
                     root=root / "exports").start()
    yield s
    s.stop()


def test_a_frame_that_fails_is_500_with_its_error_and_the_server_serves_on(broken_server):
    status, _, body = api(broken_server, "/api/image", k=5, t=0.5, size=64)
    error = json.loads(body)["error"]
    assert status == 500 and "between image of frame 5 at t = 0.5 (tube) failed" in error
    assert "density_0005" in error, error
    assert api(broken_server, "/api/image", k=4, t=0.5, size=64)[0] == 200
    assert api(broken_server, "/api/image", k=5, t=0.5, size=64)[0] == 500      # not cached as a success


def wait_export(server, job, timeout=300):
    deadline = time.monotonic() + timeout
    while job["state"] == "running":
        assert time.monotonic() < deadline, job
        time.sleep(0.2)     # polling the job, as the page does
        job = json.loads(api(server, f"/api/export/{job['id']}")[2])
    return job


def test_save_as_run_is_the_run_clfluid_interpolate_gives_byte_for_byte(rt, server, tmp_path):
    t = 0.35
    status, _, body = get(f"{server.base}/api/export?token={server.token}",
                          data=json.dumps({"t": t, "method": "tube", "name": "saved"}).encode())
    assert status == 202, body
    job = wait_export(server, json.loads(body))
    assert job["state"] == "complete" and job["done"] == job["total"] == FRAMES, job
    saved = server.exports.root / "saved.yaml"
    assert job["config"] == str(saved) and job["folder"] == str(server.exports.root / "saved")
    cfg = load_interpolation_config(saved)
    assert (cfg.t.kind, cfg.t.value, cfg.deformation.method) == ("constant", t, "tube")
    res = subprocess.run([sys.executable, "-m", "clfluid", "interpolate", str(saved), "--out", str(tmp_path / "cli"),
                          "--no-progress"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    ours, theirs = (sorted((d / "frames").iterdir()) for d in (server.exports.root / "saved", tmp_path / "cli"))
    assert [p.name for p in ours] == [p.name for p in theirs] and len(ours) == FRAMES
    for a, b in zip(ours, theirs):
        assert a.read_bytes() == b.read_bytes(), a.name
    # and it is what the page showed: frame k of the run is the studio's in-between at t
    density, _ = server.studio.frame(8, t, "tube")
    assert np.array_equal(RunFolder(server.exports.root / "saved").density(8), density)
    # a name is taken once
    status, _, body = get(f"{server.base}/api/export?token={server.token}",
                          data=json.dumps({"t": t, "method": "tube", "name": "saved"}).encode())
    assert status == 400 and "name: expected a name not yet taken" in json.loads(body)["error"]


@pytest.mark.parametrize("host, signum, code, experiment", [(None, signal.SIGINT, 130, False),
                                                            ("0.0.0.0", signal.SIGTERM, 143, False),
                                                            (None, signal.SIGINT, 130, True)])
def test_the_command_prints_the_url_and_stops_on_ctrl_c(pair, tmp_path, host, signum, code, experiment):
    extra = ["--host", host] if host else []
    source = [str(fake_experiment(pair, tmp_path / "exp"))] if experiment else [str(pair[0]), str(pair[1])]
    proc = subprocess.Popen([sys.executable, "-m", "clfluid", "studio", *source, "--port", "0",
                             "--out", str(tmp_path / "exports"), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        url = None
        for line in proc.stdout:                      # blocks until the server says where it is
            if "?token=" in line:
                url = line.split()[-1]
                break
        assert url and url.startswith(f"http://{host or '127.0.0.1'}:"), url
        local = url.replace("0.0.0.0", "127.0.0.1")
        with urllib.request.urlopen(local.replace("/?", "/api/session?"), timeout=60) as r:
            info = json.loads(r.read())
        assert info["frames"] == FRAMES
        assert info["reference"] == ({"name": "windy", "frames": FRAMES} if experiment else None)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err
    assert "clfluid studio: stopped" in err and "Traceback" not in err, err
    warned = "warning: --host 0.0.0.0: the studio is reachable from other machines" in err
    assert warned == (host is not None), err
    assert ("the reference is" in err and "(validate stage scores;" in err) == experiment, err


def test_the_command_refuses_a_bad_source_and_names_the_missing_extra(tmp_path):
    def studio(*args, pre=""):
        code = f"import sys; {pre}from clfluid.cli.main import main; sys.exit(main({list(args)!r}))"
        return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)

    res = studio("studio", str(tmp_path))
    assert res.returncode == 2 and "SOURCE: expected RUN_A RUN_B" in res.stderr
    assert "a folder with neither run.json of an interpolation nor experiment.json" in res.stderr
    res = studio("studio", str(tmp_path), str(tmp_path / "absent"))
    assert res.returncode == 2 and "is not a folder" in res.stderr
    res = studio("studio", "a", "b", pre="sys.modules['uvicorn'] = None; ")
    assert res.returncode == 2 and "pip install 'clfluid[studio]'" in res.stderr and "uvicorn" in res.stderr
    assert "Traceback" not in res.stderr


def post(server, path, body):
    status, _, got = get(f"{server.base}{path}?token={server.token}", data=json.dumps(body).encode())
    return status, json.loads(got)


@pytest.fixture
def edit_server(rt, pair, tmp_path):
    s = StudioServer(Studio(pair_config(*pair), rt), root=tmp_path / "exports").start()
    yield s
    s.stop()


def test_a_dragged_curve_point_is_key_frames_that_the_saved_run_reproduces(rt, edit_server, tmp_path):
    server, k, t, size = edit_server, 6, 0.5, 384
    before = pixels(api(server, "/api/image", k=k, t=t, size=size)[2])
    c = json.loads(api(server, "/api/curves", k=k, t=t, size=size)[2])
    station = len(c["between"]["pixels"]) * 2 // 3
    x, y = c["between"]["pixels"][station]
    grabbed = np.asarray(c["between"]["cells"][station])
    status, state = post(server, "/api/edit", dict(k=k, t=t, size=size, station=station, x=x + 48, y=y))
    assert status == 200 and state["revision"] == 1 and len(state["edits"]) == 1, state
    # 48 pixels: 6 cells (the pixels sent are rounded to 1/1000)
    assert state["edits"][0]["delta"] == pytest.approx([6.0, 0.0], abs=1e-3)
    # both inputs' curves are key frames now, every frame of each; the curve moved there
    cfg = server.studio.config("tube")
    assert len(cfg.centre_lines.first) == len(cfg.centre_lines.second) == FRAMES
    assert {"frame", "line"} == set(cfg.centre_lines.first[0])
    moved = json.loads(api(server, "/api/curves", k=k, t=t, size=size)[2])["between"]["cells"]
    near = min(np.linalg.norm(np.asarray(moved) - (grabbed + [6.0, 0.0]), axis=1))
    assert near < 1.5, near
    after = pixels(api(server, "/api/image", k=k, t=t, size=size)[2])
    assert not np.array_equal(after, before)
    # saved as run: the config holds the key frames and its frame k is what is shown
    status, _, body = get(f"{server.base}/api/export?token={server.token}",
                          data=json.dumps({"t": t, "method": "tube", "name": "edited"}).encode())
    job = wait_export(server, json.loads(body))
    assert job["state"] == "complete", job
    saved = load_interpolation_config(server.exports.root / "edited.yaml")
    assert saved.centre_lines.first == cfg.centre_lines.first
    density, _ = server.studio.frame(k, t, "tube")
    assert np.array_equal(RunFolder(server.exports.root / "edited").density(k), density)
    assert np.array_equal(rendered(density, QUICK, rt, size=size), after)
    # undo: the tracked curves again, the image of before
    status, state = post(server, "/api/undo", {"method": "tube"})
    assert status == 200 and state["edits"] == [] and state["revision"] == 2
    assert np.array_equal(pixels(api(server, "/api/image", k=k, t=t, size=size)[2]), before)
    assert server.studio.config("tube").centre_lines.first == "auto"
    # two edits, reset: tracked again
    for dx in (24, -16):
        assert post(server, "/api/edit", dict(k=k, t=t, size=size, station=station, x=x + dx, y=y))[0] == 200
    status, state = post(server, "/api/reset", {"method": "tube"})
    assert status == 200 and state["edits"] == []
    assert np.array_equal(pixels(api(server, "/api/image", k=k, t=t, size=size)[2]), before)


@pytest.mark.parametrize("body, message", [
    (dict(k=6, t=0.5, method="mls", station=3, x=10, y=10), "method: expected tube to edit the curve"),
    (dict(k=6, t=0.5, station=999, x=10, y=10), "station: expected a point of the in-between curve 0 .."),
    (dict(k=6, t=0.5, station=3, x=10, y=10, yaw=90), "yaw: the camera looks along the view plane"),
    (dict(k=6, t=0.5, station=3, x=10), "y: missing (required)"),
    (dict(k=6, t=2, station=3, x=10, y=10), "t: expected a number 0.0 <= t <= 1.0, got 2"),
    (dict(k=6, t=0.5, station=3, x=10, y=10, file="x.yaml"), "file: unknown parameter"),
])
def test_bad_edits_are_400_and_change_nothing(server, body, message):
    status, got = post(server, "/api/edit", body)
    assert status == 400 and message in got["error"], got
    assert server.studio.edits["tube"] == []
    status, got = post(server, "/api/undo", {"method": "crossfade"})
    assert status == 400 and "method: expected one of tube, got 'crossfade'" in got["error"]


def fake_experiment(pair, out):
    """An experiment's output folder as clfluid run leaves it, as far as the studio reads
    it: experiment.json's stages (two simulations, an interpolate stage of them, one of a
    family point, a validate stage scoring the first against the windy input)."""
    from clfluid.config.loader import to_dict
    from clfluid.io.run_folder import write_json

    out.mkdir()
    for name, run in zip(("calm", "windy"), pair):
        (out / name).symlink_to(run)
    resolved = {**to_dict(pair_config(*pair)), "name": "interp", "inputs": {"first": "stage:calm",
                                                                             "second": "stage:windy"}}
    members = {"inputs": {"members": [{"run": "stage:calm", "weight": 0.5}, {"run": "stage:windy", "weight": 0.5}]}}
    write_json(out / "experiment.json", {"stages": {
        "calm": {"kind": "simulate", "folder": "calm"}, "windy": {"kind": "simulate", "folder": "windy"},
        "family_point": {"kind": "interpolate", "folder": "family_point", "resolved": {"config": members}},
        "interp": {"kind": "interpolate", "folder": "interp", "resolved": {"config": resolved}},
        "scores": {"kind": "validate", "folder": "scores",
                   "inputs": {"interpolation": ["interp"], "reference": ["windy"]}}}})
    return out


def test_sources_an_experiment_folder_and_an_interpolation_run_folder(pair, tmp_path):
    from clfluid.config.loader import to_dict
    from clfluid.errors import UsageError
    from clfluid.io.run_folder import write_json

    cfg = pair_config(*pair)
    out = fake_experiment(pair, tmp_path / "exp")
    got, src = source_config([out])
    assert (got.name, got.inputs.first, got.inputs.second) == ("interp", str((out / "calm").resolve()),
                                                              str((out / "windy").resolve()))
    assert got.deformation == cfg.deformation and "stages.interp" in src
    assert source_config([out], ["t.value=0.25"], stage="interp")[0].t.value == 0.25
    # the validate stage that scores it names its reference
    assert experiment_reference(out) == (str((out / "windy").resolve()), "scores")
    (out / "experiment.json").write_text((out / "experiment.json").read_text().replace('"validate"', '"figure"'))
    assert experiment_reference(out, "interp") is None
    with pytest.raises(UsageError, match=r"--stage: expected an interpolate stage of two inputs of .*: interp; "
                                         r"got 'family_point'"):
        source_config([out], stage="family_point")
    with pytest.raises(UsageError, match="--stage: only with an experiment's output folder"):
        source_config(list(pair), stage="interp")
    run = tmp_path / "interp_run"
    write_json(run / "run.json", {"kind": "interpolation", "config": to_dict(cfg)})
    assert source_config([run])[0] == cfg
    with pytest.raises(UsageError, match="a simulation run folder: give the second input too"):
        source_config([pair[0]])


@pytest.fixture(scope="module")
def reference_server(rt, pair, tmp_path_factory):
    """The pair with the first input as the reference: a cross-fade at t = 0 is it exactly."""
    s = StudioServer(Studio(pair_config(*pair), rt, reference=pair[0]),
                     root=tmp_path_factory.mktemp("reference_exports")).start()
    yield s
    s.stop()


def test_the_reference_its_difference_and_image_l1(rt, reference_server, server, pair, tmp_path):
    from clfluid.validation.metrics import image_rel_l1

    s, k = reference_server, 7
    info = json.loads(api(s, "/api/session")[2])
    assert info["reference"] == {"name": pair[0].name, "frames": FRAMES}
    assert json.loads(api(s, "/api/compare", k=k, t=0.0, method="crossfade")[2])["image_l1"] == 0.0
    got = json.loads(api(s, "/api/compare", k=k, t=1.0, method="crossfade")[2])["image_l1"]
    want = image_rel_l1(RunFolder(pair[1]).density(k), RunFolder(pair[0]).density(k))
    assert got == pytest.approx(want, rel=1e-12) and got > 0.1
    tube = json.loads(api(s, "/api/compare", k=k, t=0.5)[2])["image_l1"]
    assert tube == pytest.approx(image_rel_l1(s.studio.frame(k, 0.5, "tube")[0], RunFolder(pair[0]).density(k)))
    ref = pixels(api(s, "/api/image", what="reference", k=k, t=0.5, size=96, yaw=15)[2])
    assert np.array_equal(ref, rendered(RunFolder(pair[0]).density(k), QUICK, rt, size=96, yaw=15))
    same = pixels(api(s, "/api/image", what="difference", k=k, t=0.0, method="crossfade")[2])
    assert same.shape == (48, 48, 4) and len(np.unique(same.reshape(-1, 4), axis=0)) == 1
    apart = pixels(api(s, "/api/image", what="difference", k=k, t=1.0, method="crossfade")[2]).astype(int)
    # the windy plume leans to +x: less smoke (blue) on the calm column, more (red) right of it, above the source
    assert (apart[..., 2] - apart[..., 0]).max() > 50 and (apart[..., 0] - apart[..., 2]).max() > 50
    # without a reference, or past its frames: refused, naming the parameter
    status, _, body = api(server, "/api/image", what="reference", k=k, t=0.5)
    assert status == 400 and "what: expected between, first or second: this studio has no reference" in \
        json.loads(body)["error"]
    assert api(server, "/api/compare", k=k, t=0.5)[0] == 400
    short = Studio(pair_config(*pair), rt, reference=bench_plume_run(tmp_path / "short", 0.2, count=5, shape=QUICK))
    with pytest.raises(ValueError, match=r"k: expected a frame of the reference 0 \.\. 4, got 7"):
        short.compare(View(k, 0.5))
    other = bench_plume_run(tmp_path / "other", 0.2, count=3, shape=(24, 48, 40))
    with pytest.raises(ConfigError, match=r"--reference.*grid \(nz, ny, nx\) = \(24, 48, 40\) is not the inputs'"):
        Studio(pair_config(*pair), rt, reference=other)


def test_a_live_drag_is_one_edit_measured_from_where_it_started(rt, edit_server, pair):
    server, k, t, size = edit_server, 5, 0.4, 384
    c = json.loads(api(server, "/api/curves", k=k, t=t, size=size)[2])
    station = len(c["between"]["pixels"]) // 2
    x, y = c["between"]["pixels"][station]
    for dx, live in ((8, True), (24, True), (40, False)):
        status, state = post(server, "/api/edit", dict(k=k, t=t, size=size, station=station, x=x + dx, y=y,
                                                       live=live))
        assert status == 200 and len(state["edits"]) == 1, state
    assert state["edits"][0]["delta"] == pytest.approx([5.0, 0.0], abs=1e-3)
    # the same as one edit of the whole way, made in a studio of its own
    alone = Studio(pair_config(*pair), rt)
    alone.edit(View(k, t, size=size), station, (x + 40, y))
    assert alone.config("tube") == server.studio.config("tube")
    # the drag ended: the next edit is a new one
    assert len(post(server, "/api/edit", dict(k=k, t=t, size=size, station=station, x=x, y=y))[1]["edits"]) == 2
    assert post(server, "/api/edit", dict(k=k, t=t, station=1, x=1, y=1, live="yes"))[0] == 400


def fake_family(root, slopes=(0.0, 0.2, 0.4), values=(0.0, 0.3, 0.6), key="wind.strength.value"):
    """An experiment's output folder holding a 1D family of plumes, as experiment.json
    records one (its keys, values, members, their stages and complete runs)."""
    names = [f"wind_s{v:g}" for v in values]
    for name, slope in zip(names, slopes):
        plume_run(root / name, slope)
    family_record(root, "wind", [key], [values], ["s"], {n: {key: v} for n, v in zip(names, values)})
    return root, names


def family_record(root, name, keys, values, labels, members):
    """``root/experiment.json`` as clfluid run records a family: its keys, values, labels
    and members (name -> {key: value}), their simulate stages and complete runs."""
    from clfluid.io.run_folder import write_json

    write_json(root / "experiment.json", {
        "families": {name: {"keys": list(keys), "values": [list(v) for v in values], "labels": list(labels),
                            "members": members}},
        "stages": {n: {"kind": "simulate", "folder": n, "hash": f"h{i}"} for i, n in enumerate(members)},
        "runs": {n: {"status": "complete", "hash": f"h{i}"} for i, n in enumerate(members)}})


def served_family(rt, made):
    """``clfluid studio --family`` of ``made`` (a fake family's ``(root, names)``), served:
    yields ``(server, root, names)``."""
    from clfluid.studio.family import family_studio

    root, names = made
    s = StudioServer(family_studio(str(root), rt), root=root / "exports").start()
    yield s, root, names
    s.stop()


@pytest.fixture(scope="module")
def family_server(rt, tmp_path_factory):
    yield from served_family(rt, fake_family(tmp_path_factory.mktemp("family")))


def test_a_family_the_slider_runs_over_its_values_each_pair_its_own(rt, family_server):
    server, root, names = family_server
    fs = server.studio
    got = [(i, w, p) for i, _, w, p in map(fs.locate, (0.0, 0.25, 0.5, 0.75, 1.0))]
    assert [i for i, _, _ in got] == [0, 0, 1, 1, 1]
    np.testing.assert_allclose([(w, p) for _, w, p in got], [(0, 0), (0.5, 0.15), (0, 0.3), (0.5, 0.45), (1, 0.6)],
                               atol=1e-12)
    info = json.loads(api(server, "/api/session")[2])
    assert info["family"]["key"] == "wind.strength.value" and info["family"]["members"] == names
    k = 6
    got = pixels(api(server, "/api/image", k=k, t=0.25, size=96)[2])
    want = Inbetween(pair_config(root / names[0], root / names[1]), rt).frame(k, 0.5).density
    assert np.array_equal(got, rendered(want, QUICK, rt, size=96))
    for what, name in (("first", names[1]), ("second", names[2])):
        shown_ = pixels(api(server, "/api/image", what=what, k=k, t=0.75, size=96)[2])
        assert np.array_equal(shown_, rendered(RunFolder(root / name).density(k), QUICK, rt, size=96)), what
    # saved as run: that pair at its own t, which clfluid interpolate reproduces
    status, _, body = get(f"{server.base}/api/export?token={server.token}",
                          data=json.dumps({"t": 0.75, "method": "tube", "name": "at045"}).encode())
    job = wait_export(server, json.loads(body))
    assert job["state"] == "complete", job
    saved = load_interpolation_config(server.exports.root / "at045.yaml")
    assert (saved.inputs.first, saved.inputs.second) == (str((root / names[1]).resolve()),
                                                        str((root / names[2]).resolve()))
    assert saved.t.value == pytest.approx(0.5)
    density, _ = fs.frame(k, 0.75, "tube")
    assert np.array_equal(RunFolder(server.exports.root / "at045").density(k), density)


def test_over_a_family_a_member_held_out_is_the_reference_of_its_neighbours_inbetween(rt, family_server, server):
    from clfluid.validation.metrics import image_rel_l1

    family, root, names = family_server
    info = json.loads(api(family, "/api/session")[2])
    assert info["reference"]["held_out"] == [{"t": 0.5, "name": names[1], "value": 0.3}]
    k = 7
    member = RunFolder(root / names[1]).density(k)
    between = Inbetween(pair_config(root / names[0], root / names[2]), rt).frame(k, 0.5).density
    got = {what: pixels(api(family, "/api/image", what=what, k=k, t=0.5, held_out=1, size=96)[2])
           for what in ("between", "reference", "first", "second")}
    assert np.array_equal(got["between"], rendered(between, QUICK, rt, size=96))
    assert np.array_equal(got["reference"], rendered(member, QUICK, rt, size=96))
    assert np.array_equal(got["second"], rendered(RunFolder(root / names[2]).density(k), QUICK, rt, size=96))
    # without held_out, t = 0.5 is member 1 itself (the pair it starts, at t 0): another image
    on_member = pixels(api(family, "/api/image", k=k, t=0.5, size=96)[2])
    assert not np.array_equal(on_member, got["between"])
    compared = json.loads(api(family, "/api/compare", k=k, t=0.5, held_out=1)[2])
    assert compared["held_out"] == names[1]
    assert compared["image_l1"] == pytest.approx(image_rel_l1(between, member), rel=1e-6) and compared["image_l1"] > 0.01
    assert api(family, "/api/image", what="difference", k=k, t=0.5, held_out=1)[0] == 200
    # refused, naming why: no held_out; a t that is no member's; held_out where there is no family
    for params, message in ((dict(t=0.5), "held_out: a family's reference is one of its members held out"),
                            (dict(t=0.3, held_out=1), "t: expected the position of a member to hold out with "
                                                      f"held_out=1: 0.5 ({names[1]}); got 0.3"),
                            (dict(t=0.5, held_out=2), "held_out: expected 0 or 1, got '2'")):
        status, _, body = api(family, "/api/compare", k=k, **params)
        assert status == 400 and message in json.loads(body)["error"], body
    status, _, body = api(server, "/api/image", k=k, t=0.5, held_out=1)
    assert status == 400 and "held_out: only over a 1D family" in json.loads(body)["error"]


def test_over_a_family_each_pair_has_its_own_curve_edits_and_saves_them(rt, family_server):
    server, root, names = family_server
    fs = server.studio
    k, size = 5, 192
    curves = json.loads(api(server, "/api/curves", k=k, t=0.75, size=size)[2])
    assert curves["edits"]["edits"] == []
    station = len(curves["between"]["pixels"]) // 2
    x, y = curves["between"]["pixels"][station]
    status, state = post(server, "/api/edit", dict(k=k, t=0.75, size=size, station=station, x=x + 12, y=y))
    assert status == 200 and len(state["edits"]) == 1, state
    # the pair of members 1 and 2 has it, the pair of 0 and 1 not; the page sees each
    assert len(fs.pair(1).edits["tube"]) == 1 and fs.pair(0).edits["tube"] == []
    assert len(json.loads(api(server, "/api/curves", k=k, t=0.75, size=size)[2])["edits"]["edits"]) == 1
    assert json.loads(api(server, "/api/curves", k=k, t=0.25, size=size)[2])["edits"]["edits"] == []
    moved = fs.frame(k, 0.75, "tube")[0]
    # saved as run: the pair at its own t with the key frames, which clfluid interpolate reproduces
    status, _, body = get(f"{server.base}/api/export?token={server.token}",
                          data=json.dumps({"t": 0.75, "method": "tube", "name": "edited045"}).encode())
    job = wait_export(server, json.loads(body))
    assert job["state"] == "complete", job
    saved = load_interpolation_config(server.exports.root / "edited045.yaml")
    assert saved.centre_lines.first != "auto" and saved.centre_lines.second != "auto"
    assert np.array_equal(RunFolder(server.exports.root / "edited045").density(k), moved)
    # undo takes it back, from the pair edited last
    assert post(server, "/api/undo", dict(method="tube"))[1]["edits"] == []
    assert not np.array_equal(fs.frame(k, 0.75, "tube")[0], moved)


def test_a_2d_family_with_one_value_of_a_key_is_refused(rt, tmp_path):
    from clfluid.errors import UsageError
    from clfluid.io.run_folder import read_json, write_json
    from clfluid.studio.family import family_studio

    root, names = fake_family(tmp_path / "f")
    rec = read_json(root / "experiment.json")
    fam = rec["families"]["wind"]
    fam["keys"].append("wind.direction")
    fam["values"].append([0.0])
    for values in fam["members"].values():
        values["wind.direction"] = 0.0
    write_json(root / "experiment.json", rec)
    with pytest.raises(UsageError, match=r"--family: wind has one value of wind.direction; a plane needs two or "
                                         r"more of each key"):
        family_studio(f"{root}:wind", rt)


#: the 2D family's keys, and the plume parameter each sets (plume_run's slope, source_x)
PLANE_KEYS = ("wind.strength.value", "sources.0.centre.0")


def fake_plane_family(root, strengths=(0.0, 0.3, 0.6), xs=(0.25, 0.35)):
    """An experiment's output folder holding a 2D family of plumes (wind strength x
    source position; the plume leans by 2/3 of the strength per row), as experiment.json
    records one; ``(root, {(strength, x): member name})``."""
    names = {(s, x): f"plane_s{s:g}_x{x:g}" for s in strengths for x in xs}
    for (s, x), name in names.items():
        plume_run(root / name, 2.0 * s / 3.0, source_x=x)
    family_record(root, "plane", PLANE_KEYS, [strengths, xs], ["s", "x"],
                  {n: dict(zip(PLANE_KEYS, sx)) for sx, n in names.items()})
    return root, names


@pytest.fixture(scope="module")
def plane_server(rt, tmp_path_factory):
    yield from served_family(rt, fake_plane_family(tmp_path_factory.mktemp("plane")))


def test_a_2d_family_the_point_moves_on_its_plane_among_the_four_members_around_it(rt, plane_server):
    from clfluid.deform.inbetween import MemberInbetween
    from clfluid.experiment.family import Family
    from clfluid.studio.family import PlaneStudio

    server, root, names = plane_server
    ps = server.studio
    assert isinstance(ps, PlaneStudio)
    info = json.loads(api(server, "/api/session")[2])
    assert info["plane"]["keys"] == list(PLANE_KEYS) and info["plane"]["values"] == [[0.0, 0.3, 0.6], [0.25, 0.35]]
    assert {m["name"]: tuple(m["at"]) for m in info["plane"]["members"]} == {n: sx for sx, n in names.items()}
    assert [m["id"] for m in info["methods"]] == ["tube", "crossfade"]
    # (t, s) = (0.75, 0.3): strength 0.45, x 0.28, between four members with bilinear weights
    t, s, k = 0.75, 0.3, 6
    np.testing.assert_allclose(ps.value(t, s), (0.45, 0.28), atol=1e-12)
    members = ps.members_at(t, s)
    assert [Path(d).name for d, _ in members] == [names[0.3, 0.25], names[0.3, 0.35], names[0.6, 0.25],
                                                   names[0.6, 0.35]]
    np.testing.assert_allclose([w for _, w in members], [0.5 * 0.7, 0.5 * 0.3, 0.5 * 0.7, 0.5 * 0.3], atol=1e-12)
    assert members == Family(root).blend_at(list(ps.value(t, s)))
    want = MemberInbetween(ps.config(members), rt).frame(k).density
    got = pixels(api(server, "/api/image", k=k, t=t, s=s, size=96)[2])
    assert np.array_equal(got, rendered(want, QUICK, rt, size=96))
    # the inputs shown are those members
    for i, (d, _) in enumerate(members):
        shown_ = pixels(api(server, "/api/image", what=f"member{i}", k=k, t=t, s=s, size=96)[2])
        assert np.array_equal(shown_, rendered(RunFolder(d).density(k), QUICK, rt, size=96)), i
    curves = json.loads(api(server, "/api/curves", k=k, t=t, s=s, size=96)[2])
    assert [m["name"] for m in curves["members"]] == [Path(d).name for d, _ in members]
    assert all(curves[f"member{i}"]["pixels"] for i in range(4)) and curves["between"]["pixels"]
    # moving inside the cell reads no member frame again, and changes the in-between
    inb, _ = ps.locate(t, s)
    reads = inb.reads
    other = pixels(api(server, "/api/image", k=k, t=0.9, s=0.8, size=96)[2])
    assert inb.reads == reads and not np.array_equal(other, got)
    # on a grid line: two members, on a member: that member (and a copy of weight 0)
    assert [w for _, w in ps.members_at(0.75, 1.0)] == pytest.approx([0.5, 0.5], abs=1e-12)
    assert api(server, "/api/image", what="member2", k=k, t=0.75, s=1.0)[0] == 400
    on = ps.members_at(0.5, 0.0)
    assert [(Path(d).name, w) for d, w in on] == [(names[0.3, 0.25], 1.0), (names[0.3, 0.25], 0.0)]
    np.testing.assert_allclose(ps.frame(k, 0.5, "tube", 0.0)[0], RunFolder(on[0][0]).density(k),
                               rtol=0, atol=2e-3)
    # the cross-fade is the weighted sum of the members
    fade, curves_ = ps.frame(k, t, "crossfade", s)
    np.testing.assert_allclose(fade, sum(w * RunFolder(d).density(k) for d, w in members), rtol=1e-5, atol=1e-7)
    assert curves_[-1] is None
    # saved as run: those members and weights, which clfluid interpolate reproduces
    status, _, body = get(f"{server.base}/api/export?token={server.token}",
                          data=json.dumps({"t": t, "s": s, "method": "tube", "name": "at045_028"}).encode())
    assert status == 202, body
    job = wait_export(server, json.loads(body))
    assert job["state"] == "complete", job
    saved = load_interpolation_config(server.exports.root / "at045_028.yaml")
    assert [(m.run, m.weight) for m in saved.inputs.members] == [(str(Path(d).resolve()), w) for d, w in members]
    for kk in (0, k, FRAMES - 1):
        assert np.array_equal(RunFolder(server.exports.root / "at045_028").density(kk), ps.frame(kk, t, "tube", s)[0])


@pytest.mark.parametrize("path, params, message", [
    ("/api/image", dict(k=0, t=0.5), "s: missing (required"),
    ("/api/image", dict(k=0, t=0.5, s=1.5), "s: expected a number 0.0 <= s <= 1.0, got '1.5'"),
    ("/api/image", dict(k=0, t=0.5, s=0.5, method="mls"), "method: expected tube or crossfade: a 2D family's"),
    ("/api/image", dict(k=0, t=0.5, s=0.5, what="first"), "what: expected one of between, member0"),
    ("/api/compare", dict(k=0, t=0.5, s=0.5), "what: expected between or member0 .. member3: a family studio"),
])
def test_bad_requests_over_a_2d_family_are_400_naming_the_parameter(plane_server, path, params, message):
    server, _, _ = plane_server
    status, _, body = api(server, path, **params)
    assert status == 400 and message in json.loads(body)["error"], body
    assert api(server, "/api/image", k=0, t=0.5, s=0.5, size=32)[0] == 200


def test_s_is_refused_where_the_parameter_is_t_alone(server):
    status, _, body = api(server, "/api/image", k=0, t=0.5, s=0.5)
    assert status == 400 and "s: this studio's parameter is t alone" in json.loads(body)["error"]
