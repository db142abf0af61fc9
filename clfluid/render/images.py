"""Rendered images on disk: linear OpenEXR and display-referred PNG.

* ``frame_NNNN.exr``: channels ``R``, ``G``, ``B``, ``A``, float32, premultiplied linear
  RGBA (OpenEXR's convention), ZIP compression; header attributes ``frame`` (int),
  ``cameraProjection`` (string), ``cameraYaw``, ``cameraElevation``, ``cameraZoom``,
  ``cameraFov`` (float, degrees), ``cameraOrigin``, ``cameraForward`` (V3f, voxels),
  ``volumeShape`` (V3i, (nz, ny, nx)), ``voxelSize`` (float, m) and ``clfluidRender``
  (a JSON string with the whole camera and frame record).
* ``frame_NNNN.png``: 8-bit sRGB RGBA with straight (un-premultiplied) alpha, the
  linear colour scaled by ``2**exposure`` and clipped to [0, 1] before the sRGB
  transfer; the same JSON record in a ``clfluid:render`` text chunk.

Both are written atomically (temporary name beside the target, then renamed).
:func:`read_exr` returns the linear RGBA, :func:`read_png` the display-referred RGBA
as floats in [0, 1] (:func:`srgb_to_linear` decodes the colour back to linear).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from clfluid.errors import ClfluidError
from clfluid.io.atomic import atomic_path
from clfluid.io import exr as exr_file

PNG_META_KEY = "clfluid:render"
EXR_CHANNELS = ("R", "G", "B", "A")


class ImageError(ClfluidError, ValueError):
    """An image file is missing or not in the layout written here."""


def _check_rgba(rgba):
    a = np.asarray(rgba)
    if a.ndim != 3 or a.shape[2] != 4:
        raise ValueError(f"rgba: expected an (height, width, 4) array, got shape {a.shape}")
    return np.ascontiguousarray(a, dtype=np.float32)


def linear_to_srgb(x):
    """The sRGB transfer (IEC 61966-2-1) of linear values, clipped to [0, 1] first."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def srgb_to_linear(v):
    """The inverse of :func:`linear_to_srgb` for values in [0, 1]."""
    v = np.asarray(v, dtype=np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def to_display(rgba, exposure=0.0) -> np.ndarray:
    """Premultiplied linear RGBA -> 8-bit sRGB RGBA with straight alpha, (H, W, 4) uint8.

    Colour is un-premultiplied where alpha > 0, scaled by ``2**exposure``, clipped and
    sRGB-encoded; alpha is kept (linear, as PNG stores it).
    """
    a = _check_rgba(rgba).astype(np.float64)
    alpha = np.clip(a[..., 3:4], 0.0, 1.0)
    rgb = np.where(alpha > 0, a[..., :3] / np.where(alpha > 0, alpha, 1.0), 0.0) * 2.0 ** float(exposure)
    out = np.concatenate([linear_to_srgb(rgb), alpha], axis=-1)
    return np.round(out * 255.0).astype(np.uint8)


def write_exr(path, rgba, meta: dict):
    """Write premultiplied linear ``rgba`` (H, W, 4) with the metadata record ``meta``
    (``frame`` and ``camera`` as made by :mod:`clfluid.render.runner`)."""
    import OpenEXR

    a = _check_rgba(rgba)
    cam = meta.get("camera", {})
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        "frame": int(meta.get("frame", -1)),
        "clfluidRender": json.dumps(meta, sort_keys=True),
    }
    if cam:
        header.update({
            "cameraProjection": str(cam["projection"]),
            "cameraYaw": float(cam["yaw_deg"]), "cameraElevation": float(cam["elevation_deg"]),
            "cameraZoom": float(cam["zoom"]), "cameraFov": float(cam["fov_deg"]),
            "cameraOrigin": np.asarray(cam["origin"], dtype=np.float32),
            "cameraForward": np.asarray(cam["forward"], dtype=np.float32),
            "volumeShape": np.asarray(cam["volume_shape_zyx"], dtype=np.int32),
        })
    if "voxel_size_m" in meta:
        header["voxelSize"] = float(meta["voxel_size_m"])
    channels = {c: np.ascontiguousarray(a[..., i]) for i, c in enumerate(EXR_CHANNELS)}
    return exr_file.write_exr(path, header, channels, what="image", error=ImageError)


def read_exr(path) -> np.ndarray:
    """The linear premultiplied RGBA (H, W, 4) float32 of an image written by :func:`write_exr`."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise ImageError(f"{path}: image file not found")
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            chans = f.channels()
            missing = [c for c in EXR_CHANNELS if c not in chans]
            if missing:
                raise ImageError(f"{path}: channels {missing} missing (has {sorted(chans)})")
            return np.stack([np.asarray(chans[c].pixels, dtype=np.float32) for c in EXR_CHANNELS], axis=-1)
    except ImageError:
        raise
    except Exception as exc:  # OpenEXR raises plain exceptions on truncated files
        raise ImageError(f"{path}: cannot read OpenEXR image ({exc})") from None


def read_exr_meta(path) -> dict:
    """The JSON record (camera, frame, ...) in the header of a :func:`write_exr` image."""
    import OpenEXR

    try:
        with OpenEXR.File(str(path), header_only=True) as f:
            text = f.header().get("clfluidRender")
    except Exception as exc:
        raise ImageError(f"{path}: cannot read OpenEXR header ({exc})") from None
    if text is None:
        raise ImageError(f"{path}: no clfluidRender header attribute")
    return json.loads(text)


def write_png(path, rgba, meta: dict, exposure=0.0):
    """Write the display transform of ``rgba`` (see :func:`to_display`) as an 8-bit RGBA
    PNG with ``meta`` as JSON in a text chunk; returns the uint8 pixels written."""
    import imageio.v3 as iio
    from PIL.PngImagePlugin import PngInfo

    px = to_display(rgba, exposure)
    info = PngInfo()
    info.add_text(PNG_META_KEY, json.dumps(meta, sort_keys=True))
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, px, extension=".png", plugin="pillow", pnginfo=info)
    return px


def read_png(path) -> np.ndarray:
    """A PNG's pixels as float32 (H, W, C) in [0, 1], display-referred (sRGB-encoded)."""
    import imageio.v3 as iio

    path = Path(path)
    if not path.is_file():
        raise ImageError(f"{path}: image file not found")
    try:
        px = iio.imread(path, extension=".png")
    except Exception as exc:
        raise ImageError(f"{path}: cannot read PNG ({exc})") from None
    scale = 65535.0 if px.dtype == np.uint16 else 255.0
    return px.astype(np.float32) / np.float32(scale)


def read_png_meta(path) -> dict:
    """The JSON record in the ``clfluid:render`` text chunk of a :func:`write_png` image."""
    from PIL import Image

    with Image.open(path) as im:
        text = im.text.get(PNG_META_KEY) if hasattr(im, "text") else None
    if text is None:
        raise ImageError(f"{path}: no {PNG_META_KEY} text chunk")
    return json.loads(text)
