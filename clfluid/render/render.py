"""Volume renderer: the kernels of ``kernels/render.cl`` (light pass + view march).

A frame is rendered in two passes over one interleaved device volume of
``(density, T_light)`` pairs (``(nz, ny, nx, 2)`` float32):

1. :meth:`VolumeRenderer.light` computes the transmittance from every voxel centre
   towards the directional light by a slice-by-slice sweep along the light's dominant
   axis (one launch per slice, O(N) work; the kernel file's header says why a sweep)
   or, with shadows off, packs ``(D, 1)``; then flags the blocks of ``block^3`` voxels
   that hold smoke, for empty-space skipping;
2. :meth:`VolumeRenderer.view` marches one ray per pixel front to back with a step of
   a fraction of the voxel size, trilinear samples of both values, single scattering
   ``albedo * (light * T_light * phase + ambient)`` and early termination, composited
   over the background into premultiplied linear RGBA, row 0 at the top; optionally
   stopped at opaque boxes (a run's obstacles) and with the volume's edges drawn
   (:func:`scene_settings`).

Units: positions and steps in voxels; the extinction handed to the kernels is per unit
density per voxel length, ``sigma = extinction [1/m] * density_scale * h [m]``.
:func:`render_frame` does both passes from a :class:`~clfluid.config.render.RenderConfig`.
"""

from __future__ import annotations

import time

import numpy as np
import pyopencl as cl
import pyopencl.array as cla

from clfluid.cl import load_kernels
from clfluid.cl.launch import VECTOR_WIDTHS, device_vector_width, work_group
from clfluid.cl.loader import FLUSH_DENORMALS
from clfluid.render.camera import Camera
from clfluid.cl.checks import check_field, check_fraction, check_scalar
from clfluid.sim.grid import Grid
from clfluid.sim.sources import obstacle_flags

_INT32_MAX = 2**31 - 1


def unit_light(direction):
    """``direction`` (3 numbers, towards the light) normalised, as float64; its dominant
    axis (0 x, 1 y, 2 z; ties go to the first) is what the light sweep runs along."""
    v = np.asarray(direction, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"light_dir: expected 3 finite numbers (x, y, z), got {direction!r}")
    n = float(np.linalg.norm(v))
    if n == 0.0:
        raise ValueError("light_dir: expected a non-zero vector, got (0, 0, 0)")
    return v / n


def _check_rgb(name, value, size=3):
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (size,) or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ValueError(f"{name}: expected {size} finite numbers >= 0, got {value!r}")
    return [float(x) for x in v]


