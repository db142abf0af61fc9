"""clfluid.deform.inbetween.Inbetween: one in-between frame at a time, the batch run's
frame bit for bit, and moving t at a fixed frame reads and tracks nothing again."""

import dataclasses

import numpy as np
import pytest

from clfluid.config.interpolation import InputsConfig, MemberConfig
from clfluid.config.loader import ConfigError
from clfluid.deform.inbetween import FIELDS_KEPT, Inbetween
from clfluid.deform.runner import run_interpolation
from clfluid.io.run_folder import RunFolder
from tests.test_interpolate_pipeline import _config, _plume_frames


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("inbetween_inputs")
    return _plume_frames(root, "a", 5.0, 0.0, count=8), _plume_frames(root, "b", 4.0, 0.3, count=8)


# the default (tracked curves, the tube map, the same simulated time) and the paper's
# setting (row-wise lines, rigid MLS, the first input played at twice its speed:
# fractional frames, blended)
CASES = {"tube": dict(method="tube", speed="{mode: none}"),
         "mls": dict(method="mls", speed="{mode: paper, v1: 2.0, v2: 1.0}")}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_frame_is_the_batch_runs_frame_bit_for_bit(rt, tmp_path, inputs, case):
    cfg = _config(tmp_path, *inputs, t="{kind: constant, value: 0.35}", **CASES[case])
    run_interpolation(cfg, tmp_path / "batch", rt, progress=False)
    batch = RunFolder(tmp_path / "batch")
    inb = Inbetween(cfg, rt)
    assert len(inb) == len(batch) >= 3
    for k in (len(inb) - 1, 0, 2):                   # in any order
        got = inb.frame(k, 0.35)
        want = batch.density(k)
        assert got.density.dtype == np.float32 and got.density.shape == want.shape
        assert np.array_equal(got.density, want), f"frame {k}: differs by {np.abs(got.density - want).max()}"
        assert got.t == 0.35 and len(got.curves) == 3 and all(c.ndim == 2 and c.shape[1] == 2 for c in got.curves)


def test_moving_t_reads_and_tracks_nothing_again(rt, tmp_path, inputs, monkeypatch):
    cfg = _config(tmp_path, *inputs, **CASES["tube"])
    inb = Inbetween(cfg, rt)
    calls = []
    for src in inb.sources:
        inner = src.inner.curve
        monkeypatch.setattr(src.inner, "curve", lambda i, d, inner=inner: calls.append(i) or inner(i, d))
    a = inb.frame(3, 0.2)
    reads, tracked = inb.reads, len(calls)
    assert reads == 2 and tracked == 2                # one frame of each input, one curve each
    b = inb.frame(3, 0.8)
    c = inb.frame(3, 0.2)
    assert inb.reads == reads and len(calls) == tracked
    assert np.array_equal(a.density, c.density)      # the same t again: the same frame
    assert not np.allclose(a.density, b.density)     # another t: another frame
    # at t = 0 and t = 1 the in-between curve runs from the source to the end of the
    # first / the second input's curve (stations at the same fractions of each length)
    for t, which in ((0.0, 0), (1.0, 1)):
        r, own = inb.frame(3, t).curves[2], a.curves[which]
        assert np.allclose(r[[0, -1]], own[[0, -1]], atol=1e-6), (t, r[[0, -1]], own[[0, -1]])
    # a scrub over more frames than are kept reads the evicted ones again, nothing else
    for k in range(FIELDS_KEPT + 1):
        inb.frame(k, 0.5)
    before = inb.reads
    inb.frame(FIELDS_KEPT, 0.5)
    assert inb.reads == before
    inb.frame(0, 0.5)
    assert inb.reads == before + 2


def test_bad_requests_are_named(rt, tmp_path, inputs):
    inb = Inbetween(_config(tmp_path, *inputs, **CASES["tube"]), rt)
    with pytest.raises(ValueError, match=r"k: expected an output frame 0 \.\. 7, got 8"):
        inb.frame(8, 0.5)
    with pytest.raises(ValueError, match="t: expected 0 <= t <= 1, got 1.5"):
        inb.frame(0, 1.5)
    two = _config(tmp_path, *inputs, **CASES["tube"])
    fam = dataclasses.replace(two, inputs=InputsConfig(members=(MemberConfig(str(inputs[0]), 0.5),
                                                                 MemberConfig(str(inputs[1]), 0.5))))
    with pytest.raises(ConfigError, match="inputs.members"):
        Inbetween(fam, rt)
    with pytest.raises(ConfigError, match="speed.mode.*interpolated"):
        Inbetween(_config(tmp_path, *inputs, method="tube", speed="{mode: interpolated, v1: 2.0, v2: 1.0}"), rt)
    guided = dataclasses.replace(two, inputs=dataclasses.replace(two.inputs, guide=str(inputs[0])))
    with pytest.raises(ConfigError, match="inputs.guide.*clfluid interpolate"):
        Inbetween(guided, rt)
