"""kernels/warp.cl (slice-wise warp, blend) against clfluid.reference.warp and skimage."""

import numpy as np
import pyopencl.array as cla
import pytest
from skimage.transform import AffineTransform
from skimage.transform import warp as sk_warp

from clfluid.deform.warp import SliceWarp, cell_centres
from clfluid.reference import warp as ref
from clfluid.testing import assert_close, random_field
from tests.conftest import AWKWARD


def _random_map(rng, nx, ny, reach=3.0):
    """Source positions uniform over the grid extended by ``reach`` cells on each side."""
    x = rng.uniform(-reach, nx + reach, size=(ny, nx))
    y = rng.uniform(-reach, ny + reach, size=(ny, nx))
    return np.stack([x, y], axis=-1).astype(np.float32)


def _dev(rt, a):
    return cla.to_device(rt.queue, np.ascontiguousarray(a))


@pytest.fixture(scope="module")
def sw(rt):
    return SliceWarp(rt)


@pytest.mark.parametrize("slices_per_item", [None, 1, 4])
@pytest.mark.parametrize("res", AWKWARD)
def test_warp_matches_reference_with_maps_reaching_outside(rt, rng, res, slices_per_item):
    nx, ny, nz = res
    field = random_field(rng, (nz, ny, nx), 0.0, 1.0)
    xy = _random_map(rng, nx, ny)
    # and points exactly on the outermost centres and half a cell beyond them
    xy[0, :4] = [[0.5, 0.5], [nx - 0.5, ny - 0.5], [0.0, 3.0], [nx, 2.5]]
    got = SliceWarp(rt, slices_per_item=slices_per_item).warp(_dev(rt, field), _dev(rt, xy)).get()
    assert_close(got, ref.warp(field, xy), atol=2e-6, name="warp")
    assert np.any(got != 0), "the map must hit the grid somewhere"


def test_warp_agrees_with_skimage_affine_warp(rt, rng, sw):
    """skimage's own Cython bilinear warp (a matrix transform, not map_coordinates)."""
    nx, ny = 33, 17
    image = random_field(rng, (ny, nx), 0.0, 1.0)
    # rotation + shear-free scale + translation, in skimage's (col, row) index space
    tform = AffineTransform(rotation=0.3, scale=(1.1, 0.9), translation=(2.5, -3.25))
    col, row = np.meshgrid(np.arange(nx, dtype=np.float64), np.arange(ny, dtype=np.float64))
    src = tform(np.stack([col.ravel(), row.ravel()], axis=1)).reshape(ny, nx, 2)
    xy = (src + 0.5).astype(np.float32)  # index -> position in cell units
    expected = sk_warp(image.astype(np.float64), tform, order=1, mode="constant", cval=0.0,
                       preserve_range=True, clip=False)
    got = sw.warp(_dev(rt, image[None]), _dev(rt, xy)).get()[0]
    assert np.count_nonzero(expected == 0) > 10, "the transform should reach outside"
    assert_close(got, expected, atol=2e-5, name="warp vs skimage")


@pytest.mark.parametrize("res", AWKWARD)
def test_identity_map_is_exact_and_a_shift_changes_the_field(rt, rng, sw, res):
    nx, ny, nz = res
    field = random_field(rng, (nz, ny, nx))
    f = _dev(rt, field)
    ident = cell_centres(nx, ny)
    np.testing.assert_array_equal(sw.warp(f, _dev(rt, ident)).get(), field)
    moved = sw.warp(f, _dev(rt, ident + np.float32(0.3))).get()
    assert np.abs(moved - field).max() > 0.1


