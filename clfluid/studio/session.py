"""What the studio shows, without the web server: one interpolation source, its
in-between frames by method, rendered by clfluid's renderer and encoded as PNG.

A :class:`Studio` holds one :class:`~clfluid.deform.inbetween.Inbetween` per deformation
method (made on first use), the volume renderer, and caches of the in-between densities
(per frame, t and method) and of the encoded images (per view: frame, t, method, camera,
size), so that orbiting the camera deforms nothing again and a view seen before costs a
dictionary look-up. Every OpenCL call goes through one lock: the web server calls a
Studio from several threads (two tabs), and the kernels are shared objects of one
context.

The methods (:data:`METHODS`):

* ``tube``: clfluid's default (tracked centre curves, the tube map);
* ``mls``: the paper's setting (one point per height row, the rigid MLS map);
* ``crossfade``: ``(1 - t) D1 + t D2`` of the same input frames, no deformation.

``tube`` and ``mls`` are the source's interpolation config with the method's settings
(:data:`METHOD_SETTINGS`, those of the shipped configs); the source's own method keeps its
config as given. Both keep the source's speed mode and frame count, so frame ``k`` blends
the same input frames whatever the method.
"""

from __future__ import annotations

import dataclasses
import io
import threading
import time
from collections import OrderedDict

import numpy as np
from PIL import Image

from clfluid.config.interpolation import InterpolationConfig, interpolation_config_from_dict
from clfluid.config.loader import apply_overrides, read_dict
from clfluid.config.render import RenderConfig
from clfluid.config.loader import ConfigError
from clfluid.deform.inbetween import Inbetween
from clfluid.io.run_folder import RunFolder
from clfluid.render.camera import Camera, make_camera
from clfluid.render.images import to_display
from clfluid.render.render import VolumeRenderer, render_frame
from clfluid.studio.edit import CurveEdit, arc_fractions, edited_config
from clfluid.validation.metrics import crossfade, depth_integrated, image_rel_l1

METHODS = ("tube", "mls", "crossfade")
METHOD_LABELS = {"tube": "clfluid default (tube)", "mls": "paper (rows + rigid MLS)", "crossfade": "cross-fade"}

#: what a method sets in the source's config, as ``--set`` overrides: the settings of
#: experiments/interpolations/wind_quick.yaml (tube) and wind_smoke_paper.yaml (mls)
METHOD_SETTINGS = {
    "tube": ("centre_lines.auto.method=track", "centre_lines.auto.threshold=0.1", "centre_lines.auto.smooth=2.0",
             "deformation.method=tube"),
    "mls": ("centre_lines.auto.method=rows", "centre_lines.auto.threshold=0.02", "centre_lines.auto.smooth=2.0",
            "centre_lines.auto.axis=y", "centre_lines.control_points=32", "deformation.method=mls",
            "deformation.variant=rigid", "deformation.alpha=1.0"),
}

#: the methods whose in-between curve the page may edit
EDITABLE = ("tube",)
#: what an image can show: the in-between, the inputs, the reference (a simulation of
#: the in-between's parameter, ``--reference``) and the difference of the in-between's
#: depth-integrated image from the reference's
WHATS = ("between", "first", "second", "reference", "difference")
#: the difference image's colours (linear 0..1 RGB): where the in-between lacks the
#: reference's smoke, where it has more, and where they agree
LESS, MORE, SAME = (0.25, 0.55, 1.0), (1.0, 0.35, 0.2), (0.02, 0.02, 0.03)
#: image edge in pixels: the smallest and the largest a request may ask for
SIZE_MIN, SIZE_MAX = 16, 1024
DEFAULT_SIZE = 384
#: in-between densities kept (each a grid's worth of float32) and encoded images kept
DENSITIES_KEPT, IMAGES_KEPT = 16, 512


class Refused(ValueError):
    """A request the studio cannot serve as asked (not a failure): ``str(err)`` is
    ``"PARAMETER: message"``, ``parameter`` the request's parameter it is about."""

    def __init__(self, parameter, message):
        self.parameter = parameter
        super().__init__(f"{parameter}: {message}")


