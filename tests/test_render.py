"""kernels/render.cl: light sweep, block flags and view march against the NumPy
reference, and against optics: background, Beer-Lambert, shadows, mirror symmetry."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.config.render import load_render_config
from clfluid.reference import render as ref
from clfluid.render.camera import make_camera
from clfluid.render.render import (
    VolumeRenderer,
    obstacle_boxes,
    render_frame,
    scene_settings,
    unit_light,
    view_settings,
)
from clfluid.testing import assert_close
from tests.conftest import AWKWARD

H = 0.05  # voxel size, m

LIGHTS = [(-0.5, 1.0, -0.5), (0.3, -0.2, 1.0), (1.0, 0.2, -0.7), (-1.0, -0.4, 0.3),
          (0.0, 1.0, 0.0), (0.0, 0.0, -1.0), (1.0, 1.0, 0.0)]


def _cfg(*sets, w=23, h=17):
    return load_render_config(None, [f"image.width={w}", f"image.height={h}", *sets])


def _blobby(rng, shape, empty_fraction=0.5):
    """Random smooth-ish density with exactly empty regions (so blocks are skipped)."""
    d = rng.uniform(0.0, 1.0, shape).astype(np.float32)
    d[d < empty_fraction] = 0.0
    nz, ny, nx = shape
    d[:, :, : max(1, nx // 2)] = 0.0
    return d


def _render_both(rt, d, cfg):
    cam = make_camera(cfg.camera, cfg.image, d.shape)
    r = VolumeRenderer(rt, d.shape, block=cfg.march.block)
    img, _ = render_frame(r, d, H, cfg, cam)
    s = view_settings(cfg, H)
    lt = ref.light_transmittance(d, s["light_dir"], s["sigma"]) if cfg.light.shadows else np.ones(d.shape)
    expected = ref.render(d, lt, cam.rays(), **s)
    return img, expected, r


@pytest.mark.parametrize("nxyz", AWKWARD + [(1, 5, 4), (6, 1, 3)], ids=str)
@pytest.mark.parametrize("light", LIGHTS, ids=str)
def test_light_sweep_matches_reference(rt, rng, nxyz, light):
    nx, ny, nz = nxyz
    d = rng.uniform(0.0, 1.0, (nz, ny, nx)).astype(np.float32)
    r = VolumeRenderer(rt, d.shape)
    sigma = 0.7
    vol = r.light(cla.to_device(rt.queue, d), light, sigma).get()
    assert np.array_equal(vol[..., 0], d)
    assert_close(vol[..., 1], ref.light_transmittance(d, light, sigma), rtol=2e-5, atol=1e-6, name="T_light")


def _distance_to_boundary(shape, l):
    """Analytic distance (voxels) from every voxel centre to the box along unit l."""
    nz, ny, nx = shape
    z, y, x = np.meshgrid(np.arange(nz) + 0.5, np.arange(ny) + 0.5, np.arange(nx) + 0.5, indexing="ij")
    dist = np.full(shape, np.inf)
    for p, n, li in ((x, nx, l[0]), (y, ny, l[1]), (z, nz, l[2])):
        if li > 0:
            dist = np.minimum(dist, (n - p) / li)
        elif li < 0:
            dist = np.minimum(dist, p / -li)
    return dist


@pytest.mark.parametrize("light", LIGHTS + [(0.05, 1.0, 0.02)], ids=str)
def test_light_of_a_uniform_volume_is_beer_lambert_to_the_boundary(rt, light):
    """T_light = exp(-sigma D dist), dist from the voxel centre to the box along the light:
    exact for lights along an axis or a 45-degree diagonal (no lateral interpolation
    error); for oblique lights the sweep's interpolation across the voxels whose rays
    leave through different faces costs path, bounded here (the kernel's header)."""
    shape = (9, 14, 11)
    dens = 0.8
    sigma = 0.3  # per voxel length per unit density
    d = np.full(shape, dens, np.float32)
    r = VolumeRenderer(rt, shape)
    t = r.light(cla.to_device(rt.queue, d), light, sigma).get()[..., 1]
    dist = _distance_to_boundary(shape, unit_light(light))
    assert t.min() < 0.2  # the test sees real attenuation
    if sum(abs(c) in (0.0, 1.0) for c in light) == 3:
        assert_close(t, np.exp(-sigma * dens * dist), rtol=1e-5, atol=1e-7, name="T_light")
        return
    err = np.abs(-np.log(t) / (sigma * dens) - dist)        # path error, voxels
    assert np.mean(err < 1e-3) > 0.3, "the single-exit-face voxels are exact"
    assert np.mean(err < 1.0) > 0.85 and err.max() < 5.0, (np.mean(err < 1.0), err.max())


@pytest.mark.parametrize("light", [(0.0, 1.0, 0.0), (0.4, 1.0, 0.0), (0.4, 1.0, -0.3)], ids=str)
def test_light_sweep_against_a_fine_march(rt, light):
    """The sweep's optical depth against a brute-force march with 1/16-voxel steps on a
    smooth field: along an axis only the trapezoidal rule differs (tiny); oblique, the
    bilinear interpolation between slices diffuses the light (numbers in render.cl)."""
    shape = (16, 20, 18)
    nz, ny, nx = shape
    z, y, x = np.meshgrid(np.arange(nz) + 0.5, np.arange(ny) + 0.5, np.arange(nx) + 0.5, indexing="ij")
    d = (0.5 + 0.5 * np.sin(x / 3.0) * np.cos(y / 4.0) * np.cos(z / 5.0)).astype(np.float32)
    l = unit_light(light)
    sigma = 0.2
    t = VolumeRenderer(rt, shape).light(cla.to_device(rt.queue, d), light, sigma).get()[..., 1]
    dist = _distance_to_boundary(shape, l)
    delta = 1 / 16.0
    tau = np.zeros(shape)
    for k in range(int(dist.max() / delta) + 1):
        seg = np.clip(dist - k * delta, 0.0, delta)        # the part of [k, k+1] delta inside the box
        mid = k * delta + 0.5 * seg
        tau += ref.trilinear(d, x + mid * l[0], y + mid * l[1], z + mid * l[2]) * seg
    err = np.abs(-np.log(t) - sigma * tau)
    assert (sigma * tau).max() > 2.0
    if light[0] == 0.0:
        assert err.max() < 1e-3
    else:
        assert err.mean() < 0.06 and np.percentile(err, 90) < 0.15, (err.mean(), np.percentile(err, 90))


def test_reference_trilinear_is_scipy_nearest_mode(rng):
    ndi = pytest.importorskip("scipy.ndimage")
    vol = rng.uniform(size=(5, 6, 7))
    pts = rng.uniform(-1.0, 8.0, size=(3, 200))
    x, y, z = pts
    got = ref.trilinear(vol, x, y, z)
    expected = ndi.map_coordinates(vol, [z - 0.5, y - 0.5, x - 0.5], order=1, mode="nearest")
    assert_close(got, expected, rtol=1e-12, atol=1e-12, name="trilinear")


CASES = {
    "default": [],
    "unlit": ["light.shadows=false"],
    "perspective": ["camera.projection=perspective", "camera.yaw=35", "camera.elevation=25",
                    "light.anisotropy=0.6", "light.direction=[0.3, -0.2, 1.0]"],
    "side": ["camera.yaw=90", "camera.zoom=1.7", "light.direction=[1, 0.2, 0.1]", "march.step=0.37"],
    "back": ["camera.yaw=200", "camera.elevation=-30", "camera.projection=perspective", "camera.zoom=0.6",
             "light.anisotropy=-0.4", "march.block=3"],
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("nxyz", AWKWARD, ids=str)
def test_view_matches_reference(rt, rng, case, nxyz):
    nx, ny, nz = nxyz
    d = _blobby(rng, (nz, ny, nx))
    cfg = _cfg("smoke.extinction=15", "march.skip_optical_depth=0", "march.block=4", *CASES[case])
    img, expected, r = _render_both(rt, d, cfg)
    assert_close(img, expected, rtol=1e-4, atol=2e-5, name=f"image {case}")
    occ = r.occ.get()
    assert 0 < occ.mean() < 1  # empty blocks were skipped and full ones marched
    assert np.ptp(img[..., 0]) > 0.05


#: two solids in a (13, 11, 7) volume (x, y, z cells), voxels: one inside, one on the floor and a side
SOLIDS = np.array([[2.0, 3.0, 1.0, 6.0, 8.0, 5.0], [8.0, 0.0, 0.0, 13.0, 4.0, 7.0]])


def _render_scene(rt, d, cfg, solids):
    """The kernel's image and the reference's, with ``cfg.scene`` drawn."""
    cam = make_camera(cfg.camera, cfg.image, d.shape)
    img, _ = render_frame(VolumeRenderer(rt, d.shape, block=cfg.march.block), d, H, cfg, cam, solids=solids)
    s = view_settings(cfg, H)
    lt = ref.light_transmittance(d, s["light_dir"], s["sigma"]) if cfg.light.shadows else np.ones(d.shape)
    expected = ref.render(d, lt, cam.rays(), **s, **scene_settings(cfg, cam, solids),
                          perspective=cfg.camera.projection == "perspective")
    return img, expected, cam


@pytest.mark.parametrize("case", sorted(CASES))
def test_solids_and_box_edges_match_reference(rt, rng, case):
    """Opaque boxes stop the rays and are lit (the smoke's shadow on them included), the
    volume's edges are drawn in front of and behind the smoke: as the NumPy reference."""
    d = _blobby(rng, (7, 11, 13), 0.3)
    cfg = _cfg("smoke.extinction=15", "march.skip_optical_depth=0", "march.block=4", "scene.obstacles=true",
               "scene.box=true", "scene.box_width=1.5", *CASES[case], w=41, h=37)
    img, expected, cam = _render_scene(rt, d, cfg, SOLIDS)
    assert_close(img, expected, rtol=1e-4, atol=2e-5, name=f"image {case}")
    o, dirs = cam.rays()
    t_solid, _ = ref.solid_hits(o.astype(np.float64), dirs.astype(np.float64), SOLIDS)
    hit = np.isfinite(t_solid)
    assert 0 < hit.mean() < 1 and np.all(img[hit, 3] == 1.0)       # the solids are seen, and opaque
    plain, _, _ = _render_scene(rt, d, _cfg("smoke.extinction=15", "march.skip_optical_depth=0", "march.block=4",
                                            *CASES[case], w=41, h=37), SOLIDS)
    assert np.abs(img - plain).max() > 0.1                          # scene.* off: nothing drawn


@pytest.mark.parametrize("case", sorted(CASES))
def test_every_vector_width_of_the_view_march_is_the_scalar_march_bit_for_bit(rt, rng, case):
    """view_march_rows (VW pixels of a row a work-item, in lockstep) takes each ray's own
    steps with view_march's arithmetic: the same image bit for bit, on an image whose
    width is no multiple of VW (the last work-item's lanes clamped), with haze skipped,
    early termination, solids and the box's edges."""
    d = _blobby(rng, (9, 14, 19), 0.3)
    d[:, 5:9, 10:14] *= 40.0                     # dense enough to stop rays early
    cfg = _cfg("smoke.extinction=15", "march.block=4", "march.min_transmittance=0.05", "scene.obstacles=true",
               "scene.box=true", *CASES[case], w=45, h=29)
    cam = make_camera(cfg.camera, cfg.image, d.shape)
    images = {}
    for vw in (1, 2, 4, 8):
        r = VolumeRenderer(rt, d.shape, block=cfg.march.block, vector_width=vw)
        images[vw], _ = render_frame(r, d, H, cfg, cam, solids=SOLIDS)
    for vw in (2, 4, 8):
        assert np.array_equal(images[vw], images[1]), f"VW={vw}: {np.count_nonzero(images[vw] != images[1])} values differ"
    assert np.ptp(images[1][..., 0]) > 0.05 and (images[1][..., 3] == 1.0).any()
    with pytest.raises(ValueError, match="vector_width: expected one of"):
        VolumeRenderer(rt, d.shape, vector_width=3)


def test_solids_change_exactly_the_pixels_whose_rays_meet_them(rt, rng):
    """With solids, only the rays that meet one change (they stop there); every other
    pixel is the same bits as without."""
    d = _blobby(rng, (7, 11, 13), 0.3)
    cfg = _cfg("smoke.extinction=15", "march.skip_optical_depth=0", "scene.obstacles=true", *CASES["perspective"],
               w=41, h=37)
    img, _, cam = _render_scene(rt, d, cfg, SOLIDS)
    plain, _, _ = _render_scene(rt, d, cfg, None)
    o, dirs = cam.rays()
    t_solid, _ = ref.solid_hits(o.astype(np.float64), dirs.astype(np.float64), SOLIDS)
    changed = np.any(img != plain, axis=-1)
    np.testing.assert_array_equal(changed, np.isfinite(t_solid))
    assert changed.sum() > 50


def test_obstacle_boxes_are_the_solid_cells_of_the_config():
    """The simulator's rule: the cells whose centre lies inside (closed) the box."""
    # h = 0.05: cell centres at 0.025, 0.075, ...; x in [0.265, 0.385] holds the centres of
    # cells 5, 6, 7; y in [0.04, 0.16] those of 1, 2; z in [-0.075, 0.325] all 5
    boxes = obstacle_boxes([{"centre": [0.325, 0.1, 0.125], "half_size": [0.06, 0.06, 0.2]},
                            {"centre": [0.1, 0.1, 0.1], "half_size": [0.001, 0.001, 0.001]}], (5, 8, 9), 0.05)
    np.testing.assert_array_equal(boxes, [[5, 1, 0, 8, 3, 5]])        # the second holds no cell centre
    with pytest.raises(ValueError, match=r"obstacles\[0\]: expected .*half_size"):
        obstacle_boxes([{"centre": [0.1, 0.1, 0.1]}], (5, 8, 9), 0.05)
    with pytest.raises(ValueError, match=r"obstacles\[0\]"):
        obstacle_boxes([{"centre": [0.1, 0.1], "half_size": [0.1, 0.1, 0.1]}], (5, 8, 9), 0.05)


def test_early_termination_matches_reference(rt, rng):
    d = _blobby(rng, (7, 11, 13), 0.2)
    cfg = _cfg("smoke.extinction=400", "march.skip_optical_depth=0", "march.min_transmittance=0.05")
    img, expected, _ = _render_both(rt, d, cfg)
    assert_close(img, expected, rtol=1e-4, atol=2e-5, name="image")
    full, _, _ = _render_both(rt, d, _cfg("smoke.extinction=400", "march.skip_optical_depth=0",
                                          "march.min_transmittance=0"))
    assert np.abs(full - img).max() > 1e-3  # the threshold did stop rays


def test_skipping_faint_haze_stays_within_its_bound(rt, rng):
    shape = (12, 16, 20)
    tau_skip = 1e-3
    cfg = _cfg("smoke.extinction=20", f"march.skip_optical_depth={tau_skip}", "march.block=4",
               "march.min_transmittance=0")
    sigma = view_settings(cfg, H)["sigma"]
    d = np.full(shape, 0.9 * tau_skip / sigma, np.float32)          # haze everywhere
    d[4:9, 5:11, 6:14] = rng.uniform(0.5, 1.0, (5, 6, 8))            # and a cloud
    img, expected, r = _render_both(rt, d, cfg)
    diff = np.abs(img - expected).max()
    path = np.sqrt(sum(n * n for n in shape))                       # longest ray, voxels
    s = view_settings(cfg, H)
    radiance = s["albedo"] * (max(s["light_rgb"]) + max(s["ambient_rgb"])) + max(s["background"])
    bound = (1 - np.exp(-tau_skip * path)) * radiance
    assert 1e-6 < diff <= bound, (diff, bound)
    assert r.occ.get().mean() < 1


@pytest.mark.parametrize("case", ["default", "perspective", "back"])
def test_empty_volume_renders_the_background_exactly(rt, case):
    d = np.zeros((7, 11, 13), np.float32)
    cfg = _cfg("background=[0.3, 0.5, 0.7, 0.8]", "march.skip_optical_depth=0", *CASES[case])
    r = VolumeRenderer(rt, d.shape, block=cfg.march.block)
    img, _ = render_frame(r, d, H, cfg, make_camera(cfg.camera, cfg.image, d.shape))
    assert np.array_equal(img, np.broadcast_to(np.float32([0.3, 0.5, 0.7, 0.8]), img.shape))


def _inside_pixels(cam, shape):
    """Pixels whose ray (orthographic, along z) passes through the box interior."""
    o, _ = cam.rays()
    nz, ny, nx = shape
    return (o[..., 0] > 0) & (o[..., 0] < nx) & (o[..., 1] > 0) & (o[..., 1] < ny)


def test_uniform_volume_attenuates_by_beer_lambert(rt):
    shape = (9, 8, 12)
    dens, ext = 0.7, 25.0
    d = np.full(shape, dens, np.float32)
    cfg = _cfg("smoke.albedo=0", f"smoke.extinction={ext}", "background=[1, 1, 1, 1]")
    cam = make_camera(cfg.camera, cfg.image, shape)
    img, _ = render_frame(VolumeRenderer(rt, shape), d, H, cfg, cam)
    inside = _inside_pixels(cam, shape)
    assert inside.sum() > 100 and (~inside).sum() > 0
    expected = np.exp(-ext * dens * shape[0] * H)                   # thickness nz * h
    assert_close(img[inside][:, :3], np.full((inside.sum(), 3), expected), rtol=2e-6, atol=0, name="T")
    assert expected < 0.3
    assert np.all(img[~inside] == 1.0)                              # rays that miss the box


def test_interior_slab_is_integrated_exactly_with_half_voxel_steps(rt):
    """A slab of voxels k0..k1-1 in depth: trilinear ramps at its faces integrate to its
    thickness exactly with the midpoint rule when the step divides half a voxel."""
    shape = (16, 6, 10)
    k0, k1, dens, ext = 4, 11, 0.5, 20.0
    d = np.zeros(shape, np.float32)
    d[k0:k1] = dens
    cfg = _cfg("smoke.albedo=0", f"smoke.extinction={ext}", "background=[1, 1, 1, 1]", "march.step=0.5",
               "march.skip_optical_depth=0", "march.min_transmittance=0")
    cam = make_camera(cfg.camera, cfg.image, shape)
    img, _ = render_frame(VolumeRenderer(rt, shape), d, H, cfg, cam)
    inside = _inside_pixels(cam, shape)
    expected = np.exp(-ext * dens * (k1 - k0) * H)
    assert_close(img[inside][:, 0], np.full(inside.sum(), expected), rtol=2e-6, atol=0, name="T")


def test_scattering_slab_without_shadows_glows_one_minus_transmittance(rt):
    """albedo 1, white light of intensity 1, isotropic phase, no shadows, no ambient,
    black background: the exact step integral telescopes to L = 1 - T."""
    shape = (10, 7, 9)
    dens, ext = 0.6, 30.0
    d = np.full(shape, dens, np.float32)
    cfg = _cfg("smoke.albedo=1", f"smoke.extinction={ext}", "light.shadows=false", "light.intensity=1",
               "light.colour=[1, 1, 1]", "light.anisotropy=0", "ambient.intensity=0",
               "background=[0, 0, 0, 1]", "march.step=0.7", "march.min_transmittance=0")
    cam = make_camera(cfg.camera, cfg.image, shape)
    img, _ = render_frame(VolumeRenderer(rt, shape), d, H, cfg, cam)
    inside = _inside_pixels(cam, shape)
    expected = 1.0 - np.exp(-ext * dens * shape[0] * H)
    assert_close(img[inside][:, :3], np.full((inside.sum(), 3), expected), rtol=2e-6, atol=1e-7, name="L")


def test_shadows_darken_what_lies_behind_dense_smoke(rt):
    """Light from straight above; a dense cloud over the left half of a thin floor layer."""
    shape = (8, 24, 24)
    d = np.zeros(shape, np.float32)
    d[:, 2:5, :] = 0.3              # floor layer, y = 2..4
    d[:, 14:20, 2:10] = 3.0         # dense cloud above its left part
    sets = ["light.direction=[0, 1, 0]", "smoke.extinction=40", "march.skip_optical_depth=0"]
    on, _, r = _render_both(rt, d, _cfg(*sets, w=24, h=24))
    t_light = r.vol.get()[..., 1]
    off, _, _ = _render_both(rt, d, _cfg(*sets, "light.shadows=false", w=24, h=24))
    rows = slice(24 - 5, 24 - 2)            # the floor layer's rows (row 0 at the top)
    under, clear = (rows, slice(3, 9)), (rows, slice(14, 22))
    # the floor shades itself a little everywhere; under the cloud far more
    ratio_under = on[under][..., 0].mean() / off[under][..., 0].mean()
    ratio_clear = on[clear][..., 0].mean() / off[clear][..., 0].mean()
    assert ratio_clear > 0.5 and ratio_under < 0.5 * ratio_clear, (ratio_under, ratio_clear)
    assert t_light[:, 2:5, 3:9].max() < 0.1 * t_light[:, 2:5, 14:22].min()
    assert np.all(t_light[:, 21:, :] > 0.999)                      # above the cloud: lit


def test_volume_mirrored_in_x_renders_mirrored(rt, rng):
    shape = (9, 14, 17)
    d = _blobby(rng, shape, 0.3)
    lx = (-0.6, 0.9, -0.4)
    cfg = _cfg(f"light.direction=[{lx[0]}, {lx[1]}, {lx[2]}]", "march.skip_optical_depth=0", w=30, h=24)
    cfg_m = _cfg(f"light.direction=[{-lx[0]}, {lx[1]}, {lx[2]}]", "march.skip_optical_depth=0", w=30, h=24)
    cam = make_camera(cfg.camera, cfg.image, shape)
    img, _ = render_frame(VolumeRenderer(rt, shape), d, H, cfg, cam)
    mir, _ = render_frame(VolumeRenderer(rt, shape), np.ascontiguousarray(d[:, :, ::-1]), H, cfg_m, cam)
    assert_close(mir, img[:, ::-1], rtol=1e-4, atol=2e-5, name="mirrored image")
    assert np.abs(img - img[:, ::-1]).max() > 0.05                 # the scene is not symmetric


def test_row_zero_is_the_top_of_the_volume(rt):
    shape = (6, 10, 8)
    d = np.zeros(shape, np.float32)
    d[:, 7:, :] = 1.0                       # smoke only near the top (y up)
    cfg = _cfg("background=[0, 0, 0, 0]", w=16, h=20)
    img, _ = render_frame(VolumeRenderer(rt, shape), d, H, cfg, make_camera(cfg.camera, cfg.image, shape))
    alpha = img[..., 3]
    assert alpha[:4].min() > 0.5 and alpha[-8:].max() == 0.0


def test_default_camera_looks_along_depth_and_fits_the_volume():
    shape = (5, 10, 20)
    cfg = _cfg(w=40, h=40)
    cam = make_camera(cfg.camera, cfg.image, shape)
    o, d = cam.rays()
    assert np.all(d == np.float32([0, 0, 1]))
    assert np.all(o[..., 2] < 0)
    # x spans [0, 20] over the 40 columns exactly; y spans [0, 10] over the middle 20 rows
    assert_close(o[0, :, 0], (np.arange(40) + 0.5) * 0.5, rtol=0, atol=1e-5, name="x")
    assert_close(o[10:30, 0, 1], 10 - (np.arange(20) + 0.5) * 0.5, rtol=0, atol=1e-5, name="y")


def test_wrapper_refuses_bad_arguments(rt):
    r = VolumeRenderer(rt, (4, 5, 6))
    good = cla.zeros(rt.queue, (4, 5, 6), np.float32)
    with pytest.raises(ValueError, match="density"):
        r.light(cla.zeros(rt.queue, (4, 5, 7), np.float32), (0, 1, 0), 1.0)
    with pytest.raises(ValueError, match="light_dir"):
        r.light(good, (0, 0, 0), 1.0)
    with pytest.raises(ValueError, match="sigma"):
        r.light(good, (0, 1, 0), -1.0)
    cfg = _cfg()
    s = view_settings(cfg, H)
    with pytest.raises(ValueError, match="camera"):
        r.view(make_camera(cfg.camera, cfg.image, (4, 5, 7)), **s)
    with pytest.raises(ValueError, match="albedo"):
        r.view(make_camera(cfg.camera, cfg.image, (4, 5, 6)), **{**s, "albedo": 1.5})
    with pytest.raises(ValueError, match="shape"):
        VolumeRenderer(rt, (0, 5, 6))