class VolumeRenderer:
    """Device buffers and kernels to render volumes of one shape.

    Parameters
    ----------
    rt : clfluid.cl.runtime.Runtime
        Context and queue.
    shape : (nz, ny, nx)
        Volume shape, cells.
    block : int
        Edge of the empty-space-skipping blocks, voxels (>= 2).
    vector_width : int, optional
        Pixels a work-item of the view pass marches at once (1, 2, 4 or 8; 1: the
        scalar ``view_march``); None chooses :func:`~clfluid.cl.launch.device_vector_width`
        of the device. The image does not depend on it.
    """

    def __init__(self, rt, shape, *, block=8, vector_width=None):
        shape = tuple(int(s) for s in shape)
        if len(shape) != 3 or min(shape) < 1:
            raise ValueError(f"shape: expected (nz, ny, nx) with every size >= 1, got {shape}")
        if 2 * shape[0] * shape[1] * shape[2] > _INT32_MAX:
            raise ValueError(f"shape: expected fewer than 2**30 cells, got {shape}")
        if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 2:
            raise ValueError(f"block: expected an integer >= 2, got {block!r}")
        self.rt = rt
        self.shape = shape
        self.block = int(block)
        nz, ny, nx = shape
        b = self.block
        self.blocks = (-(-nz // b), -(-ny // b), -(-nx // b))     # (nbz, nby, nbx)
        vw = device_vector_width(rt.device) if vector_width is None else vector_width
        if vw not in VECTOR_WIDTHS:
            raise ValueError(f"vector_width: expected one of {VECTOR_WIDTHS}, got {vector_width!r}")
        self.vector_width = vw
        self.k = load_kernels(rt.context, "render", {"VW": vw}, options=(FLUSH_DENORMALS,))   # see clfluid.cl.loader
        q = rt.queue
        self.vol = cla.empty(q, shape + (2,), np.float32)
        self._tau = None        # optical depths of the light sweep, allocated on first use
        self.occ = cla.empty(q, self.blocks, np.uint8)
        self._density = None
        self._solids = None          # (host boxes, device boxes) of the last view

    # ------------------------------------------------------------ light pass
    def light(self, density, light_dir, sigma, *, shadows=True, skip_optical_depth=0.0):
        """Fill :attr:`vol` with ``(D, T_light)`` and :attr:`occ` with the block flags.

        Parameters
        ----------
        density : pyopencl.array.Array, (nz, ny, nx), float32
            Smoke density (>= 0; negative values render as 0 in the view pass).
        light_dir : 3 floats
            Direction towards the light, volume axes (x, y, z); normalised here.
        sigma : float >= 0
            Extinction per unit density per voxel length (``extinction * scale * h``).
        shadows : bool
            False: ``T_light = 1`` everywhere (no light sweep).
        skip_optical_depth : float >= 0
            Blocks whose densities all stay at or below ``skip_optical_depth / sigma``
            (an optical depth per voxel of path) are skipped by the view pass; 0 skips
            only blocks without smoke (D <= 0), which leaves the image unchanged.

        Returns
        -------
        vol : pyopencl.array.Array, (nz, ny, nx, 2), float32
        """
        check_field("density", density, self.shape)
        l = unit_light(light_dir)
        sigma = check_scalar("sigma", sigma, min_value=0.0)
        tau_skip = check_scalar("skip_optical_depth", skip_optical_depth, min_value=0.0)
        # sigma = 0: nothing is visible, every block may be skipped
        thr = np.float32(min(tau_skip / sigma, 3.0e38) if sigma > 0 else 3.0e38)
        q = self.rt.queue
        nz, ny, nx = self.shape
        if shadows:
            self._sweep(density, l, sigma)
        else:
            n = nx * ny * nz
            self.k.pack_unlit(q, (n,), work_group((n,)), density.data, n, self.vol.data)
        nbz, nby, nbx = self.blocks
        g = (nbx, nby, nbz)
        self.k.block_occupancy(q, g, work_group(g), self.vol.data, nx, ny, nz, self.block,
                               nbx, nby, nbz, thr, self.occ.data)
        return self.vol

    def _sweep(self, density, l, sigma):
        nz, ny, nx = self.shape
        sizes = (nx, ny, nz)
        strides = (1, nx, nx * ny)
        a = int(np.argmax(np.abs(l)))
        b, c = [i for i in (0, 1, 2) if i != a]          # ascending stride: b is x unless a is
        step = l / abs(l[a])
        k = np.float32(sigma * float(np.linalg.norm(step)))
        na, nb, nc = sizes[a], sizes[b], sizes[c]
        order = range(na - 1, -1, -1) if l[a] > 0 else range(na)
        toward = 1 if l[a] > 0 else -1
        g = (nb, nc)
        lsize = work_group(g)
        knl = self.k.light_sweep
        q = self.rt.queue
        if self._tau is None:
            self._tau = cla.empty(q, self.shape, np.float32)
        knl.set_args(density.data, np.int32(na), np.int32(nb), np.int32(nc),
                     np.int32(strides[a]), np.int32(strides[b]), np.int32(strides[c]),
                     np.int32(0), np.int32(0), np.int32(1),
                     np.float32(step[b]), np.float32(step[c]), k, self._tau.data, self.vol.data)
        # per slice only s, prev and first change (args 7, 8, 9); set them and enqueue
        # rather than re-binding all 14 arguments on each of up to a few hundred launches
        for i, s in enumerate(order):
            knl.set_arg(7, np.int32(s))
            knl.set_arg(8, np.int32(s + toward))
            knl.set_arg(9, np.int32(i == 0))
            cl.enqueue_nd_range_kernel(q, knl, g, lsize)

    # ------------------------------------------------------------- view pass
    def view(self, camera: Camera, *, step, sigma, albedo, anisotropy, light_dir,
             min_transmittance, light_rgb, ambient_rgb, background, solids=None, solid_rgb=(0.0, 0.0, 0.0),
             edge=0.0, edge_rgb=(0.0, 0.0, 0.0), out=None):
        """March one ray per pixel through :attr:`vol` (after :meth:`light`).

        Parameters
        ----------
        camera : clfluid.render.camera.Camera
            Made for this volume shape; sets the image size.
        step : float > 0
            Step along the ray, voxels.
        sigma : float >= 0
            Extinction per unit density per voxel length (as in :meth:`light`).
        albedo : float in [0, 1]
        anisotropy : float in (-1, 1)
            Henyey-Greenstein g (0 isotropic).
        light_dir : 3 floats
            Towards the light (normalised here).
        min_transmittance : float in [0, 1]
            A ray stops once its transmittance is below this.
        light_rgb, ambient_rgb : 3 floats >= 0
            Linear colours times intensities.
        background : 4 floats >= 0
            Linear RGBA behind the smoke.
        solids : array_like (n, 6), optional
            Opaque boxes ``(x0, y0, z0, x1, y1, z1)``, voxels: a ray stops at the
            nearest one's surface, lit as a diffuse reflector of colour ``solid_rgb``
            (3 floats >= 0) by the light (times its transmittance there) and the ambient.
        edge : float >= 0
            Width of the volume's edges, voxels (per unit distance along the ray with a
            perspective camera); 0 draws none. ``edge_rgb``: their colour.
        out : pyopencl.array.Array, (height, width, 4), float32, optional

        Returns
        -------
        out : pyopencl.array.Array, (height, width, 4), float32
            Premultiplied linear RGBA, row 0 the top of the image.
        """
        if not isinstance(camera, Camera):
            raise TypeError(f"camera: expected a clfluid.render.camera.Camera, got {type(camera).__name__}")
        if tuple(camera.volume_shape) != self.shape:
            raise ValueError(f"camera: made for volume shape {tuple(camera.volume_shape)}, this renderer has {self.shape}")
        step = check_scalar("step", step)
        if step <= 0:
            raise ValueError(f"step: expected > 0 voxels, got {step!r}")
        sigma = check_scalar("sigma", sigma, min_value=0.0)
        albedo = check_fraction("albedo", albedo)
        g = check_scalar("anisotropy", anisotropy)
        if not -1.0 < g < 1.0:
            raise ValueError(f"anisotropy: expected -1 < g < 1, got {anisotropy!r}")
        t_min = check_fraction("min_transmittance", min_transmittance)
        l = unit_light(light_dir)
        lc = _check_rgb("light_rgb", light_rgb)
        ac = _check_rgb("ambient_rgb", ambient_rgb)
        bg = _check_rgb("background", background, 4)
        sc = _check_rgb("solid_rgb", solid_rgb)
        ec = _check_rgb("edge_rgb", edge_rgb)
        edge = check_scalar("edge", edge, min_value=0.0)
        boxes = self._solid_buffer(solids)
        w, h = camera.width, camera.height
        if out is None:
            out = cla.empty(self.rt.queue, (h, w, 4), np.float32)
        check_field("out", out, (h, w, 4))
        cam = cla.to_device(self.rt.queue, camera.params())
        nz, ny, nx = self.shape
        nbz, nby, nbx = self.blocks
        vw = self.vector_width
        gsize = (-(-w // vw), h)
        march = self.k.view_march if vw == 1 else self.k.view_march_rows     # VW pixels of a row a work-item
        march(self.rt.queue, gsize, _view_group(gsize), self.vol.data, self.occ.data,
                          nx, ny, nz, self.block, nbx, nby, nbz, cam.data, w, h,
                          step, sigma, albedo, g, l[0], l[1], l[2], t_min,
                          *lc, *ac, *bg, boxes.data, len(self._solids[0]), *sc, edge, *ec, out.data)
        return out

    def _solid_buffer(self, solids):
        """The device copy of ``solids`` ((n, 6) voxels), uploaded when it changes (a
        render's frames share theirs); one unused box when there are none, so that
        the kernel always gets a buffer."""
        boxes = np.zeros((0, 6), np.float32) if solids is None else np.asarray(solids, np.float32)
        if boxes.ndim != 2 or boxes.shape[1] != 6 or not np.all(np.isfinite(boxes)):
            raise ValueError(f"solids: expected (n, 6) finite numbers (x0, y0, z0, x1, y1, z1), got shape "
                             f"{np.shape(solids)}")
        if self._solids is None or not np.array_equal(self._solids[0], boxes):
            padded = boxes if len(boxes) else np.zeros((1, 6), np.float32)
            self._solids = (boxes, cla.to_device(self.rt.queue, np.ascontiguousarray(padded)))
        return self._solids[1]

    # ----------------------------------------------------------- convenience
    def upload(self, density):
        """Copy a host density ``(nz, ny, nx)`` into the renderer's own device array."""
        density = np.asarray(density)
        if density.shape != self.shape:
            raise ValueError(f"density: expected shape {self.shape}, got {density.shape}")
        if self._density is None:
            self._density = cla.empty(self.rt.queue, self.shape, np.float32)
        self._density.set(np.ascontiguousarray(density, dtype=np.float32))
        return self._density


def _view_group(gsize):
    """Work-groups of 64 x 4 pixels (or the nearest divisors): the march runs one
    work-item at a time, so groups only need to be compact for the caches and many
    enough to balance rays of very different lengths across the cores."""
    w, h = gsize
    lx = next(d for d in range(min(w, 64), 0, -1) if w % d == 0)
    ly = next(d for d in range(min(h, 4), 0, -1) if h % d == 0)
    return (lx, ly)


def view_settings(cfg, voxel_size):
    """The view-pass keyword arguments of :meth:`VolumeRenderer.view` from a
    :class:`~clfluid.config.render.RenderConfig` and the voxel size ``h`` in metres."""
    h = check_scalar("voxel_size", voxel_size)
    if not h > 0:
        raise ValueError(f"voxel_size: expected > 0 metres, got {voxel_size!r}")
    li = cfg.light.intensity
    ai = cfg.ambient.intensity
    return {
        "step": cfg.march.step,
        "sigma": cfg.smoke.extinction * cfg.smoke.density_scale * h,
        "albedo": cfg.smoke.albedo,
        "anisotropy": cfg.light.anisotropy,
        "light_dir": tuple(unit_light(cfg.light.direction)),
        "min_transmittance": cfg.march.min_transmittance,
        "light_rgb": tuple(li * c for c in cfg.light.colour),
        "ambient_rgb": tuple(ai * c for c in cfg.ambient.colour),
        "background": tuple(cfg.background),
    }


def scene_settings(cfg, camera: Camera, solids=None):
    """The :meth:`VolumeRenderer.view` keyword arguments of what is drawn besides the
    smoke (``cfg.scene``): ``solids`` (boxes in voxels, e.g. :func:`obstacle_boxes`;
    drawn only with ``scene.obstacles``) and the volume's edges (``scene.box``), their
    width of ``scene.box_width`` pixels in voxels (per unit distance in perspective)."""
    sc = cfg.scene
    boxes = np.asarray(solids if sc.obstacles and solids is not None else np.zeros((0, 6)), np.float64)
    return {"solids": boxes, "solid_rgb": tuple(sc.obstacle_colour),
            "edge": sc.box_width * camera.pixel if sc.box else 0.0, "edge_rgb": tuple(sc.box_colour)}


def obstacle_boxes(obstacles, shape, voxel_size):
    """The boxes of solid cells that ``obstacles`` (the simulation config's list of
    ``{centre, half_size}`` in metres) make on a grid ``(nz, ny, nx)`` of cell size
    ``voxel_size`` m, as the simulator makes them (:func:`clfluid.sim.sources.obstacle_flags`:
    the cells whose centre lies inside), in voxels ``(x0, y0, z0, x1, y1, z1)``, (n, 6)
    float64; an obstacle that holds no cell centre gives no box."""
    nz, ny, nx = (int(n) for n in shape)
    grid = Grid(nx, ny, nz, float(voxel_size))
    boxes = []
    for n, box in enumerate(obstacles):
        try:
            flags = obstacle_flags(grid, [(box["centre"], box["half_size"])])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"obstacles[{n}]: expected {{centre: [x, y, z], half_size: [x, y, z]}} in metres, "
                             f"got {box!r} ({type(exc).__name__}: {exc})") from None
        z, y, x = np.nonzero(flags)
        if x.size:
            boxes.append([x.min(), y.min(), z.min(), x.max() + 1, y.max() + 1, z.max() + 1])
    return np.asarray(boxes, np.float64).reshape(-1, 6)


def render_frame(renderer: VolumeRenderer, density, voxel_size, cfg, camera: Camera, solids=None):
    """Render one host density with ``cfg``; returns ``(rgba, timings)``. ``solids``:
    the run's obstacle boxes in voxels (:func:`obstacle_boxes`), drawn with
    ``cfg.scene.obstacles``.

    ``rgba`` is (height, width, 4) float32 premultiplied linear RGBA; ``timings`` has
    ``light_ms`` (upload excluded: light sweep or pack, and block flags) and ``view_ms``
    (march and the copy of the image to the host), each after a queue finish.
    """
    q = renderer.rt.queue
    dens = renderer.upload(density)
    q.finish()
    s = view_settings(cfg, voxel_size)
    t0 = time.perf_counter()
    renderer.light(dens, s["light_dir"], s["sigma"], shadows=cfg.light.shadows,
                   skip_optical_depth=cfg.march.skip_optical_depth)
    q.finish()
    t1 = time.perf_counter()
    img = renderer.view(camera, **s, **scene_settings(cfg, camera, solids)).get()
    t2 = time.perf_counter()
    return img, {"light_ms": 1e3 * (t1 - t0), "view_ms": 1e3 * (t2 - t1)}


__all__ = ["VolumeRenderer", "obstacle_boxes", "render_frame", "scene_settings", "unit_light", "view_settings"]