def method_config(config: InterpolationConfig, method: str, src="<config>") -> InterpolationConfig:
    """``config`` with ``method``'s settings (:data:`METHOD_SETTINGS`), applied as ``--set``
    overrides are (a new kind drops the keys only the old one reads); ``config`` itself
    where it already uses that deformation."""
    if method not in METHOD_SETTINGS:
        raise ValueError(f"method: expected one of {', '.join(METHOD_SETTINGS)}, got {method!r}")
    if config.deformation.method == method:
        return config
    data = apply_overrides(read_dict(config), METHOD_SETTINGS[method], src=f"the studio's {method}",
                           schema=InterpolationConfig)
    return interpolation_config_from_dict(data, src=src)


@dataclasses.dataclass(frozen=True)
class View:
    """One image request, checked (:mod:`clfluid.studio.params`): output frame ``k``,
    ratio ``t``, ``method``, ``s`` (a 2D family's position along its second key, None
    elsewhere: :class:`~clfluid.studio.family.PlaneStudio`), the camera's ``yaw`` and
    ``elevation`` (degrees, as the render config's), the image edge ``size`` in pixels,
    ``shadows`` (False: the
    preview's, without the light pass; as the render config's ``light.shadows``), and
    ``held_out`` (over a 1D family: the member at ``t`` held out, the reference of the
    in-between of its neighbours: :class:`~clfluid.studio.family.FamilyStudio`)."""

    k: int
    t: float
    method: str = "tube"
    s: float | None = None
    yaw: float = 0.0
    elevation: float = 0.0
    size: int = DEFAULT_SIZE
    shadows: bool = True
    held_out: bool = False


@dataclasses.dataclass(frozen=True)
class RenderedImage:
    """An encoded image and what making it cost, ms by step (0 where cached)."""

    png: bytes
    timings: dict


class _Kept:
    """The last ``n`` values by key (least recently used out), safe across threads."""

    def __init__(self, n):
        self.n, self._d, self._lock = n, OrderedDict(), threading.Lock()

    def get(self, key):
        with self._lock:
            if key in self._d:
                self._d.move_to_end(key)
                return self._d[key]
        return None

    def put(self, key, value):
        with self._lock:
            self._d[key] = value
            self._d.move_to_end(key)
            while len(self._d) > self.n:
                self._d.popitem(last=False)
        return value


