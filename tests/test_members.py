"""In-betweens of more than two inputs (``inputs.members``, clfluid/deform/members.py)."""

import numpy as np
import pytest

from clfluid.config.interpolation import load_interpolation_config
from clfluid.config.loader import ConfigError
from clfluid.deform import curves
from clfluid.deform.members import correspond_all, member_geometry, pairs
from clfluid.deform.runner import run_interpolation
from clfluid.io.frames import frame_name, list_frames, read_frame, write_frame
from clfluid.io.run_folder import write_json

SHAPE = (4, 24, 24)  # (nz, ny, nx)

TRACK = "centre_lines: {first: auto, second: auto, auto: {method: track}}\n"


def _short_plume(root, name, x0, slope, count=5):
    """A run folder of ``count`` frames: a Gaussian column around ``x = x0 + slope y``
    that grows from y = 2 to about y = 10 + k and fades out well inside the grid."""
    nz, ny, nx = SHAPE
    y = np.arange(ny)[:, None] + 0.5
    x = np.arange(nx)[None, :] + 0.5
    folder = root / name
    for k in range(count):
        top = 10.0 + k
        img = np.exp(-0.5 * ((x - x0 - slope * (y - 2.0)) / 1.5) ** 2) / (1 + np.exp((y - top) / 0.8))
        img *= 1.0 / (1 + np.exp((2.0 - y) / 0.5))
        d = np.broadcast_to(img, SHAPE) * np.linspace(0.6, 1.0, nz)[:, None, None]
        write_frame(folder / "frames" / frame_name(k), d.astype(np.float32), voxel_size=0.04, frame=k, time=0.1 * k)
    write_json(folder / "run.json", {"kind": "simulation"})
    return folder


@pytest.fixture(scope="module")
def family(tmp_path_factory):
    """Four short plumes: two leans x two offsets, like a 2 x 2 cell of a parameter plane."""
    root = tmp_path_factory.mktemp("members")
    return [_short_plume(root, f"m{i}", x0, slope)
            for i, (x0, slope) in enumerate([(9.0, 0.0), (8.0, 0.5), (12.0, 0.0), (11.0, 0.35)])]


def _write(tmp_path, name, text):
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


def _members(tmp_path, runs, weights, name="members", extra=""):
    rows = "".join(f"    - {{run: {r}, weight: {w!r}}}\n" for r, w in zip(runs, weights))
    return load_interpolation_config(_write(tmp_path, name, f"name: {name}\ninputs:\n  members:\n{rows}{TRACK}{extra}"))


def _frames(folder):
    return np.stack([read_frame(p).density for p in list_frames(folder)])


def test_two_members_are_the_two_input_in_between(rt, tmp_path, family):
    a, b = family[:2]
    t = 0.3
    pair = load_interpolation_config(_write(tmp_path, "pair", f"name: pair\ninputs: {{first: {a}, second: {b}}}\n"
                                                              f"{TRACK}t: {{kind: constant, value: {t}}}\n"))
    run_interpolation(pair, tmp_path / "pair", rt, progress=False)
    rec = run_interpolation(_members(tmp_path, [a, b], [1 - t, t]), tmp_path / "two", rt, progress=False)
    np.testing.assert_array_equal(_frames(tmp_path / "two"), _frames(tmp_path / "pair"))
    assert rec["inputs"]["members"][1]["weight"] == t
    assert len(rec["centre_lines"]["curves_members"][0]) == 2


def test_pairing_does_not_change_the_blend(rt, tmp_path, family):
    """A, B, A, B with half the weights each is the in-between of A and B: the pairs'
    results sum to the same weighted fields."""
    a, b = family[:2]
    run_interpolation(_members(tmp_path, [a, b], [0.6, 0.4], "ab"), tmp_path / "ab", rt, progress=False)
    run_interpolation(_members(tmp_path, [a, b, a, b], [0.3, 0.2, 0.3, 0.2], "abab"), tmp_path / "abab", rt,
                      progress=False)
    got, want = _frames(tmp_path / "abab"), _frames(tmp_path / "ab")
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5 * want.max())