@pytest.mark.parametrize("shift", [(2, 0), (0, -3), (-1, 4)])
def test_integer_translation_shifts_exactly_and_reads_zero_outside(rt, rng, sw, shift):
    nx, ny, nz = 13, 11, 7
    dx, dy = shift
    field = random_field(rng, (nz, ny, nx), 0.5, 1.0)
    xy = cell_centres(nx, ny) + np.array([dx, dy], np.float32)
    got = sw.warp(_dev(rt, field), _dev(rt, xy)).get()
    # out[k, j, i] = field[k, j + dy, i + dx] where that is inside, else 0
    expected = np.zeros_like(field)
    dst = (slice(None), slice(max(0, -dy), ny - max(0, dy)), slice(max(0, -dx), nx - max(0, dx)))
    src = (slice(None), slice(max(0, dy), ny + min(0, dy)), slice(max(0, dx), nx + min(0, dx)))
    expected[dst] = field[src]
    np.testing.assert_array_equal(got, expected)


def test_outside_reads_zero_half_cell_fades_and_nan_reads_zero(rt, sw):
    nx, ny, nz = 13, 11, 3
    field = np.ones((nz, ny, nx), np.float32)
    xy = cell_centres(nx, ny)
    xy[0, 0] = [-0.5, 5.5]           # one cell left of the first centre: 0
    xy[0, 1] = [0.0, 5.5]            # half a cell left: half weight on the first centre
    xy[0, 2] = [nx + 10.0, 5.5]      # far right
    xy[0, 3] = [5.5, -1e6]           # far below
    xy[0, 4] = [np.nan, 5.5]         # not a position
    xy[0, 5] = [nx, ny]              # the top-right corner: a quarter of one centre
    got = sw.warp(_dev(rt, field), _dev(rt, xy)).get()
    np.testing.assert_array_equal(got[:, 0, :6], np.tile([0, 0.5, 0, 0, 0, 0.25], (nz, 1)))


def test_field_constant_per_slice_keeps_its_value_inside_the_grid(rt, rng, sw):
    nx, ny, nz = 33, 17, 9
    values = rng.uniform(0.1, 2.0, size=nz).astype(np.float32)
    field = np.broadcast_to(values[:, None, None], (nz, ny, nx)).copy()
    xy = _random_map(rng, nx, ny, reach=2.0)
    got = sw.warp(_dev(rt, field), _dev(rt, xy)).get()
    inside = ((xy[..., 0] >= 0.5) & (xy[..., 0] <= nx - 0.5)
              & (xy[..., 1] >= 0.5) & (xy[..., 1] <= ny - 0.5))
    assert inside.sum() > 100 and (~inside).sum() > 100
    np.testing.assert_array_equal(got[:, inside], np.broadcast_to(values[:, None], (nz, inside.sum())))
    assert np.all(got[:, ~inside] < values[:, None] + 1e-6)  # fading outside, never above


@pytest.mark.parametrize("res", AWKWARD)
def test_warp_blend_equals_blend_of_warps_and_reproduces_the_ends(rt, rng, sw, res):
    nx, ny, nz = res
    f1, f2 = (random_field(rng, (nz, ny, nx), 0.0, 1.0) for _ in range(2))
    m1, m2 = (_random_map(rng, nx, ny, reach=2.0) for _ in range(2))
    d1, d2, dm1, dm2 = (_dev(rt, a) for a in (f1, f2, m1, m2))
    w1, w2 = sw.warp(d1, dm1), sw.warp(d2, dm2)
    for t in (0.0, 0.3, 0.5, 1.0):
        fused = sw.warp_blend(d1, dm1, d2, dm2, t).get()
        np.testing.assert_array_equal(fused, sw.blend(w1, w2, t).get())
        assert_close(fused, ref.warp_blend(f1, m1, f2, m2, t), atol=2e-6, name=f"warp_blend t={t}")
    np.testing.assert_array_equal(sw.warp_blend(d1, dm1, d2, dm2, 0).get(), w1.get())
    np.testing.assert_array_equal(sw.warp_blend(d1, dm1, d2, dm2, 1).get(), w2.get())


def test_blend_matches_reference_and_is_exact_at_the_ends(rt, rng, sw):
    a, b = random_field(rng, (7, 11, 13)), random_field(rng, (7, 11, 13))
    da, db = _dev(rt, a), _dev(rt, b)
    assert_close(sw.blend(da, db, 0.25).get(), ref.blend(a, b, 0.25), name="blend")
    np.testing.assert_array_equal(sw.blend(da, db, 0.0).get(), a)
    np.testing.assert_array_equal(sw.blend(da, db, 1.0).get(), b)
    out = cla.empty_like(da)
    assert sw.blend(da, db, 0.5, out=out) is out