def project(points, camera: Camera, depth: float) -> np.ndarray:
    """View-plane points ``(x, y)`` in cells (n, 2), placed at depth ``z = depth``
    voxels, as image coordinates ``(column, row)`` in pixels from the top-left corner
    (pixel edges; a pixel's centre is at ``+ 0.5``) of ``camera``'s image."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    pos = np.column_stack([p, np.full(len(p), float(depth))]) - np.asarray(camera.origin)
    right, up, fwd = (np.asarray(v) for v in (camera.right, camera.up, camera.forward))
    scale = camera.pixel * (pos @ fwd if camera.projection == "perspective" else 1.0)
    col = (pos @ right) / scale + camera.width / 2.0
    row = camera.height / 2.0 - (pos @ up) / scale
    return np.column_stack([col, row])


def unproject(pixel, camera: Camera, depth: float):
    """The view-plane point ``(x, y)`` in cells that image point ``pixel`` ``(column,
    row)`` of ``camera`` shows at depth ``z = depth`` voxels (the inverse of
    :func:`project`), or None where the camera looks along the view plane (within 15
    degrees of it) and the point is ill-defined."""
    col, row = (float(v) for v in pixel)
    a, b = col - camera.width / 2.0, camera.height / 2.0 - row
    o, f = np.asarray(camera.origin), np.asarray(camera.forward)
    off = a * np.asarray(camera.du) + b * np.asarray(camera.dv)
    if camera.projection == "perspective":
        start, d = o, (f + off) / np.linalg.norm(f + off)
    else:
        start, d = o + off, f
    if abs(d[2]) < np.sin(np.radians(15.0)):
        return None
    p = start + (depth - start[2]) / d[2] * d
    return np.array([p[0], p[1]])


def encode_png(pixels: np.ndarray) -> bytes:
    """8-bit RGBA pixels (H, W, 4) as PNG bytes (fast zlib level: the page decodes them)."""
    buf = io.BytesIO()
    Image.fromarray(pixels, "RGBA").save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


class RenderedViews:
    """What every studio shares: the renderer, the render config of a view, and the
    encoded images by view (:meth:`_rendered`). A subclass calls :meth:`_init_views`."""

    def _init_views(self, rt, shape, h, render):
        self.render_cfg = render if render is not None else RenderConfig()
        self.shape, self.h = tuple(shape), float(h)
        self.renderer = VolumeRenderer(rt, self.shape, block=self.render_cfg.march.block)
        self._images = _Kept(IMAGES_KEPT)

    def render_config(self, view: View) -> RenderConfig:
        """The render config of ``view``: the studio's, with its image size and camera
        (and no shadows where the view asks for none)."""
        c = self.render_cfg
        return dataclasses.replace(c, image=dataclasses.replace(c.image, width=view.size, height=view.size),
                                   camera=dataclasses.replace(c.camera, yaw=view.yaw, elevation=view.elevation),
                                   light=dataclasses.replace(c.light, shadows=c.light.shadows and view.shadows))

    def camera(self, view: View) -> Camera:
        cfg = self.render_config(view)
        return make_camera(cfg.camera, cfg.image, self.shape)

    def _kept(self, key, make) -> RenderedImage:
        """The image kept under ``key``, else ``make()`` (a :class:`RenderedImage`), kept."""
        got = self._images.get(key)
        if got is not None:
            return RenderedImage(got.png, {"cache": 1.0})
        return self._images.put(key, make())

    def _rendered(self, key, view: View, density_of) -> RenderedImage:
        """The image of ``density_of()`` seen by ``view``'s camera, kept under ``key``."""
        def make():
            t0 = time.perf_counter()
            density = density_of()
            t1 = time.perf_counter()
            cfg = self.render_config(view)
            with self.lock:
                rgba, _ = render_frame(self.renderer, density, self.h, cfg,
                                       make_camera(cfg.camera, cfg.image, self.shape))
            t2 = time.perf_counter()
            png = encode_png(to_display(rgba, cfg.output.exposure))
            t3 = time.perf_counter()
            return RenderedImage(png, {"frame": 1e3 * (t1 - t0), "render": 1e3 * (t2 - t1),
                                       "encode": 1e3 * (t3 - t2)})
        return self._kept(key, make)

    def _curves_out(self, view: View, named) -> dict:
        """Curves ``named`` ((name, (n, 2) view-plane cells or None), ...) in ``view``'s
        image pixels (``(column, row)`` lists, top-left origin) and in cells, placed at
        the volume's mid depth."""
        camera = self.camera(view)
        depth = self.shape[0] / 2.0
        out = {"width": view.size, "height": view.size}
        for name, c in named:
            out[name] = None if c is None else {"pixels": project(c, camera, depth).round(3).tolist(),
                                                "cells": np.asarray(c, np.float64).round(4).tolist()}
        return out


