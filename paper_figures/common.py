"""What every figure needs: reading run folders, picking frames, saving PNGs atomically."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from clfluid.io.atomic import atomic_write_bytes


def figure_error(msg):
    from paper_figures import FigureError

    return FigureError(msg)


def one(inputs: dict, role: str) -> Path:
    """The single run folder given for ``role``."""
    if role not in inputs or len(inputs[role]) != 1:
        raise figure_error(f"this figure needs exactly one stage for input '{role}', got {inputs.get(role)}")
    return inputs[role][0]


def run_record(folder: Path, kind=None) -> dict:
    path = Path(folder) / "run.json"
    if not path.is_file():
        raise figure_error(f"{folder}: no run.json; run its stage first")
    rec = json.loads(path.read_text())
    if kind is not None and rec.get("kind") != kind:
        raise figure_error(f"{path}: expected a {kind} record, got {rec.get('kind')!r}")
    return rec


def density(folder: Path, index: float) -> np.ndarray:
    """Frame ``index`` of a run folder (any frame format), a fractional index read as the
    linear blend of its two neighbours (as the interpolation does), (nz, ny, nx) float32."""
    return run_folder(folder).blend(index)


def frame_count(folder: Path) -> int:
    """How many frames a run folder holds."""
    return len(run_folder(folder))


def run_folder(folder: Path):
    """``folder`` as a :class:`~clfluid.io.run_folder.RunFolder` that holds frames."""
    from clfluid.io.formats import FrameError
    from clfluid.io.run_folder import RunFolder

    try:
        return RunFolder.with_frames(folder)
    except FrameError as exc:
        raise figure_error(str(exc)) from None


def column(d: np.ndarray) -> np.ndarray:
    """The depth-integrated density (ny, nx): what the camera sees through the slices."""
    return np.asarray(d, np.float64).sum(axis=0)


def interpolation_frame(rec: dict, options: dict) -> int:
    """The output frame a figure shows: ``options.t`` (nearest t) or ``options.frame``
    (an index, or a fraction in [0, 1) of the sequence)."""
    t = np.asarray(rec["t"])
    if "t" in options and options["t"] is not None:
        return int(np.argmin(np.abs(t - float(options["t"]))))
    f = options.get("frame", 0.5)
    if isinstance(f, float) and 0.0 <= f < 1.0:
        return int(round(f * (len(t) - 1)))
    return int(np.clip(int(f), 0, len(t) - 1))


def show_column(ax, img, vmax, title=None, cmap="magma"):
    ny, nx = img.shape
    ax.imshow(img, origin="lower", cmap=cmap, vmin=0.0, vmax=vmax, extent=(0, nx, 0, ny), interpolation="bilinear")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=8)


def draw_line(ax, pts, colour, label=None, marker="o"):
    pts = np.asarray(pts)
    ax.plot(pts[:, 0], pts[:, 1], "-", color=colour, lw=1.2, label=label)
    ax.plot(pts[:, 0], pts[:, 1], marker, color=colour, ms=2.2, lw=0)


def save(fig, path: Path, dpi=110) -> Path:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def save_json(obj, path: Path) -> Path:
    return atomic_write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode())


def pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
