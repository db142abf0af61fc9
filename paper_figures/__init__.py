"""The paper's figures, drawn from saved run folders only (they never simulate or render).

``draw_figure(name, inputs, options, out)`` is what ``clfluid run`` (figure stages) and
``clfluid figures`` call: ``inputs`` maps each role of the figure to the run folders of the
stages it names, ``options`` comes from the stage entry, and the figure is written into
the folder ``out`` as ``NAME.png`` (plus ``NAME.json`` with the numbers it shows).
"""

from __future__ import annotations

from pathlib import Path

from clfluid.errors import ExperimentError

FIGURES = {
    "overview": "paper_figures.overview",        # Fig. 1
    "deformation": "paper_figures.deformation",  # Fig. 2
    "strip": "paper_figures.strip",              # Fig. 3 and 4: rendered frames side by side
    "compare": "paper_figures.compare",          # the interpolation against the simulation it replaces
    "validation": "paper_figures.validation",    # the validation study's cases, one row each
    "density": "paper_figures.density",          # the family-density study: error against the spacing
    "family_plane": "paper_figures.family_plane",  # in-betweens on a 2D family's plane beside held-out members
}


class FigureError(ExperimentError):
    """A figure's inputs are missing or not what it needs."""


def draw_figure(name: str, inputs: dict, options: dict, out) -> list[Path]:
    import importlib

    if name not in FIGURES:
        raise FigureError(f"unknown figure {name!r}; expected one of {sorted(FIGURES)}")
    module = importlib.import_module(FIGURES[name])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return module.draw({k: [Path(p) for p in v] for k, v in inputs.items()}, dict(options or {}), out, name=name)
