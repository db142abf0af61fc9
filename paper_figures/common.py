"""What every figure needs: reading run folders, picking frames, saving PNGs atomically."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
from PIL import Image

from clfluid.config.interpolation import InterpolationConfig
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


def method_label(rec: dict) -> str:
    """What an interpolation's ``run.json`` record ran, in words, for a title: whose method
    (clfluid's default, the paper's, or neither), its centre lines, its deformation and which frames
    it blends, e.g. "clfluid's default: tracked centre curves, the tube map, frames of the
    same simulated time"."""
    default = InterpolationConfig()
    cfg = rec.get("config")
    if not cfg:
        return "Interpolation"
    lines_cfg = cfg.get("centre_lines") or {}
    deform = cfg.get("deformation") or {}
    method = deform.get("method", "mls")          # records from before the tube map were all MLS
    space = deform.get("space", default.deformation.space)
    lines = (lines_cfg.get("auto") or {}).get("method", "rows") if lines_cfg.get("first", "auto") == "auto" else None
    speed = (cfg.get("speed") or {}).get("mode", default.speed.mode)
    if (method, space, lines, speed) == (default.deformation.method, default.deformation.space,
                                         default.centre_lines.auto.method, default.speed.mode):
        who = "clfluid's default"
    elif method == "mls" and deform.get("variant", "rigid") == "rigid" and lines == "rows":
        who = "The paper's method"
    else:
        who = "Interpolation"
    curves = {"track": "tracked centre curves", "rows": "row-by-row centre lines"}.get(lines, "given centre lines")
    if method == "tube":
        deformation = "the 3D tube map" if space == "volume" else "the tube map"
    else:
        deformation = f"the {deform.get('variant', 'rigid')} MLS map"
    pairing = {"none": "frames of the same simulated time", "paper": "D1 played at v2/v1 its speed",
               "interpolated": "both played at the in-between speed"}.get(speed, f"speed.mode {speed}")
    return f"{who}: {curves}, {deformation}, {pairing}"


def save(fig, path: Path, dpi=110) -> Path:
    """Write ``fig`` as a PNG whose Description (a PNG text chunk) holds every word the
    figure shows, so what an image says can be read back without looking at it."""
    import matplotlib.pyplot as plt   # matplotlib only once drawing (pyplot() has chosen the Agg backend)
    from matplotlib.text import Text

    words = [t.get_text() for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Description": "\n".join(words)})
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def figure_words(png: Path) -> str:
    """The words a PNG written by :func:`save` shows, one text item a line ('' for another PNG)."""
    with Image.open(png) as im:
        return im.text.get("Description", "")


def save_json(obj, path: Path) -> Path:
    return atomic_write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode())


def pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
