"""How far a candidate smoke field lies from a reference simulation, one frame at a time.

Every function takes density fields as NumPy arrays ``[z, y, x]`` (the layout of the
simulator's frames: z depth, y up, x along the wind) and works in float64. The
candidate is what stands in for the reference: an interpolation, a cross-fade
``(1 - t) D1 + t D2`` or one input alone.

* **image relative L1** ``sum |I - I_ref| / sum I_ref`` of the depth-integrated images
  ``I = sum_z D`` (what a camera looking along z sees, up to the transfer function);
* **3D relative L1** the same on the fields themselves;
* **IoU** of the smoke masks of the depth-integrated images, a pixel being smoke where
  ``I > MASK_FRACTION * max(I_ref)``: one threshold, taken from the reference, for both
  images, so a candidate that is the reference scaled by 0.5 loses the faint pixels
  (on the wind case of issue #13, today's paper-setting interpolation at t = 0.5 scores
  0.46 over frames 30..177 with this mask; a 3D mask at the same fraction gives 0.31, a
  2 % image mask 0.48);
* **centroid distance** between the density-weighted centres of the 3D fields, in cells;
* **mass ratio** ``sum D / sum D_ref`` (total smoke in the grid);
* **detail** ``hf(I) / hf(I_ref)``, where ``hf(I) = sum |I - G(I)| / sum I`` is the share of
  an image's smoke in its fine structure, ``G`` a Gaussian blur of ``DETAIL_SIGMA`` = 2
  pixels (cells of the reference's grid; edges reflected): under 1 a blurred or coarse
  candidate, over 1 a noisier one. Image L1 alone favours a blur that sits where the
  reference's smoke is on average; detail says what that costs.

A frame whose reference holds no smoke has no relative distance: those functions return
NaN there, and :func:`window_median` leaves NaN out.

The **mass-loss floor** of an in-between ``t`` is ``1 - ((1 - t) M1 + t M2) / M_ref``: how
much of the reference's smoke a mass-preserving blend of the inputs cannot supply (the
inputs' smoke that has left the grid). An interpolation that keeps the inputs' mass and
puts it exactly where the reference has it still scores about this much image L1 where the
floor is positive, so scores are reported beside it.
"""

from __future__ import annotations

import numpy as np

# a pixel is smoke where the depth-integrated density exceeds this fraction of the
# reference image's maximum (see iou)
MASK_FRACTION = 0.05
# standard deviation, in pixels of the depth-integrated image, of the blur whose
# residual the detail metric measures (see high_frequency)
DETAIL_SIGMA = 2.0

METRICS = ("image_l1", "volume_l1", "iou", "centroid_cells", "mass_ratio", "detail")
METRIC_LABELS = {
    "image_l1": "image rel. L1",
    "volume_l1": "3D rel. L1",
    "iou": "IoU",
    "centroid_cells": "centroid distance (cells)",
    "mass_ratio": "mass ratio",
    "detail": "detail (fine structure / the reference's)",
    "fold_fraction": "fold fraction",
}


def _field(a, name="field") -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 3:
        raise ValueError(f"{name}: expected a density field [z, y, x] (3 dimensions), got shape {a.shape}")
    return a


def _same_shape(a, ref):
    if a.shape != ref.shape:
        raise ValueError(f"candidate has shape {a.shape}, the reference {ref.shape}: fields must share a grid")


def depth_integrated(field) -> np.ndarray:
    """The image ``sum_z D`` (ny, nx) of a field ``[z, y, x]``."""
    return _field(field).sum(axis=0)


def rel_l1(candidate, reference) -> float:
    """``sum |A - R| / sum |R|`` of two arrays of one shape; NaN when ``R`` is all zero."""
    a = np.asarray(candidate, np.float64)
    r = np.asarray(reference, np.float64)
    _same_shape(a, r)
    norm = np.abs(r).sum()
    return float(np.abs(a - r).sum() / norm) if norm > 0 else float("nan")


