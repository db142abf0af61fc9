"""Matplotlib layouts of rendered frames: a labelled strip and a labelled grid.

Images are (H, W, 3|4) arrays, uint8 or floats in [0, 1] shown as they are
(display-referred: PNG pixels or :func:`clfluid.render.images.read_png`), or paths to
PNG files. A linear EXR image should go through
:func:`clfluid.render.images.to_display` first. The functions build a
``matplotlib.figure.Figure`` without pyplot (no backend or window involved) and return
it; the caller saves it (``fig.savefig(path, dpi=...)``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from clfluid.render.images import read_png


def _image(img):
    if isinstance(img, (str, Path)):
        img = read_png(img)
    a = np.asarray(img)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"images: expected (height, width, 3 or 4) arrays or PNG paths, got shape {a.shape}")
    if a.dtype == np.uint8:
        return a
    return np.clip(a.astype(np.float32), 0.0, 1.0)


def _labels(labels, n, what="labels"):
    if labels is None:
        return [None] * n
    labels = list(labels)
    if len(labels) != n:
        raise ValueError(f"{what}: expected {n} labels, got {len(labels)}")
    return labels


def grid(images, rows, cols, labels=None, *, row_labels=None, col_labels=None, title=None,
         panel_width=2.0, fontsize=9, background="white", label_colour="black"):
    """Lay out ``images`` row by row in a ``rows x cols`` grid.

    Parameters
    ----------
    images : sequence of arrays or PNG paths, at most rows * cols
        Empty cells (fewer images than cells) stay blank.
    rows, cols : int >= 1
    labels : sequence of str, one per image, optional
        Shown under each panel (e.g. ``"t = 0.25"``, ``"frame 40"``).
    row_labels, col_labels : sequences of str, optional
        Shown left of each row and above each column.
    title : str, optional
    panel_width : float
        Width of one panel, inches; the height follows the first image's aspect.
    fontsize : float, points
    background, label_colour : matplotlib colours

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    for name, v in (("rows", rows), ("cols", cols)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name}: expected an integer >= 1, got {v!r}")
    imgs = [_image(i) for i in images]
    if not imgs:
        raise ValueError("images: expected at least one image")
    if len(imgs) > rows * cols:
        raise ValueError(f"images: {len(imgs)} images do not fit a {rows} x {cols} grid")
    labels = _labels(labels, len(imgs))
    row_labels = _labels(row_labels, rows, "row_labels")
    col_labels = _labels(col_labels, cols, "col_labels")
    h0, w0 = imgs[0].shape[:2]
    panel_h = panel_width * h0 / w0
    label_h = (fontsize / 72.0) * 1.8 if any(lbl is not None for lbl in labels) else 0.0
    top = (fontsize / 72.0) * (2.2 if title else 0.0) + ((fontsize / 72.0) * 1.6 if any(c is not None for c in col_labels) else 0.0)
    left = (fontsize / 72.0) * 2.0 if any(r is not None for r in row_labels) else 0.0
    pad = 0.06
    fig_w = left + cols * panel_width + (cols + 1) * pad
    fig_h = top + rows * (panel_h + label_h) + (rows + 1) * pad
    fig = Figure(figsize=(fig_w, fig_h), facecolor=background)
    for idx in range(rows * cols):
        r, c = divmod(idx, cols)
        x0 = (left + pad + c * (panel_width + pad)) / fig_w
        y0 = 1.0 - (top + pad + r * (panel_h + label_h + pad) + panel_h) / fig_h
        ax = fig.add_axes((x0, y0, panel_width / fig_w, panel_h / fig_h))
        ax.set_axis_off()
        if idx < len(imgs):
            ax.imshow(imgs[idx], interpolation="antialiased")
            if labels[idx] is not None:
                ax.text(0.5, -0.04, str(labels[idx]), transform=ax.transAxes, ha="center", va="top",
                        fontsize=fontsize, color=label_colour)
        if r == 0 and col_labels[c] is not None:
            ax.text(0.5, 1.03, str(col_labels[c]), transform=ax.transAxes, ha="center", va="bottom",
                    fontsize=fontsize, color=label_colour)
        if c == 0 and row_labels[r] is not None:
            ax.text(-0.04, 0.5, str(row_labels[r]), transform=ax.transAxes, ha="right", va="center",
                    rotation=90, fontsize=fontsize, color=label_colour)
    if title:
        fig.suptitle(title, fontsize=fontsize * 1.2, color=label_colour, y=1.0 - 0.3 * (fontsize / 72.0) / fig_h)
    return fig


def strip(images, labels=None, *, title=None, panel_width=2.0, fontsize=9, background="white",
          label_colour="black"):
    """One row of ``images`` with optional ``labels`` under each (see :func:`grid`)."""
    imgs = list(images)
    return grid(imgs, 1, max(len(imgs), 1), labels, title=title, panel_width=panel_width,
                fontsize=fontsize, background=background, label_colour=label_colour)
