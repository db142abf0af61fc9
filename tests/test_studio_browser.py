"""clfluid studio's page in a real browser: Playwright for Python driving Debian's
Chromium (``/usr/bin/chromium``, never a downloaded browser), headless, against a
studio served in this process on a quick-grid pair (tests/test_studio.py's)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from clfluid.deform.inbetween import Inbetween
from clfluid.studio.server import StudioServer
from clfluid.studio.session import Studio, View
from clfluid.config.interpolation import load_interpolation_config
from clfluid.io.run_folder import RunFolder
from tests.test_studio import (QUICK, fake_family, fake_plane_family, pair, pair_config, plume_run,  # noqa: F401 - fixture
                               rendered)

sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is not installed "
                                                               "(pip install '.[test]')")

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = next((p for p in (shutil.which("chromium"), "/usr/bin/chromium") if p and Path(p).is_file()), None)
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary (Debian: apt-get install chromium; "
                                                         ".ci/run installs it)")
#: where test_the_page_as_a_user_sees_it saves its screenshot besides tmp_path (the docs' image)
SCREENSHOT_ENV = "CLFLUID_STUDIO_SCREENSHOT"
#: the same for the 2D family's page (docs/images/studio_plane.png)
PLANE_SCREENSHOT_ENV = "CLFLUID_STUDIO_PLANE_SCREENSHOT"
TIMEOUT_MS = 60_000


@pytest.fixture(scope="module")
def browser():
    pw = sync_api.sync_playwright().start()
    b = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=["--no-sandbox"])
    yield b
    b.close()
    pw.stop()


@pytest.fixture(scope="module")
def server(rt, pair, tmp_path_factory):  # noqa: F811 - pair is the fixture imported above
    middle = plume_run(tmp_path_factory.mktemp("browser_reference") / "middle", 0.2)   # the parameter between
    s = StudioServer(Studio(pair_config(*pair), rt, reference=middle),
                     root=tmp_path_factory.mktemp("browser_exports")).start()
    yield s
    s.stop()


@pytest.fixture
def page(browser, server):
    context = browser.new_context(viewport={"width": 1400, "height": 900}, accept_downloads=True)
    p = context.new_page()
    p.set_default_timeout(TIMEOUT_MS)
    errors = []
    p.on("pageerror", lambda exc: errors.append(str(exc)))
    yield p
    context.close()
    assert not errors, errors          # no script error on the page


def page_of(context):
    """A new page of ``context`` with the tests' timeout, and the list its script errors go to."""
    page = context.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    errors = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    return page, errors


def open_page(page, server):
    page.goto(server.url)
    page.wait_for_selector("body[data-ready=true]")
    wait_image(page, "between")
    return page


def wait_image(page, what, **meta):
    """Wait until view ``what``'s image is loaded with the view ``meta`` (dataset values)."""
    checks = " && ".join(["img.dataset.state === 'ready'"] + [f"img.dataset.{k} === {json.dumps(str(v))}"
                                                                 for k, v in meta.items()])
    page.wait_for_function(f"() => {{ const img = document.querySelector('#{what} img'); return {checks}; }}")


def shown(page, what="between") -> np.ndarray:
    """The pixels of the image the page displays, read back through a canvas."""
    data = page.evaluate("""(what) => {
        const img = document.querySelector(`#${what} img`);
        const c = document.createElement('canvas');
        c.width = img.naturalWidth; c.height = img.naturalHeight;
        const g = c.getContext('2d');
        g.drawImage(img, 0, 0);
        return {w: c.width, h: c.height, px: Array.from(g.getImageData(0, 0, c.width, c.height).data)};
    }""", what)
    return np.asarray(data["px"], np.uint8).reshape(data["h"], data["w"], 4)


def test_moving_t_changes_the_image_and_it_is_the_inbetween(rt, page, server, pair):  # noqa: F811
    open_page(page, server)
    page.select_option("#size", "256")
    page.locator("#frame").fill("7")
    wait_image(page, "between", k=7, t=0.5, size=256)
    before = shown(page)
    page.locator("#t").fill("0.8")
    wait_image(page, "between", k=7, t=0.8, size=256)
    after = shown(page)
    assert not np.array_equal(before, after)
    inb = Inbetween(pair_config(*pair), rt)
    for t, px in ((0.5, before), (0.8, after)):
        want = rendered(inb.frame(7, t).density, QUICK, rt, size=256)
        assert np.array_equal(px, want), f"t = {t}: {np.count_nonzero(px != want)} values differ"
    assert page.locator("#t-value").inner_text() == "0.80"
    # the method switch: the paper's MLS is another image
    page.select_option("#method", "mls")
    wait_image(page, "between", k=7, t=0.8, method="mls")
    assert not np.array_equal(shown(page), after)