def test_a_member_of_weight_one_comes_back_unchanged(rt, tmp_path, family):
    """Identity: every curve blended with weight 1 on one member is that member's curve,
    so its map is the identity and its frames come back as they were."""
    rec = run_interpolation(_members(tmp_path, family, [0.0, 0.0, 1.0, 0.0], "one"), tmp_path / "one", rt,
                            progress=False)
    want = _frames(family[2])
    np.testing.assert_allclose(_frames(tmp_path / "one"), want, rtol=0, atol=2e-3 * want.max())
    assert rec["diagnostics"]["max_fold_fraction"] == 0.0


def test_bilinear_in_between_keeps_the_blend_of_masses_and_lies_between_the_members(rt, tmp_path, family):
    w = np.array([0.4 * 0.7, 0.6 * 0.7, 0.4 * 0.3, 0.6 * 0.3])      # bilinear weights at (0.6, 0.3)
    rec = run_interpolation(_members(tmp_path, family, w.tolist(), "bilinear"), tmp_path / "bi", rt, progress=False)
    out = _frames(tmp_path / "bi")
    masses = np.array([_frames(f).sum(axis=(1, 2, 3)) for f in family])
    np.testing.assert_allclose(out.sum(axis=(1, 2, 3)), w @ masses, rtol=0.01)
    assert rec["diagnostics"]["max_fold_fraction"] == 0.0
    # the in-between curve is the weighted blend of the members' curves at common stations
    cs = [curves.Curve.from_record(c) for c in rec["centre_lines"]["curves_members"][3]]
    pts, _ = correspond_all(cs)
    np.testing.assert_allclose(rec["centre_lines"]["intermediate"][3], np.tensordot(w, pts, axes=1), atol=1e-3)
    # and it differs from a plain weighted cross-fade (the plumes are moved, not faded)
    fade = sum(wi * _frames(f) for wi, f in zip(w, family))
    assert np.abs(out - fade).sum() > 0.05 * fade.sum()


def test_correspond_all_of_two_curves_is_correspond(rng):
    pts1 = np.cumsum(rng.uniform(0.5, 1.5, (12, 2)), axis=0)
    pts2 = np.cumsum(rng.uniform(0.5, 1.5, (20, 2)), axis=0)
    c1 = curves.measured(np.ones((40, 40)), pts1, half_width=3.0)
    c2 = curves.measured(np.ones((40, 40)), pts2, half_width=3.0)
    for rule in ("fraction", "arc"):
        p, q, w1, w2 = curves.correspond(c1, c2, rule=rule)
        pts, wid = correspond_all([c1, c2], rule=rule)
        np.testing.assert_allclose(pts[0], p)
        np.testing.assert_allclose(pts[1], q)
        np.testing.assert_allclose(wid, [w1, w2])


def test_pairs_and_weights():
    assert pairs([0.25, 0.25, 0.5]) == [(0, 1, 0.5, 0.5), (2, 2, 0.5, 0.0)]
    assert pairs([0.0, 0.0, 0.3, 0.7]) == [(2, 3, 1.0, 0.7)]
    c = curves.measured(np.ones((20, 20)), np.array([[5.0, 1.0], [5.0, 10.0]]), half_width=3.0)
    with pytest.raises(ValueError, match="summing to 1"):
        member_geometry([c, c], [0.5, 0.6])


@pytest.mark.parametrize("rows, extra, key, message", [
    ("    - {run: A, weight: 0.5}\n    - {run: B, weight: 0.6}\n", "", "inputs.members", "sum to 1"),
    ("    - {run: A, weight: 1.0}\n", "", "inputs.members", "at least 2"),
    ("    - {run: A}\n    - {run: B, weight: 1.0}\n", "", "weight", "missing"),
    ("    - {run: A, weight: 0.5}\n    - {run: B, weight: 0.5}\n", "deformation: {method: mls}\n",
     "deformation.method", "tube"),
    ("    - {run: A, weight: 0.5}\n    - {run: B, weight: 0.5}\n", "speed: {mode: paper}\n", "speed.mode", "none"),
])
def test_bad_members_are_refused_naming_the_key(tmp_path, rows, extra, key, message):
    path = _write(tmp_path, "bad", f"name: bad\ninputs:\n  members:\n{rows}{TRACK}{extra}")
    with pytest.raises(ConfigError, match=message) as err:
        load_interpolation_config(path)
    assert key in str(err.value) and str(path) in str(err.value)