def test_out_argument_is_used_and_returned(rt, rng, sw):
    nx, ny, nz = 13, 11, 7
    f = _dev(rt, random_field(rng, (nz, ny, nx)))
    m = _dev(rt, cell_centres(nx, ny))
    out = cla.empty_like(f)
    assert sw.warp(f, m, out=out) is out
    assert sw.warp_blend(f, m, f, m, 0.5, out=out) is out
    np.testing.assert_array_equal(out.get(), f.get())


def test_argument_validation_names_the_parameter(rt, sw):
    q = rt.queue
    nx, ny, nz = 13, 11, 7
    f = cla.zeros(q, (nz, ny, nx), np.float32)
    m = cla.zeros(q, (ny, nx, 2), np.float32)
    with pytest.raises(TypeError, match="field: expected a pyopencl.array.Array, got ndarray"):
        sw.warp(np.zeros((nz, ny, nx), np.float32), m)
    with pytest.raises(ValueError, match=r"field: expected a 3D array .* got shape \(11, 13\)"):
        sw.warp(cla.zeros(q, (ny, nx), np.float32), m)
    with pytest.raises(TypeError, match="field: expected dtype float32, got float64"):
        sw.warp(cla.zeros(q, (nz, ny, nx), np.float64), m)
    with pytest.raises(ValueError, match=r"source_xy: expected shape \(11, 13, 2\), got \(13, 11, 2\)"):
        sw.warp(f, cla.zeros(q, (nx, ny, 2), np.float32))
    with pytest.raises(ValueError, match="out: must not be the same array as input field"):
        sw.warp(f, m, out=f)
    with pytest.raises(ValueError, match=r"out: expected shape \(7, 11, 13\)"):
        sw.warp(f, m, out=cla.zeros(q, (nz, ny, nx + 1), np.float32))
    with pytest.raises(ValueError, match=r"field2: expected shape \(7, 11, 13\), got \(6, 11, 13\)"):
        sw.warp_blend(f, m, cla.zeros(q, (nz - 1, ny, nx), np.float32), m, 0.5)
    with pytest.raises(ValueError, match=r"map2: expected shape \(11, 13, 2\)"):
        sw.warp_blend(f, m, f, cla.zeros(q, (ny, nx), np.float32), 0.5)
    with pytest.raises(ValueError, match=r"t: expected 0 <= t <= 1, got 1.5"):
        sw.warp_blend(f, m, f, m, 1.5)
    with pytest.raises(TypeError, match="t: expected a real number"):
        sw.blend(f, f, "half")
    with pytest.raises(ValueError, match="t: expected a finite number"):
        sw.blend(f, f, float("nan"))
    with pytest.raises(ValueError, match=r"b: expected shape \(7, 11, 13\)"):
        sw.blend(f, m, 0.5)
    with pytest.raises(ValueError, match="slices_per_item: expected None or an integer >= 1, got 0"):
        SliceWarp(rt, slices_per_item=0)


@pytest.mark.parametrize("gsize", [(100, 100, 1), (13, 100), (200, 200, 1), (7, 3), (104, 100, 1), (50, 50, 1),
                                   (100, 1, 1), (64,)])