def test_orbiting_by_drag_sends_the_camera(rt, page, server, pair):  # noqa: F811
    open_page(page, server)
    page.select_option("#size", "256")
    wait_image(page, "between", size=256, yaw=0)
    box = page.locator("#between .stage").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x - box["width"] / 4, y + box["height"] / 8, steps=5)
    page.mouse.up()
    yaw, elevation = int(page.locator("#yaw").inner_text()), int(page.locator("#elevation").inner_text())
    # a quarter of the image's width to the left: 45 degrees of yaw; an eighth down: 22.5 up
    assert abs(yaw - 45) <= 1 and abs(elevation - 22.5) <= 1, (yaw, elevation)
    wait_image(page, "between", yaw=yaw, elevation=elevation, size=256)
    wait_image(page, "first", yaw=yaw, elevation=elevation, size=256)
    k, t = 0, float(page.locator("#t").input_value())
    want = rendered(Inbetween(pair_config(*pair), rt).frame(k, t).density, QUICK, rt, yaw=yaw, elevation=elevation,
                    size=256)
    assert np.array_equal(shown(page), want)
    page.click("#camera-reset")
    wait_image(page, "between", yaw=0, elevation=0)


def test_play_steps_through_the_frames(page, server):
    open_page(page, server)
    page.select_option("#size", "128")
    page.click("#play")
    assert page.locator("#play").inner_text() == "Pause"
    for k in (1, 2, 3):
        wait_image(page, "between", k=k, size=64)         # played as previews, half the edge
    page.click("#play")
    assert page.locator("#play").inner_text() == "Play"
    wait_image(page, "between", size=128)                  # paused: the full size


def test_overlays_draw_the_curves_and_turn_off(page, server):
    open_page(page, server)

    def inked():
        return page.evaluate("""() => {
            const c = document.querySelector('#between canvas');
            return c.getContext('2d').getImageData(0, 0, c.width, c.height).data.filter((v, i) => i % 4 === 3 && v).length;
        }""")

    page.wait_for_function("() => document.querySelector('#between canvas').dataset.key !== undefined")
    assert inked() > 100
    page.uncheck("#overlay-inputs")
    page.uncheck("#overlay-between")
    page.wait_for_function("""() => { const c = document.querySelector('#between canvas');
        return !c.getContext('2d').getImageData(0, 0, c.width, c.height).data.some((v, i) => i % 4 === 3 && v); }""")