def test_members_and_first_together_are_refused(tmp_path):
    path = _write(tmp_path, "both", "inputs:\n  first: A\n  members: [{run: A, weight: 0.5}, {run: B, weight: 0.5}]\n")
    with pytest.raises(ConfigError, match="not both"):
        load_interpolation_config(path)


def test_row_order_warps_give_the_same_member_blend(rt, tmp_path, family, monkeypatch):
    """Four members, three pairs, with the row-order warps forced on: the same bits."""
    from clfluid.deform import warp

    cfg = _members(tmp_path, family, [0.1, 0.2, 0.3, 0.4])
    run_interpolation(cfg, tmp_path / "columns", rt, progress=False)
    monkeypatch.setattr(warp, "ROW_ORDER_MIN_CELLS", 0)
    run_interpolation(cfg, tmp_path / "rows", rt, progress=False)
    np.testing.assert_array_equal(_frames(tmp_path / "rows"), _frames(tmp_path / "columns"))


def test_members_saved_at_different_intervals_are_paired_by_simulated_time(rt, tmp_path):
    import json

    runs = [_short_plume(tmp_path, "fine", 9.0, 0.0, count=6), _short_plume(tmp_path, "coarse", 11.0, 0.3, count=4)]
    for folder, every in zip(runs, (1, 2)):
        write_json(folder / "run.json", {"kind": "simulation", "config": {"time": {"dt": 0.1, "save_every": every}}})
    rec = run_interpolation(_members(tmp_path, runs, [0.5, 0.5]), tmp_path / "out", rt, progress=False)
    assert rec["speed"]["aligned_by"] == "simulated time" and rec["speed"]["frame_interval_s"] == 0.2
    assert rec["source_index"]["members"] == [[1.0, 3.0, 5.0], [0.0, 1.0, 2.0]]
    assert len(list_frames(tmp_path / "out")) == 3
    # each in-between frame carries the simulated time of the member frames it was made
    # from (the fine member's frames 1, 3, 5 and the coarse one's 0, 1, 2: steps 2, 4, 6)
    times = [read_frame(p).time for p in list_frames(tmp_path / "out")]
    np.testing.assert_array_equal(times, np.float32([2 * 0.1, 4 * 0.1, 6 * 0.1]))   # a float32 in OpenEXR
    assert rec["frames"]["time_s"] == [2 * 0.1, 4 * 0.1, 6 * 0.1]
    assert rec["frames"]["time_from"] == "the inputs' simulated time"


def test_a_member_inbetween_is_the_batch_run_frame_by_frame_whatever_weights_it_moves_to(rt, tmp_path, family):
    """MemberInbetween (the studio's, one frame at a time) gives clfluid interpolate's
    frames bit for bit, for the config's weights and for weights it is moved to later;
    moving the weights reads no input frame again."""
    from clfluid.deform.inbetween import MemberInbetween

    w1 = [0.4 * 0.7, 0.6 * 0.7, 0.4 * 0.3, 0.6 * 0.3]
    w2 = [0.1, 0.2, 0.3, 0.4]
    inb = MemberInbetween(_members(tmp_path, family, w1, "m1"), rt)
    assert len(inb) == 5
    got1 = [inb.frame(k) for k in range(len(inb))]
    reads = inb.reads
    got2 = [inb.frame(k, w2) for k in range(len(inb))]
    assert inb.reads == reads
    for w, got, name in ((w1, got1, "b1"), (w2, got2, "b2")):
        rec = run_interpolation(_members(tmp_path, family, w, name), tmp_path / name, rt, progress=False)
        want = _frames(tmp_path / name)
        for k, f in enumerate(got):
            assert np.array_equal(f.density, want[k]), (name, k)
            assert f.weights == tuple(w) and f.t is None and len(f.curves) == 5
            np.testing.assert_allclose(f.curves[-1], rec["centre_lines"]["intermediate"][k], atol=1e-4)
    assert not np.array_equal(got1[3].density, got2[3].density)
    with pytest.raises(ValueError, match=r"weights: expected 4 numbers in \[0, 1\] summing to 1"):
        inb.frame(0, [0.5, 0.5, 0.5, 0.0])
    with pytest.raises(ConfigError, match="a MemberInbetween takes a family point"):
        MemberInbetween(load_interpolation_config(_write(tmp_path, "pair", f"name: pair\ninputs: {{first: {family[0]}, "
                                                                           f"second: {family[1]}}}\n")), rt)