def image_rel_l1(candidate, reference) -> float:
    """Relative L1 of the depth-integrated images of two fields ``[z, y, x]``."""
    return rel_l1(depth_integrated(candidate), depth_integrated(reference))


def volume_rel_l1(candidate, reference) -> float:
    """Relative L1 of two fields ``[z, y, x]``."""
    return rel_l1(_field(candidate, "candidate"), _field(reference, "reference"))


def smoke_mask(image, threshold) -> np.ndarray:
    """``image > threshold`` (boolean)."""
    return np.asarray(image) > threshold


def iou(candidate, reference, fraction=MASK_FRACTION) -> float:
    """Intersection over union of the smoke masks of the depth-integrated images.

    Both masks use the threshold ``fraction * max(I_ref)`` of the reference image; NaN
    when the reference holds no smoke.
    """
    a, r = depth_integrated(candidate), depth_integrated(reference)
    _same_shape(a, r)
    peak = r.max()
    if not peak > 0:
        return float("nan")
    ma, mr = smoke_mask(a, fraction * peak), smoke_mask(r, fraction * peak)
    union = np.logical_or(ma, mr).sum()
    return float(np.logical_and(ma, mr).sum() / union)


def centroid(field) -> np.ndarray:
    """Density-weighted centre ``(x, y, z)`` of a field ``[z, y, x]``, in cells (cell
    centres at integer positions); NaN for an empty field."""
    d = _field(field)
    m = d.sum()
    if not m > 0:
        return np.full(3, np.nan)
    return np.array([(d.sum(axis=(0, 1)) * np.arange(d.shape[2])).sum(),
                     (d.sum(axis=(0, 2)) * np.arange(d.shape[1])).sum(),
                     (d.sum(axis=(1, 2)) * np.arange(d.shape[0])).sum()]) / m


def centroid_distance(candidate, reference) -> float:
    """Euclidean distance between the centroids of two fields, in cells."""
    a, r = _field(candidate, "candidate"), _field(reference, "reference")
    _same_shape(a, r)
    return float(np.linalg.norm(centroid(a) - centroid(r)))


def mass(field) -> float:
    """Total smoke ``sum D`` of a field."""
    return float(_field(field).sum())


def mass_ratio(candidate, reference) -> float:
    """``sum D / sum D_ref``; NaN when the reference holds no smoke."""
    m_ref = mass(reference)
    return mass(candidate) / m_ref if m_ref > 0 else float("nan")


def high_frequency(image, sigma=DETAIL_SIGMA) -> float:
    """``sum |I - G(I)| / sum I`` of an image (2D, float): the share of its smoke in
    structure finer than the Gaussian blur ``G`` of ``sigma`` pixels; NaN for an image
    without smoke."""
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise ValueError(f"image: expected a 2D image, got shape {img.shape}")
    total = img.sum()
    if not total > 0:
        return float("nan")
    # here, not at the top: SciPy costs 0.4 s of import, and `clfluid run --list` imports
    # this module (the validate and family_study stage kinds) without scoring anything
    from scipy import ndimage

    return float(np.abs(img - ndimage.gaussian_filter(img, sigma, mode="reflect")).sum() / total)


def detail(candidate, reference, sigma=DETAIL_SIGMA) -> float:
    """``hf(I) / hf(I_ref)`` of the depth-integrated images (:func:`high_frequency`);
    NaN when either image holds no smoke or the reference has no fine structure."""
    a, ref = _field(candidate, "candidate"), _field(reference, "reference")
    _same_shape(a, ref)
    h_ref = high_frequency(ref.sum(axis=0), sigma)
    return high_frequency(a.sum(axis=0), sigma) / h_ref if h_ref > 0 else float("nan")


