"""The paper's figures, drawn from saved run folders only (they never simulate or render).

``draw_figure(name, inputs, options, out)`` is what ``clfluid run`` (figure stages) and
``clfluid figures`` call: ``inputs`` maps each role of the figure to the run folders of the
stages it names, ``options`` comes from the stage entry, and the figure is written into
the folder ``out`` as ``NAME.png`` (plus ``NAME.json`` with the numbers it shows).
"""

from __future__ import annotations

import importlib
from pathlib import Path

from clfluid.config.experiment import FIGURES as FIGURE_NAMES
from clfluid.errors import ExperimentError

#: figure name -> the module that draws it (the names: the experiment schema's, one list)
FIGURES = {name: f"{__name__}.{name}" for name in FIGURE_NAMES}


class FigureError(ExperimentError):
    """A figure's inputs are missing or not what it needs."""


def draw_figure(name: str, inputs: dict, options: dict, out) -> list[Path]:
    if name not in FIGURES:
        raise FigureError(f"unknown figure {name!r}; expected one of {sorted(FIGURES)}")
    module = importlib.import_module(FIGURES[name])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return module.draw({k: [Path(p) for p in v] for k, v in inputs.items()}, dict(options or {}), out, name=name)