def test_dragging_a_curve_point_changes_the_inbetween_and_undo_restores_it(rt, page, server):
    open_page(page, server)
    page.select_option("#size", "256")
    page.locator("#frame").fill("7")
    wait_image(page, "between", k=7, size=256, rev=0)
    page.wait_for_function("() => window.studioCurves && window.studioCurves.view.size === 256 "
                           "&& window.studioCurves.view.k === 7")
    before = shown(page)
    points = page.evaluate("() => window.studioCurves.curves.between.pixels")
    px, py = points[len(points) * 2 // 3]
    box = page.locator("#between .stage").bounding_box()
    scale = box["width"] / 256
    x, y = box["x"] + px * scale, box["y"] + py * scale
    try:
        page.mouse.move(x, y)
        page.mouse.down()
        page.mouse.move(x + 40, y, steps=6)
        page.mouse.up()
        page.wait_for_selector("#edits[data-count='1']")          # the drag's live points: one edit
        settled = """() => { const img = document.querySelector('#between img');
            return img.dataset.state === 'ready' && img.dataset.size === '256'
                && img.dataset.rev === document.querySelector('#edits').dataset.revision; }"""
        page.wait_for_function(settled)
        after = shown(page)
        assert not np.array_equal(after, before)
        assert int(page.locator("#yaw").inner_text()) == 0          # a curve drag is no orbit
        density, _ = server.studio.frame(7, 0.5, "tube")
        assert server.studio.config("tube").centre_lines.first != "auto"
        assert np.array_equal(after, rendered(density, QUICK, rt, size=256))
        revision = int(page.locator("#edits").get_attribute("data-revision"))
        assert revision >= 2                                        # live points sent before the release
        page.click("#undo")
        page.wait_for_selector("#edits[data-count='0']")
        page.wait_for_function(settled)
        assert np.array_equal(shown(page), before)
    finally:
        server.studio.reset("tube")


def test_the_reference_shows_beside_with_its_difference_and_image_l1(page, server):
    open_page(page, server)
    assert page.locator("#reference-row").is_hidden()
    page.locator("#frame").fill("8")
    page.check("#show-reference")
    assert page.locator("#reference-row").is_visible()
    wait_image(page, "reference", k=8)
    wait_image(page, "difference", k=8, t=0.5)
    page.wait_for_function("() => (document.querySelector('#l1').dataset.key || '').includes('\"k\":8')")
    want = server.studio.compare(View(8, 0.5))["image_l1"]
    assert page.locator("#l1").inner_text() == f"{want:.3f}"
    page.locator("#t").fill("0.2")
    page.wait_for_function("() => (document.querySelector('#l1').dataset.key || '').includes('\"t\":0.2')")
    assert page.locator("#l1").inner_text() == f"{server.studio.compare(View(8, 0.2))['image_l1']:.3f}"
    assert page.locator("#reference .name").inner_text() == "middle"


def test_without_the_token_the_page_is_refused(browser, server):
    context = browser.new_context()
    p = context.new_page()
    response = p.goto(server.base + "/")
    assert response.status == 403 and "token: missing" in p.content()
    response = p.goto(server.base + "/?token=wrong")
    assert response.status == 403 and "token: wrong" in p.content()
    context.close()


def test_bad_requests_are_400_and_the_page_serves_on(page, server):
    open_page(page, server)
    got = page.evaluate("""async () => {
        const out = [];
        for (const q of ['k=0&t=1.5', 'k=999&t=0.5', 'k=0&t=0.5&size=5000', 'k=0&t=0.5&file=/etc/passwd']) {
            const r = await fetch('/api/image?' + q);
            out.push([r.status, (await r.json()).error]);
        }
        const r = await fetch('/api/export', {method: 'POST', body: '{not json'});
        out.push([r.status, (await r.json()).error]);
        return out;
    }""")
    assert [s for s, _ in got] == [400] * 5, got
    for (_, message), name in zip(got, ("t:", "k:", "size:", "file:", "body:")):
        assert message.startswith(name), message
    page.locator("#t").fill("0.3")
    wait_image(page, "between", t=0.3)
    assert page.locator("#error").is_hidden()


def test_a_frame_that_fails_shows_its_error_and_the_page_recovers(browser, rt, pair, tmp_path):  # noqa: F811
    broken = plume_run(tmp_path / "windy", 0.4, broken=(5,))
    server = StudioServer(Studio(pair_config(pair[0], broken), rt), root=tmp_path / "exports").start()
    context = browser.new_context()
    try:
        page = context.new_page()
        page.set_default_timeout(TIMEOUT_MS)
        open_page(page, server)
        page.locator("#frame").fill("5")
        page.wait_for_selector("#error:not([hidden])")
        assert "frame 5" in page.locator("#error").inner_text() and "density_0005" in page.locator("#error").inner_text()
        page.locator("#frame").fill("4")
        for what in ("between", "first", "second"):
            wait_image(page, what, k=4)
        page.wait_for_selector("#error", state="hidden")     # once the curves of frame 4 are in too
    finally:
        context.close()
        server.stop()


def test_over_a_family_the_slider_names_the_value_and_its_members(browser, rt, tmp_path):
    from clfluid.studio.family import family_studio

    root, names = fake_family(tmp_path / "family")
    server = StudioServer(family_studio(str(root), rt), root=tmp_path / "exports").start()
    context = browser.new_context()
    try:
        page, errors = page_of(context)
        open_page(page, server)
        wait_image(page, "first", k=0, size=384)          # t = 0.5 is member 1: the pair of 1 and 2
        assert np.array_equal(shown(page, "first"), rendered(RunFolder(root / names[1]).density(0), QUICK, rt))
        page.locator("#t").fill("0.75")
        for what in ("between", "first", "second"):
            wait_image(page, what, k=0, size=384)
        wait_image(page, "between", t=0.75)
        assert page.locator("#t-value").inner_text() == "0.75: wind.strength.value = 0.45"
        assert (page.locator("#first .name").inner_text(), page.locator("#second .name").inner_text()) == \
            (names[1], names[2])
        page.locator("#t").fill("0.2")
        wait_image(page, "between", t=0.2)
        assert page.locator("#first .name").inner_text() == names[0]
        # the reference: the member between two others held out, t stops at it, the
        # in-between is its neighbours'; with its difference and image L1
        page.check("#show-reference")
        wait_image(page, "between", t=0.5, held_out=1)
        wait_image(page, "reference", k=0, size=384)
        page.wait_for_function("() => document.querySelector('#l1').dataset.key !== undefined")
        assert (page.locator("#first .name").inner_text(), page.locator("#second .name").inner_text()) == \
            (names[0], names[2])
        assert page.locator("#reference .name").inner_text().startswith(f"{names[1]} (held out")
        want = Inbetween(pair_config(root / names[0], root / names[2]), rt).frame(0, 0.5).density
        assert np.array_equal(shown(page), rendered(want, QUICK, rt))
        assert np.array_equal(shown(page, "reference"), rendered(RunFolder(root / names[1]).density(0), QUICK, rt))
        assert float(page.locator("#l1").inner_text()) > 0
        page.locator("#t").fill("0.9")                       # snaps back to the one member held out
        wait_image(page, "between", t=0.5, held_out=1)
        assert page.locator("#t-value").inner_text() == "0.50: wind.strength.value = 0.3"
        assert not errors, errors
    finally:
        context.close()
        server.stop()


def test_over_a_2d_family_the_point_is_dragged_on_the_plane_among_its_members(browser, rt, tmp_path):
    """A 2D family: the point dragged on the parameter plane; the in-between shown is the
    members' (MemberInbetween) at the point's weights, the members around it are shown with
    their weights, and Save as run saves them. With CLFLUID_STUDIO_PLANE_SCREENSHOT=PATH the
    screenshot is also saved there (docs/images/studio_plane.png)."""
    from clfluid.deform.inbetween import MemberInbetween
    from clfluid.studio.family import family_studio

    root, names = fake_plane_family(tmp_path / "plane")
    server = StudioServer(family_studio(str(root), rt), root=tmp_path / "exports").start()
    ps = server.studio
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    try:
        page, errors = page_of(context)
        open_page(page, server)
        assert page.locator("#first").is_hidden() and page.locator("#members-row").is_visible()
        page.locator("#frame").fill("6")
        wait_image(page, "between", k=6, t=0.5, s=0.5)
        before = shown(page)
        # drag the point from the centre to near (0.75, 0.3) of the plane
        page.locator("#plane").scroll_into_view_if_needed()
        box = page.locator("#plane").bounding_box()
        w, h = page.evaluate("() => [document.querySelector('#plane').width, document.querySelector('#plane').height]")
        pad = 18

        def at(t, s):
            return (box["x"] + (pad + t * (w - 2 * pad)) * box["width"] / w,
                    box["y"] + (h - pad - s * (h - 2 * pad)) * box["height"] / h)

        page.mouse.move(*at(0.5, 0.5))
        page.mouse.down()
        page.mouse.move(*at(0.6, 0.4), steps=3)
        page.mouse.move(*at(0.75, 0.3), steps=3)
        page.mouse.up()
        page.wait_for_function("() => { const i = document.querySelector('#between img');"
                               " return i.dataset.state === 'ready' && i.dataset.size === '384'"
                               " && i.dataset.t !== '0.5' && i.dataset.s !== '0.5'; }")
        t, s = (float(page.evaluate(f"() => document.querySelector('#between img').dataset.{a}")) for a in "ts")
        assert abs(t - 0.75) < 0.02 and abs(s - 0.3) < 0.03, (t, s)
        after = shown(page)
        assert not np.array_equal(before, after)
        members = ps.members_at(t, s)
        want = rendered(MemberInbetween(ps.config(members), rt).frame(6).density, QUICK, rt, size=384)
        assert np.array_equal(after, want), f"{np.count_nonzero(after != want)} values differ"
        # the members around the point, with their weights, each shown as it is
        assert len(members) == 4
        for i, (d, wgt) in enumerate(members):
            wait_image(page, f"member{i}", k=6, t=t, s=s)
            assert page.locator(f"#member{i} .name").inner_text() == f"{Path(d).name} × {wgt:.3f}"
            assert np.array_equal(shown(page, f"member{i}"), rendered(RunFolder(d).density(6), QUICK, rt)), i
        page.wait_for_function("() => (document.querySelector('#between canvas').dataset.key || '')"
                               f".includes('\"s\":{s}')")
        shot = tmp_path / "plane.png"
        page.screenshot(path=str(shot), full_page=True)
        if os.environ.get(PLANE_SCREENSHOT_ENV):
            shutil.copyfile(shot, REPO / os.environ[PLANE_SCREENSHOT_ENV])
        # Save as run: those members and weights
        page.fill("#export-name", "plane_point")
        page.click("#export")
        page.wait_for_selector("#export-status[data-state=complete]", timeout=300_000)
        saved = load_interpolation_config(server.exports.root / "plane_point.yaml")
        assert [(m.run, m.weight) for m in saved.inputs.members] == [(str(Path(d).resolve()), wgt) for d, wgt in members]
        assert np.array_equal(RunFolder(server.exports.root / "plane_point").density(6), ps.frame(6, t, "tube", s)[0])
        # the s slider moves the point along the second key: on a grid line, two members
        page.locator("#s").fill("1")
        wait_image(page, "between", s=1)
        assert page.locator("#member2").is_hidden() and page.locator("#member1").is_visible()
        assert not errors, errors
    finally:
        context.close()
        server.stop()


def test_save_image_downloads_the_view(page, server):
    open_page(page, server)
    page.uncheck("#overlay-inputs")
    page.uncheck("#overlay-between")
    page.select_option("#size", "128")
    wait_image(page, "between", size=128)
    with page.expect_download() as info:
        page.click("#save-image")
    download = info.value
    assert download.suggested_filename.startswith("clfluid_studio_k0_t0.500_") and download.suggested_filename.endswith(".png")
    saved = np.asarray(Image.open(download.path()).convert("RGBA"))
    assert np.array_equal(saved, shown(page))


def test_save_as_run_shows_progress_and_writes_the_run(page, server):
    open_page(page, server)
    page.locator("#t").fill("0.6")
    wait_image(page, "between", t=0.6)
    page.fill("#export-name", "from_page")
    page.click("#export")
    page.wait_for_selector("#export-status[data-state=complete]", timeout=300_000)
    assert page.locator("#export-progress").get_attribute("max") == str(server.studio.n_frames)
    folder = server.exports.root / "from_page"
    assert page.locator("#export-status").inner_text().startswith(f"saved {folder}")
    assert len(list((folder / "frames").iterdir())) == server.studio.n_frames
    assert "value: 0.6" in (server.exports.root / "from_page.yaml").read_text()
    # a cross-fade is no interpolation config: refused, shown
    page.select_option("#method", "crossfade")
    page.click("#export")
    page.wait_for_selector("#error:not([hidden])")
    assert "method: expected tube or mls" in page.locator("#error").inner_text()


def test_the_page_as_a_user_sees_it(browser, rt, pair, tmp_path):  # noqa: F811
    """A screenshot of the page at work; with CLFLUID_STUDIO_SCREENSHOT=docs/images/studio.png
    the docs' picture, of a calm and a windy simulated plume (wind_quick.yaml, 40 steps)
    instead of the procedural pair."""
    target = os.environ.get(SCREENSHOT_ENV)
    inputs = pair
    if target:
        from clfluid.config.simulation import load_simulation_config
        from clfluid.sim.runner import run_simulation

        inputs = []
        for name, wind in (("calm", 0.0), ("windy", 0.6)):
            cfg = load_simulation_config(REPO / "experiments" / "simulations" / "wind_quick.yaml",
                                         ["time.steps=40", f"wind.strength={{kind: constant, value: {wind}}}"])
            run_simulation(cfg, tmp_path / name, rt, progress=False)
            inputs.append(tmp_path / name)
    server = StudioServer(Studio(pair_config(*inputs), rt), root=tmp_path / "exports").start()
    context = browser.new_context(viewport={"width": 1400, "height": 820})
    try:
        page = context.new_page()
        page.set_default_timeout(TIMEOUT_MS)
        open_page(page, server)
        k = min(30, server.studio.n_frames - 1)
        page.locator("#frame").fill(str(k))
        page.locator("#t").fill("0.6")
        for what in ("between", "first", "second"):
            wait_image(page, what, k=k, size=384)
        wait_image(page, "between", t=0.6)
        page.wait_for_function("() => (document.querySelector('#between canvas').dataset.key || '')"
                               ".includes('\"t\":0.6')")
        shot = tmp_path / "studio.png"
        page.screenshot(path=str(shot), full_page=True)
        assert Image.open(shot).size[0] == 1400
        if target:
            shutil.copyfile(shot, REPO / target)
    finally:
        context.close()
        server.stop()


def test_bench_studio_runs_and_prints_its_table():
    # in a process of its own: Playwright's sync API runs one driver per thread, and this
    # module's browser holds this thread's
    res = subprocess.run([sys.executable, "-m", "clfluid", "bench", "studio", "--resolution", "32,32,16", "--frames",
                          "4", "--size", "128", "--moves", "2", "--play-s", "0.5", "--chromium", CHROMIUM],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert all(s in res.stdout for s in ("t let go (full)", "t dragged (preview)", "playback:")), res.stdout
