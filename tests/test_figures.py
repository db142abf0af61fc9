"""The figure helpers: fractional frames, frame choice, and clear errors for missing inputs."""

import importlib
from pathlib import Path

import numpy as np
import pytest

from clfluid.io.frames import frame_name, write_frame
from paper_figures import FigureError, draw_figure
from paper_figures.common import density, figure_words, interpolation_frame, method_label

REPO = Path(__file__).resolve().parents[1]


def _run(tmp_path, frames):
    for i, d in enumerate(frames):
        write_frame(tmp_path / "frames" / frame_name(i), d, voxel_size=0.1, frame=i, time=0.1 * i)
    return tmp_path


def test_a_fractional_frame_is_the_blend_of_its_neighbours(tmp_path):
    rng = np.random.default_rng(3)
    frames = [rng.random((3, 4, 5), dtype=np.float32) for _ in range(3)]
    run = _run(tmp_path, frames)
    np.testing.assert_array_equal(density(run, 1), frames[1])
    np.testing.assert_allclose(density(run, 1.25), 0.75 * frames[1] + 0.25 * frames[2], rtol=1e-6)
    np.testing.assert_array_equal(density(run, 7), frames[2])          # clamped to the last frame


def test_the_shown_frame_follows_t_or_the_fraction():
    rec = {"t": list(np.linspace(0, 1, 11))}
    assert interpolation_frame(rec, {"t": 0.32}) == 3
    assert interpolation_frame(rec, {"frame": 0.5}) == 5
    assert interpolation_frame(rec, {"frame": 9}) == 9
    assert interpolation_frame(rec, {"frame": 40}) == 10


def test_every_figure_of_the_schema_has_its_module_and_every_module_a_name():
    """The figure names are the experiment schema's (one list); each is a module of
    paper_figures that draws it, and each drawing module is named there."""
    from clfluid.config.experiment import FIGURES as NAMES
    from paper_figures import FIGURES

    assert list(FIGURES) == list(NAMES)
    drawing = {p.stem for p in (REPO / "paper_figures").glob("*.py") if "\ndef draw(" in p.read_text()}
    assert drawing == set(NAMES)
    for name, module in FIGURES.items():
        assert callable(importlib.import_module(module).draw), name


def test_missing_inputs_are_named(tmp_path):
    with pytest.raises(FigureError, match="unknown figure 'sketch'"):
        draw_figure("sketch", {}, {}, tmp_path / "o")
    with pytest.raises(FigureError, match="no render.json; run its render stage first"):
        draw_figure("strip", {"rows": [tmp_path]}, {}, tmp_path / "o")
    with pytest.raises(FigureError, match="exactly one stage for input 'interpolation'"):
        draw_figure("overview", {"first": [tmp_path]}, {}, tmp_path / "o")
    with pytest.raises(FigureError, match="no run.json"):
        draw_figure("deformation", {"first": [tmp_path], "interpolation": [tmp_path]}, {}, tmp_path / "o")
    with pytest.raises(FigureError, match="one label per row"):
        draw_figure("strip", {"rows": [tmp_path]}, {"labels": ["a", "b"]}, tmp_path / "o")


def test_compare_scores_zero_for_the_reference_itself_and_more_for_the_others(tmp_path):
    import json

    rng = np.random.default_rng(5)
    ref = [rng.random((3, 6, 8), dtype=np.float32) for _ in range(4)]
    d1 = [np.roll(f, 2, axis=2) for f in ref]
    d2 = [np.roll(f, -2, axis=2) for f in ref]
    runs = {n: _run(tmp_path / n, frames) for n, frames in (("ref", ref), ("d1", d1), ("d2", d2), ("interp", ref))}
    (runs["interp"] / "run.json").write_text(json.dumps({
        "kind": "interpolation", "t": [0.5] * 4, "source_index": {"first": [0, 1, 2, 3], "second": [0, 1, 2, 3]}}))
    draw_figure("compare", {"first": [runs["d1"]], "second": [runs["d2"]], "interpolation": [runs["interp"]],
                            "reference": [runs["ref"]]}, {"every": 1}, tmp_path / "fig")
    rec = json.loads((tmp_path / "fig" / "compare.json").read_text())
    assert rec["frames"] == [0, 1, 2, 3]
    assert rec["median"]["interpolation"] == {"image": 0.0, "volume": 0.0}
    for other in ("cross-fade", "D1 alone", "D2 alone"):
        assert rec["median"][other]["volume"] > 0.1
    # the cross-fade of two shifted copies: its distance follows from the definition
    k = 2
    fade = 0.5 * d1[k].astype(np.float64) + 0.5 * d2[k]
    expected = np.abs(fade - ref[k]).sum() / ref[k].sum()
    assert rec["distance"]["cross-fade"]["volume"][k] == pytest.approx(expected, rel=1e-6)
    assert (tmp_path / "fig" / "compare.png").stat().st_size > 1000
    # the figure says what its scale means, and the metric agrees: an empty grid scores 1,
    # as much smoke as the reference but none where it is 2
    from clfluid.validation.metrics import image_rel_l1, volume_rel_l1

    elsewhere = np.zeros((3, 6, 8), np.float32)
    elsewhere[:, :3] = 1.0
    away = np.zeros_like(elsewhere)
    away[:, 3:] = elsewhere.sum() / elsewhere[:, 3:].size
    assert volume_rel_l1(np.zeros_like(ref[0]), ref[0]) == pytest.approx(1.0)
    assert image_rel_l1(np.zeros_like(ref[0]), ref[0]) == pytest.approx(1.0)
    assert volume_rel_l1(away, elsewhere) == pytest.approx(2.0)
    words = figure_words(tmp_path / "fig" / "compare.png")
    assert "1 as far off as an empty grid" in words and "0 is the reference itself" in words, words


def test_the_method_label_names_what_the_interpolation_ran():
    from clfluid.config.interpolation import InterpolationConfig, load_interpolation_config
    from clfluid.config.loader import to_dict

    default = {"config": to_dict(InterpolationConfig())}
    assert method_label(default).startswith("clfluid's default: tracked centre curves, the tube map")
    paper = {"config": to_dict(load_interpolation_config(REPO / "experiments" / "interpolations" / "wind_smoke_paper.yaml"))}
    assert method_label(paper) == "The paper's method: row-by-row centre lines, the rigid MLS map, D1 played at v2/v1 its speed"
    mixed = {"config": {**default["config"], "centre_lines": {**default["config"]["centre_lines"], "auto": {"method": "rows"}}}}
    assert method_label(mixed).startswith("Interpolation: row-by-row centre lines, the tube map")