class Reference:
    """A reference frame with what every candidate is compared against computed once:
    its image, norms, mask and centroid (:func:`frame_metrics` of several candidates)."""

    def __init__(self, field, fraction=MASK_FRACTION):
        self.field = _field(field, "reference")
        self.image = self.field.sum(axis=0)
        self.mass = float(self.image.sum())
        self.image_norm = float(np.abs(self.image).sum())
        self.volume_norm = float(np.abs(self.field).sum())
        self.threshold = fraction * self.image.max()
        self.mask = smoke_mask(self.image, self.threshold)
        self.centroid = _centroid_of(self.image, self.field.sum(axis=(1, 2)))
        self.high_frequency = high_frequency(self.image)

    @property
    def shape(self):
        return self.field.shape


def _centroid_of(image, depth_profile) -> np.ndarray:
    """:func:`centroid` from the image ``sum_z D`` and the profile ``sum_{y,x} D``: two
    passes over a field instead of four (the fields of the locomotive case are 4 M cells)."""
    m = image.sum()
    if not m > 0:
        return np.full(3, np.nan)
    return np.array([(image.sum(axis=0) * np.arange(image.shape[1])).sum(),
                     (image.sum(axis=1) * np.arange(image.shape[0])).sum(),
                     (depth_profile * np.arange(depth_profile.size)).sum()]) / m


def frame_metrics(candidate, reference) -> dict:
    """Every metric of :data:`METRICS` for one frame; ``reference`` an array or a
    :class:`Reference`. The same numbers as the single-metric functions."""
    ref = reference if isinstance(reference, Reference) else Reference(reference)
    a = _field(candidate, "candidate")
    _same_shape(a, ref.field)
    nan = float("nan")
    img = a.sum(axis=0)
    empty = not ref.mass > 0
    if empty or not ref.threshold > 0:
        overlap = nan
    else:
        mask = smoke_mask(img, ref.threshold)
        overlap = float(np.logical_and(mask, ref.mask).sum() / np.logical_or(mask, ref.mask).sum())
    diff = np.subtract(a, ref.field)
    np.abs(diff, out=diff)
    return {
        "image_l1": float(np.abs(img - ref.image).sum() / ref.image_norm) if ref.image_norm > 0 else nan,
        "volume_l1": float(diff.sum() / ref.volume_norm) if ref.volume_norm > 0 else nan,
        "iou": overlap,
        "centroid_cells": float(np.linalg.norm(_centroid_of(img, a.sum(axis=(1, 2))) - ref.centroid)),
        "mass_ratio": float(img.sum()) / ref.mass if not empty else nan,
        "detail": high_frequency(img) / ref.high_frequency if ref.high_frequency > 0 else nan,
    }


def crossfade(first, second, t) -> np.ndarray:
    """``(1 - t) D1 + t D2`` in float64: the blend without any deformation."""
    a, b = _field(first, "first"), _field(second, "second")
    _same_shape(a, b)
    return (1.0 - t) * a + t * b


def mass_loss_floor(m_first, m_second, m_reference, t):
    """``1 - ((1 - t) M1 + t M2) / M_ref``, element-wise over frames (NaN where
    ``M_ref`` is 0)."""
    m1, m2, mr, t = (np.asarray(x, np.float64) for x in (m_first, m_second, m_reference, t))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 1.0 - ((1.0 - t) * m1 + t * m2) / mr
    return np.where(mr > 0, out, np.nan)


def window_median(values, frames, window):
    """Median of ``values`` over the frames in ``window = (first, last)`` (inclusive),
    NaN and None left out; None when no value is left.

    ``values[i]`` belongs to frame ``frames[i]``.
    """
    lo, hi = window
    if len(values) != len(frames):
        raise ValueError(f"{len(values)} values for {len(frames)} frames")
    picked = [float(v) for v, f in zip(values, frames) if lo <= f <= hi and v is not None and np.isfinite(v)]
    return float(np.median(picked)) if picked else None


__all__ = ["DETAIL_SIGMA", "MASK_FRACTION", "METRICS", "METRIC_LABELS", "centroid", "centroid_distance", "crossfade",
           "depth_integrated", "detail", "frame_metrics", "high_frequency", "image_rel_l1", "iou", "mass", "mass_loss_floor",
           "mass_ratio", "Reference", "rel_l1", "smoke_mask", "volume_rel_l1", "window_median"]