class Studio(RenderedViews):
    """The in-betweens of one source, rendered (see the module doc).

    Parameters
    ----------
    config : InterpolationConfig
        Two inputs (``inputs.first``, ``inputs.second``); its ``t`` is the page's.
    rt : clfluid.cl.runtime.Runtime
    render : RenderConfig, optional
        How images look (default: the render defaults); image size and camera angles
        come with each request.
    src : str
        What messages name as the config.
    """

    #: the page's parameter: t alone (a 2D family's studio has two); what its images show
    axes, whats, holds_out = 1, WHATS, False

    def __init__(self, config: InterpolationConfig, rt, *, render: RenderConfig | None = None, src="<config>",
                 reference=None):
        self.base, self.rt, self.src = config, rt, src
        self.default_method = config.deformation.method
        self.lock = threading.RLock()
        self._inbetweens: dict = {}                     # method -> its Inbetween, curves tracked
        self.edits = {m: [] for m in EDITABLE}           # method -> its curve edits, in order
        self.revision = {m: 0 for m in METHODS}          # method -> changes of its edits so far
        self._edited: dict = {}                          # method -> (revision, its edited Inbetween)
        self._drags: dict = {}                           # method -> the live drag: (frame, t, station), curve
        with self.lock:
            inb = self.inbetween(self.default_method)      # the inputs checked now, not at a request
            self.n_frames = len(inb)
            self._init_views(rt, inb.shape, inb.seqs[0].voxel_size[0], render)
        self.reference = None
        if reference is not None:
            ref = RunFolder.with_frames(reference)
            shape = ref.density(ref.indices()[0]).shape
            if shape != self.shape:
                raise ConfigError("--reference", None, f"{reference}: its grid (nz, ny, nx) = {shape} is not the "
                                                       f"inputs' {self.shape}")
            self.reference = ref
        self._references = _Kept(DENSITIES_KEPT)
        self.input_dirs = tuple(str(s.dir) for s in inb.seqs)
        self.input_lengths = tuple(len(s) for s in inb.seqs)
        self._frames = _Kept(DENSITIES_KEPT)
        self._inputs = _Kept(DENSITIES_KEPT)

    # ------------------------------------------------------------ densities
    def tracked(self, method: str) -> Inbetween:
        """The :class:`Inbetween` of ``method`` (``tube`` or ``mls``) without the page's
        curve edits, made on first use."""
        with self.lock:
            if method not in self._inbetweens:
                self._inbetweens[method] = Inbetween(method_config(self.base, method, self.src), self.rt,
                                                     src=self.src)
            return self._inbetweens[method]

    def inbetween(self, method: str) -> Inbetween:
        """The :class:`Inbetween` of ``method`` with its curve edits (:meth:`edit`)."""
        with self.lock:
            if not self.edits.get(method):
                return self.tracked(method)
            rev = self.revision[method]
            if self._edited.get(method, (None,))[0] != rev:
                cfg = edited_config(self.tracked(method), self.edits[method], src=self.src)
                self._edited[method] = (rev, Inbetween(cfg, self.rt, src=self.src))
            return self._edited[method][1]

    def config(self, method: str) -> InterpolationConfig:
        """The interpolation config that ``method`` runs now (``tube`` or ``mls``; with
        the curve edits as key frames)."""
        return self.inbetween(method).cfg

    def export_settings(self, t: float, method: str) -> tuple:
        """``(config, t)`` that "Save as run" saves for the page's ``t`` and ``method``."""
        return self.config(method), t

    def _rev(self, method: str) -> int:
        return self.revision[self.default_method if method == "crossfade" else method]

    # ------------------------------------------------------------ curve edits
    def edit(self, view: View, station: int, to, *, live=False) -> dict:
        """Move station ``station`` of the in-between curve of ``view`` (frame, t, method
        ``tube``) to image point ``to`` (column, row) of ``view``'s camera, at the volume's
        mid depth: a :class:`~clfluid.studio.edit.CurveEdit`; returns :meth:`edit_state`.
        Raises :class:`Refused` naming what cannot be edited.

        ``live``: a point of a drag still under way. The next edit of the same station,
        frame and t replaces it, measured from the curve the drag started on, so a drag is
        one edit however many points it sent; the last (``live`` false) ends the drag."""
        method = view.method
        if method not in EDITABLE:
            raise Refused("method", f"expected {' or '.join(EDITABLE)} to edit the curve (the tube's "
                                    f"in-between curve), got {method!r}")
        cells = unproject(to, self.camera(view), self.shape[0] / 2.0)
        if cells is None:
            raise Refused("yaw", f"the camera looks along the view plane (yaw {view.yaw:g}, elevation "
                                 f"{view.elevation:g}); edit the curve in a view within 75 degrees of the default")
        with self.lock:
            edits, drag = self.edits[method], self._drags.get(method)
            going_on = drag is not None and drag[0] == (view.k, view.t, station)   # its last point replaced
            between = drag[1] if going_on else np.asarray(self.frame(view.k, view.t, method)[1][2], np.float64)
            if isinstance(station, bool) or not isinstance(station, (int, np.integer)) \
                    or not 0 <= station < len(between):
                raise Refused("station", f"expected a point of the in-between curve 0 .. {len(between) - 1}, got "
                                         f"{station!r}")
            self._drags.pop(method, None)
            replaced = edits.pop() if going_on else None
            edits.append(CurveEdit(view.k, float(arc_fractions(between)[station]),
                                   tuple(float(v) for v in cells - between[station])))
            self.revision[method] += 1
            try:
                self.inbetween(method)             # the key frames made now, refused now
            except Exception:
                edits.pop()
                if replaced is not None:
                    edits.append(replaced)
                self.revision[method] += 1
                raise
            if live:
                self._drags[method] = ((view.k, view.t, station), between)
        return self.edit_state(method)

    def undo(self, method: str) -> dict:
        """Take back the last curve edit of ``method``."""
        return self._drop_edits(method, last_only=True)

    def reset(self, method: str) -> dict:
        """Back to the tracked curves of ``method``."""
        return self._drop_edits(method, last_only=False)

    def _drop_edits(self, method, last_only):
        with self.lock:
            edits = self.edits.get(method)
            self._drags.pop(method, None)
            if edits:
                del edits[-1 if last_only else 0:]
                self.revision[method] += 1
        return self.edit_state(method)

    def edit_state(self, method: str) -> dict:
        return {"method": method, "revision": self._rev(method),
                "edits": [e.to_dict() for e in self.edits.get(method, [])]}

    def inputs(self, k: int) -> tuple:
        """The two inputs' densities at output frame ``k`` (host, float32)."""
        got = self._inputs.get(k)
        if got is None:
            with self.lock:
                got = self._inputs.put(k, self.tracked(self.default_method).inputs(k))
        return got

    def frame(self, k: int, t: float, method: str):
        """``(density, curves)`` of the in-between at frame ``k``, ratio ``t``: curves
        are the first input's, the second's and the in-between's centre curve (view-plane
        cells, (n, 2)); the cross-fade has no in-between curve (None) and shows the default
        method's input curves."""
        key = (k, t, method, self._rev(method))
        got = self._frames.get(key)
        if got is None:
            if method == "crossfade":
                d1, d2 = self.inputs(k)
                density = crossfade(d1, d2, t).astype(np.float32)
                _, curves = self.frame(k, t, self.default_method)
                got = (density, (curves[0], curves[1], None))
            else:
                with self.lock:
                    f = self.inbetween(method).frame(k, t)
                got = (f.density, f.curves)
            self._frames.put(key, got)
        return got

    # ------------------------------------------------------------ images
    def reference_density(self, k: int) -> np.ndarray:
        """Frame ``k`` of the reference (the frame the validation scores output frame ``k``
        against); :class:`Refused` naming ``k`` or ``what`` where there is none."""
        if self.reference is None:
            raise Refused("what", "expected between, first or second: this studio has no reference "
                                  "(clfluid studio ... --reference RUN)")
        n = len(self.reference)
        if not 0 <= k < n:
            raise Refused("k", f"expected a frame of the reference 0 .. {n - 1}, got {k}")
        got = self._references.get(k)
        return got if got is not None else self._references.put(k, self.reference.density(k))

    def compare(self, view: View) -> dict:
        """The in-between of ``view`` against the reference's frame ``k``: image relative L1
        (:func:`clfluid.validation.metrics.image_rel_l1`, as the validation scores it)."""
        ref = self.reference_density(view.k)
        density, _ = self.frame(view.k, view.t, view.method)
        l1 = image_rel_l1(density, ref)
        return {"k": view.k, "t": view.t, "method": view.method,
                "image_l1": l1 if np.isfinite(l1) else None}     # NaN: no smoke in the reference frame

    def difference(self, view: View) -> np.ndarray:
        """The difference of the in-between's depth-integrated image from the reference's,
        (ny, nx, 4) 8-bit sRGB, row 0 at the top (y up): :data:`LESS` where the in-between
        has less smoke, :data:`MORE` where it has more, scaled by the larger image's peak."""
        ref = depth_integrated(self.reference_density(view.k))
        density, _ = self.frame(view.k, view.t, view.method)
        d = depth_integrated(density) - ref
        peak = max(float(ref.max()), float(d.max() + ref.max()), 1e-30)
        v = np.clip(d / peak, -1.0, 1.0)[::-1, :, None]
        rgb = np.asarray(SAME) + np.where(v < 0, -v * (np.asarray(LESS) - SAME), v * (np.asarray(MORE) - SAME))
        rgba = np.concatenate([rgb, np.ones(rgb.shape[:2] + (1,))], axis=-1).astype(np.float32)
        return to_display(rgba)

    def image(self, view: View, what: str = "between") -> RenderedImage:
        """``what`` (:data:`WHATS`) of ``view`` as PNG; the in-between's ``t`` and
        ``method`` do not change an input's or the reference's image, the camera not the
        difference's (the view plane)."""
        if what in ("first", "second", "reference"):
            view = dataclasses.replace(view, t=0.0, method="")
        elif what == "difference":
            view = dataclasses.replace(view, yaw=0.0, elevation=0.0, size=0, shadows=True)
        key = (view, what, self._rev(view.method) if what in ("between", "difference") else 0)
        if what == "difference":
            def make():
                t0 = time.perf_counter()
                px = self.difference(view)
                t1 = time.perf_counter()
                png = encode_png(px)
                return RenderedImage(png, {"frame": 1e3 * (t1 - t0), "encode": 1e3 * (time.perf_counter() - t1)})
            return self._kept(key, make)
        if what == "between":
            return self._rendered(key, view, lambda: self.frame(view.k, view.t, view.method)[0])
        if what == "reference":
            return self._rendered(key, view, lambda: self.reference_density(view.k))
        return self._rendered(key, view, lambda: self.inputs(view.k)[WHATS.index(what) - 1])

    def curves(self, view: View) -> dict:
        """The centre curves of ``view`` in its image's pixels (``(column, row)`` lists,
        top-left origin) and in view-plane cells, placed at the volume's mid depth."""
        _, curves = self.frame(view.k, view.t, view.method)
        return self._curves_out(view, zip(("first", "second", "between"), curves))

    def describe(self) -> dict:
        """What the page needs to know of the source."""
        c = self.base
        return {"frames": self.n_frames, "grid_zyx": list(self.shape), "voxel_size_m": self.h,
                "inputs": [{"name": d.rstrip("/").rsplit("/", 1)[-1], "frames": n}
                           for d, n in zip(self.input_dirs, self.input_lengths)],
                "name": c.name, "t": float(c.t.value) if c.t.kind == "constant" else 0.5,
                "method": self.default_method, "methods": [{"id": m, "label": METHOD_LABELS[m]} for m in METHODS],
                "speed_mode": c.speed.mode, "size": {"default": DEFAULT_SIZE, "min": SIZE_MIN, "max": SIZE_MAX},
                "camera": {"yaw": self.render_cfg.camera.yaw, "elevation": self.render_cfg.camera.elevation},
                "editable": list(EDITABLE), "edits": {m: self.edit_state(m) for m in EDITABLE},
                "reference": None if self.reference is None else {"name": self.reference.path.name,
                                                                  "frames": len(self.reference)}}


__all__ = ["DEFAULT_SIZE", "EDITABLE", "METHODS", "METHOD_SETTINGS", "Refused", "RenderedViews", "SIZE_MAX", "SIZE_MIN",
           "Studio", "View", "WHATS",
           "encode_png", "method_config", "project", "unproject"]
