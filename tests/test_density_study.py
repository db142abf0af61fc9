"""The family-density study (clfluid/validation/density.py) on a small synthetic family."""

import json

import numpy as np
import pytest

from clfluid.validation.density import DENSITY_JSON, DENSITY_MD, DensityStudyError, held_out, linear_weight, study
from tests.test_members import TRACK, _short_plume


@pytest.fixture(scope="module")
def lean_family(tmp_path_factory):
    """Five short plumes leaning by 0, 0.15, ..., 0.6 cells per cell of height."""
    root = tmp_path_factory.mktemp("lean")
    values = [0.0, 0.15, 0.3, 0.45, 0.6]
    return values, [_short_plume(root, f"lean{i}", 8.0, v) for i, v in enumerate(values)]


def test_held_out_members_and_weights():
    assert held_out(5, [1, 2, 4]) == [(1, 1, 0, 2), (1, 2, 1, 3), (1, 3, 2, 4), (2, 2, 0, 4)]
    assert linear_weight([0.0, 0.1, 0.4], 0, 1, 2) == pytest.approx(0.25)
    with pytest.raises(DensityStudyError, match=">= 1"):
        held_out(5, [0])


def test_wider_spacing_interpolates_worse_and_both_beat_the_cross_fade(rt, tmp_path, lean_family):
    values, members = lean_family
    cfg = tmp_path / "interp.yaml"
    cfg.write_text("name: lean\n" + TRACK)
    rec = study(values, members, cfg, tmp_path / "study", rt, spacings=(1, 2), windows={"early": [0, 2], "all": [0, 4]})
    assert [(r["spacing"], r["member"]) for r in rec["rows"]] == [(1, 1), (1, 2), (1, 3), (2, 2)]
    by = rec["by_spacing"]
    assert by["1"]["all"]["interpolation"]["image_l1"] < by["2"]["all"]["interpolation"]["image_l1"]
    for r in rec["rows"]:
        assert r["frames"] == [0, 1, 2, 3, 4]
        med = r["median"]["all"]
        assert med["interpolation"]["image_l1"] < med["cross-fade"]["image_l1"]
        assert med["interpolation"]["mass_ratio"] == pytest.approx(1.0, abs=0.02)
        run = json.loads((tmp_path / "study" / r["folder"] / "run.json").read_text())
        assert [m["weight"] for m in run["inputs"]["members"]] == pytest.approx([1 - r["weight"], r["weight"]])
    saved = json.loads((tmp_path / "study" / DENSITY_JSON).read_text())
    assert saved["by_spacing"] == json.loads(json.dumps(by))
    table = (tmp_path / "study" / DENSITY_MD).read_text()
    assert "| 2 | 0.3 | 0, 0.6 |" in table and "Frames 0..2 (early)" in table
    # the figure reads the saved study only
    from paper_figures import draw_figure

    png, js = draw_figure("density", {"study": [tmp_path / "study"]}, {"parameter": "lean", "window": "all"},
                          tmp_path / "fig")
    assert png.stat().st_size > 10_000
    shown = json.loads(js.read_text())["by_spacing"]
    assert shown["2"]["interpolation"]["image_l1"] == by["2"]["all"]["interpolation"]["image_l1"]


def test_a_family_too_small_or_unordered_is_refused(rt, tmp_path, lean_family):
    values, members = lean_family
    cfg = tmp_path / "interp.yaml"
    cfg.write_text("name: lean\n" + TRACK)
    with pytest.raises(DensityStudyError, match="at least 3"):
        study(values[:2], members[:2], cfg, tmp_path / "s", rt)
    with pytest.raises(DensityStudyError, match="must increase"):
        study(values[::-1], members, cfg, tmp_path / "s", rt)


def test_a_family_stored_as_zarr_is_studied_like_its_exr_twin(rt, tmp_path, lean_family):
    """Members written with output.format: zarr: the study reads their frames through
    RunFolder (it globbed frames/*.exr and found none) and scores them exactly as the
    same family stored as OpenEXR."""
    from clfluid.io.run_folder import RunFolder

    values, members = lean_family
    zarr = []
    for m in members:
        src, dst = RunFolder.with_frames(m), RunFolder(tmp_path / "zarr" / m.name, format="zarr")
        for i in src.indices():
            dst.write_frame(i, src.density(i), voxel_size=0.04, time=0.1 * i)
        dst.write_record({"kind": "simulation"})
        zarr.append(dst.path)
    assert RunFolder.with_frames(zarr[0]).format.name == "zarr" and not list(zarr[0].rglob("*.exr"))
    cfg = tmp_path / "interp.yaml"
    cfg.write_text("name: lean\n" + TRACK)
    got = study(values, zarr, cfg, tmp_path / "study_zarr", rt, spacings=(2,), windows={"all": [0, 4]})
    want = study(values, members, cfg, tmp_path / "study_exr", rt, spacings=(2,), windows={"all": [0, 4]})
    assert got["rows"][0]["frames"] == [0, 1, 2, 3, 4]
    assert got["by_spacing"] == want["by_spacing"]