def test_split_groups_divides_the_launch_into_enough_groups(gsize):
    from clfluid.cl.launch import work_group
    from clfluid.deform.warp import MIN_GROUPS, split_groups

    local = split_groups(gsize)
    assert len(local) == len(gsize)
    assert all(g % l == 0 for g, l in zip(gsize, local))
    groups = int(np.prod([g // l for g, l in zip(gsize, local)]))
    base = work_group(gsize)
    if len(gsize) == 1:
        assert local == base
        return
    assert local[0] == base[0] and local[1] <= base[1]
    # enough groups, or rows cannot be split further
    assert groups >= min(MIN_GROUPS, int(np.prod([g // l for g, l in zip(gsize, base)])) * base[1]) or local[1] == 1


def test_denormal_densities_read_as_zero_and_normal_ones_exactly(rt, rng, sw):
    # the warp is built with FLUSH_DENORMALS (clfluid.cl.loader): a smoke field's
    # sub-1.2e-38 fringe reads as 0, every normal value passes an identity map untouched
    field = random_field(rng, (4, 6, 8))
    tiny = rng.random(field.shape) < 0.3
    field[tiny] = np.float32(3e-39)
    assert np.all(np.abs(field[tiny]) < np.finfo(np.float32).tiny)
    out = sw.warp(_dev(rt, field), _dev(rt, cell_centres(8, 6))).get()
    np.testing.assert_array_equal(out[~tiny], field[~tiny])
    assert np.all(out[tiny] == 0.0)


# -- row order with empty rows skipped (warp_blend_rows, warp_blend_weighted_rows) ------

def _plume_like(rng, shape, occupied=0.2):
    """Smoke in a fifth of the rows (z, y), the rest exactly zero, as a simulated plume
    leaves most rows of most slices empty."""
    nz, ny, nx = shape
    f = np.zeros(shape, np.float32)
    rows = rng.random((nz, ny)) < occupied
    f[rows] = rng.uniform(0.05, 1.0, (int(rows.sum()), nx)).astype(np.float32)
    return f


def _bent_map(rng, nx, ny):
    """A map whose rows reach over many source rows, with cells outside and NaN."""
    m = _random_map(rng, nx, ny, reach=2.0)
    yy, xx = np.mgrid[0:ny, 0:nx].astype(np.float32) + 0.5
    m[ny // 2:] = np.stack([xx + 1.5, yy + 0.3 * (xx - nx / 2)], axis=-1)[ny // 2:]
    m[0, 1] = np.nan
    m[1] = np.nan                                   # a row that reads nothing
    return m


@pytest.mark.parametrize("res", AWKWARD)
def test_row_order_blends_equal_the_column_order_bit_for_bit(rt, rng, sw, res):
    from clfluid.deform.centroids import FrameKernels

    nx, ny, nz = res
    rows_sw = SliceWarp(rt, row_order_min_cells=0)
    fk = FrameKernels(rt)
    f1, f2 = _plume_like(rng, (nz, ny, nx)), _plume_like(rng, (nz, ny, nx), 0.1)
    m1, m2 = _bent_map(rng, nx, ny), _random_map(rng, nx, ny, reach=2.0)
    w1, w2 = (rng.uniform(0, 2, (ny, nx)).astype(np.float32) for _ in range(2))
    d1, d2, dm1, dm2, dw1, dw2 = (_dev(rt, a) for a in (f1, f2, m1, m2, w1, w2))
    occ = (fk.row_occupancy(d1), fk.row_occupancy(d2))
    for t in (0.0, 0.4, 1.0):
        cols = sw.warp_blend(d1, dm1, d2, dm2, t).get()
        rows = rows_sw.warp_blend(d1, dm1, d2, dm2, t, occupied=occ).get()
        np.testing.assert_array_equal(rows, cols)
        assert_close(rows, ref.warp_blend(f1, m1, f2, m2, t), atol=2e-6, name=f"rows t={t}")
    cols = sw.warp_blend_weighted(d1, dm1, dw1, d2, dm2, dw2).get()
    rows = rows_sw.warp_blend_weighted(d1, dm1, dw1, d2, dm2, dw2, occupied=occ).get()
    np.testing.assert_array_equal(rows, cols)
    assert np.any(rows != 0) and np.mean(rows == 0) > 0.3      # smoke, and empty rows written as zeros


def test_row_order_skips_the_rows_its_flags_call_empty(rt, rng):
    """The skip is real: flags that call slice 2 empty give zeros there (where the
    field has smoke), and leave every other slice as computed."""
    from clfluid.deform.centroids import FrameKernels

    nz, ny, nx = 5, 9, 12
    f = rng.uniform(0.1, 1.0, (nz, ny, nx)).astype(np.float32)
    m = np.stack(np.meshgrid(np.arange(nx) + 0.5, np.arange(ny) + 0.5), axis=-1).astype(np.float32)
    d, dm = _dev(rt, f), _dev(rt, m)
    occ = FrameKernels(rt).row_occupancy(d).get()
    assert occ.all()
    occ[2] = 0
    rows_sw = SliceWarp(rt, row_order_min_cells=0)
    got = rows_sw.warp_blend(d, dm, d, dm, 0.5, occupied=(_dev(rt, occ), _dev(rt, occ))).get()
    assert np.all(got[2] == 0)
    np.testing.assert_array_equal(np.delete(got, 2, axis=0), np.delete(f, 2, axis=0))   # identity map
    # below the size threshold the same flags are not used: column order, slice 2 kept
    got = SliceWarp(rt).warp_blend(d, dm, d, dm, 0.5, occupied=(_dev(rt, occ), _dev(rt, occ))).get()
    np.testing.assert_array_equal(got, f)


def test_row_order_occupancy_is_checked(rt, sw):
    d = cla.zeros(rt.queue, (3, 4, 5), np.float32)
    m = cla.zeros(rt.queue, (4, 5, 2), np.float32)
    with pytest.raises(ValueError, match=r"occupied\[1\]: expected shape \(3, 4\)"):
        sw.warp_blend(d, m, d, m, 0.5, occupied=(cla.zeros(rt.queue, (3, 4), np.uint8),
                                                  cla.zeros(rt.queue, (4, 3), np.uint8)))
    with pytest.raises(TypeError, match=r"occupied\[0\]: expected dtype uint8"):
        sw.warp_blend(d, m, d, m, 0.5, occupied=(cla.zeros(rt.queue, (3, 4), np.float32),) * 2)
    with pytest.raises(ValueError, match="occupied: expected the flags of both fields"):
        sw.warp_blend(d, m, d, m, 0.5, occupied=(cla.zeros(rt.queue, (3, 4), np.uint8),))


@pytest.mark.parametrize("res", AWKWARD)
def test_every_vector_width_of_the_column_blends_is_the_scalar_kernel_bit_for_bit(rt, rng, res):
    """warp_blend_weighted_vec (VW columns a work-item, whole-vector loads where the
    corners are consecutive cells inside the grid) against the scalar warp_blend_weighted
    and warp_blend: the same values bit for bit, with a smooth map over most of the grid
    (the vector loads), positions outside it and NaNs (the gathers), and a width that is
    no multiple of VW."""
    nx, ny, nz = res
    f1, f2 = (random_field(rng, (nz, ny, nx), 0.0, 1.0) for _ in range(2))
    y, x = np.mgrid[0:ny, 0:nx] + 0.5
    smooth = np.stack([x + 0.4 * np.sin(y / 5.0) + 0.25, y + 0.3], axis=-1).astype(np.float32)
    wild = _random_map(rng, nx, ny)
    wild[::3, ::4] = np.nan
    w1, w2 = (rng.uniform(0.0, 1.5, (ny, nx)).astype(np.float32) for _ in range(2))
    args = [_dev(rt, a) for a in (f1, smooth, w1, f2, wild, w2)]
    scalar = SliceWarp(rt, vector_width=1)
    want = scalar.warp_blend_weighted(*args).get()
    want_t = scalar.warp_blend(args[0], args[1], args[3], args[4], 0.3).get()
    for vw in (2, 4, 8):
        sw_v = SliceWarp(rt, vector_width=vw)
        assert np.array_equal(sw_v.warp_blend_weighted(*args).get(), want), f"VW={vw}"
        assert np.array_equal(sw_v.warp_blend(args[0], args[1], args[3], args[4], 0.3).get(), want_t), f"VW={vw}"
    assert np.abs(want - (w1 * f1 + w2 * f2)).max() > 0.01         # the maps moved something
    with pytest.raises(ValueError, match="vector_width: expected one of"):
        SliceWarp(rt, vector_width=5)
