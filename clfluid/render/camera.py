"""The camera: pixel rays in the volume's voxel coordinates.

The volume is the box ``[0, nx] x [0, ny] x [0, nz]`` in voxel units (x right, y up,
z depth). The camera orbits the box centre: ``yaw`` turns it about the up axis,
``elevation`` lifts it above the horizontal plane. At yaw 0 and elevation 0 it looks
along +z from the z = 0 side with x to the right and y up, so the image is the view
plane of the interpolation (x right, y up) and mirroring the volume in x mirrors the
image. ``zoom`` 1 fits the box's projected extent (all 8 corners on the right/up axes)
into the image, keeping square pixels.

Pixel ``(col, row)``, row 0 at the top, has the offsets ``a = col + 0.5 - W/2`` and
``b = H/2 - row - 0.5``. Orthographic rays start at ``o + a du + b dv`` (on a plane in
front of the box) and run along ``f``; perspective rays start at the eye ``o`` and run
along ``normalise(f + a du + b dv)``. :meth:`Camera.params` packs ``(o, du, dv, f,
perspective)`` for the kernel and the NumPy reference alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Camera:
    """A resolved camera for one volume shape and image size (voxel units)."""

    projection: str
    width: int
    height: int
    volume_shape: tuple          # (nz, ny, nx)
    yaw: float                   # degrees
    elevation: float             # degrees
    zoom: float
    fov: float                   # degrees (perspective)
    centre: tuple                # box centre (x, y, z), voxels
    forward: tuple
    right: tuple
    up: tuple
    origin: tuple                # eye (perspective) or the ray-plane centre (orthographic)
    pixel: float                 # voxels per pixel at the centre plane (orthographic), or tan per pixel (perspective)

    @property
    def du(self):
        return tuple(self.pixel * r for r in self.right)

    @property
    def dv(self):
        return tuple(self.pixel * u for u in self.up)

    def params(self) -> np.ndarray:
        """The 13 kernel parameters ``o, du, dv, f, perspective`` as float32."""
        p = list(self.origin) + list(self.du) + list(self.dv) + list(self.forward)
        p.append(1.0 if self.projection == "perspective" else 0.0)
        return np.asarray(p, dtype=np.float32)

    def rays(self):
        """Origins and unit directions of every pixel's ray, each (H, W, 3) float32,
        computed from :meth:`params` in float32 like the kernel."""
        p = self.params()
        o, du, dv, f = p[0:3], p[3:6], p[6:9], p[9:12]
        a = (np.arange(self.width, dtype=np.float32) + np.float32(0.5)
             - np.float32(0.5) * np.float32(self.width))
        b = (np.float32(0.5) * np.float32(self.height) - np.arange(self.height, dtype=np.float32)
             - np.float32(0.5))
        off = a[None, :, None] * du + b[:, None, None] * dv          # (H, W, 3)
        if p[12]:
            d = f + off
            d = d / np.sqrt(np.sum(d * d, axis=-1, keepdims=True))
            o = np.broadcast_to(o, d.shape)
        else:
            o = o + off
            d = np.broadcast_to(f, o.shape)
        return np.ascontiguousarray(o, dtype=np.float32), np.ascontiguousarray(d, dtype=np.float32)

    def to_dict(self) -> dict:
        """Everything needed to reproduce the rays (image metadata)."""
        return {
            "projection": self.projection, "width": self.width, "height": self.height,
            "volume_shape_zyx": list(self.volume_shape), "yaw_deg": self.yaw,
            "elevation_deg": self.elevation, "zoom": self.zoom, "fov_deg": self.fov,
            "units": "voxels; box [0, nx] x [0, ny] x [0, nz], x right, y up, z depth",
            "centre": list(self.centre), "forward": list(self.forward), "right": list(self.right),
            "up": list(self.up), "origin": list(self.origin), "pixel": self.pixel,
        }


def make_camera(cam_cfg, image_cfg, volume_shape) -> Camera:
    """Resolve a :class:`clfluid.config.render.CameraConfig` for a volume ``(nz, ny, nx)``
    and an :class:`~clfluid.config.render.ImageConfig`."""
    nz, ny, nx = (int(n) for n in volume_shape)
    if min(nz, ny, nx) < 1:
        raise ValueError(f"volume_shape: expected three positive sizes (nz, ny, nx), got {tuple(volume_shape)}")
    width, height = int(image_cfg.width), int(image_cfg.height)
    yaw, elev = math.radians(cam_cfg.yaw), math.radians(cam_cfg.elevation)
    forward = np.array([math.sin(yaw) * math.cos(elev), -math.sin(elev), math.cos(yaw) * math.cos(elev)])
    right = np.array([math.cos(yaw), 0.0, -math.sin(yaw)])
    up = np.cross(forward, right)
    # exact axes in the default view (sin(0) is 0, but keep the ulps out of yaw = 90 etc.)
    forward, right, up = (np.where(np.abs(v) < 1e-12, 0.0, v) for v in (forward, right, up))
    centre = np.array([nx / 2.0, ny / 2.0, nz / 2.0])
    corners = np.array([[sx * nx / 2.0, sy * ny / 2.0, sz * nz / 2.0]
                        for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    ex = float(np.max(np.abs(corners @ right)))
    ey = float(np.max(np.abs(corners @ up)))
    ez = float(np.max(np.abs(corners @ forward)))
    if cam_cfg.projection == "orthographic":
        pixel = max(2.0 * ex / width, 2.0 * ey / height) / cam_cfg.zoom
        origin = centre - (ez + 1.0) * forward
    else:
        tan_half = math.tan(math.radians(cam_cfg.fov) / 2.0)
        # the box's nearest extent fills the image at zoom 1
        dist = ez + max(ey, ex * height / width) / tan_half
        origin = centre - dist * forward
        pixel = tan_half / cam_cfg.zoom / (height / 2.0)
    return Camera(
        projection=cam_cfg.projection, width=width, height=height, volume_shape=(nz, ny, nx),
        yaw=float(cam_cfg.yaw), elevation=float(cam_cfg.elevation), zoom=float(cam_cfg.zoom),
        fov=float(cam_cfg.fov), centre=tuple(float(c) for c in centre),
        forward=tuple(float(c) for c in forward), right=tuple(float(c) for c in right),
        up=tuple(float(c) for c in up), origin=tuple(float(c) for c in origin), pixel=float(pixel),
    )
