"""The guide of an interpolation, simulated for the user (``clfluid interpolate
--guide-grid NX,NY,NZ``; :mod:`clfluid.deform.guide` says what a guide does).

The guide's simulation config is derived from the inputs' own (their run.json, as
resolved when they ran):

* the target parameter: every number in which the inputs' configs differ (their names and
  output settings aside: the first input's) is blended with
  the interpolation's weights, ``(1 - t, t)`` for two inputs at a constant ``t``, the
  members' weights for a family point (lists element by element); anything else in which
  they differ is refused, naming the key;
* the grid: the resolution asked for, over the inputs' box (one cell size on every axis,
  coarser than the inputs');
* the time step scaled with the cell size (the same Courant number) and rounded so that
  the guide covers the same simulated time, a frame saved every step; a probe given as a
  cell is moved to the same place on the guide's grid.
"""

from __future__ import annotations

from pathlib import Path

from clfluid.config.interpolation import InterpolationConfig
from clfluid.config.loader import ConfigError, drop_unread, to_dict
from clfluid.config.simulation import SimulationConfig, simulation_config_from_dict
from clfluid.io.run_folder import RUN_JSON, RunFolder, config_hash

#: the rounding slack (relative) of the half-cell fit of the guide's grid to the box and of "coarser"
CELL_TOLERANCE = 1e-6
#: top-level keys that are not the physics: the first input's are taken as they are
NOT_BLENDED = ("name", "output")


def _weights(cfg: InterpolationConfig, src):
    """``[(run folder, weight), ...]`` of the interpolation's inputs."""
    if cfg.inputs.members is not None:
        return [(m.run, m.weight) for m in cfg.inputs.members]
    if cfg.t.kind != "constant":
        raise ConfigError(src, "t", f"a guide is one simulation, of one target parameter: expected a constant t, "
                                    f"got kind {cfg.t.kind!r}")
    t = cfg.t.value
    return [(cfg.inputs.first, 1.0 - t), (cfg.inputs.second, t)]


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def blend_configs(configs: list, weights: list, key: str = "", src="<config>"):
    """The weighted blend of resolved configs: equal values kept, numbers (and lists of
    numbers) blended, any other difference refused (a ``ConfigError`` naming the key)."""
    first = configs[0]
    if all(c == first for c in configs[1:]):
        return first
    if all(isinstance(c, dict) for c in configs):
        keys = list(first)
        if any(list(c) != keys for c in configs[1:]):
            raise ConfigError(src, f"inputs ({key or 'config'})", "the inputs' simulation configs have different keys")
        return {k: blend_configs([c[k] for c in configs], weights, f"{key}.{k}" if key else k, src) for k in keys}
    if all(isinstance(c, list) for c in configs) and len({len(c) for c in configs}) == 1:
        return [blend_configs([c[i] for c in configs], weights, f"{key}.{i}", src) for i in range(len(first))]
    if all(_is_number(c) for c in configs):
        value = sum(w * float(c) for c, w in zip(configs, weights))
        return int(round(value)) if all(isinstance(c, int) for c in configs) and value == round(value) else value
    raise ConfigError(src, f"inputs ({key})", f"the inputs' simulations differ in {key} ({', '.join(map(repr, configs))}), "
                                              "which has no in-between value for a guide to simulate")


def guide_simulation(cfg: InterpolationConfig, resolution, src="<config>") -> SimulationConfig:
    """The simulation config of the guide of ``cfg`` on ``resolution`` ``(nx, ny, nz)``."""
    runs = _weights(cfg, src)
    configs = []
    for run, _ in runs:
        folder = RunFolder(run)
        if not folder.has_record() or folder.record.get("kind") != "simulation":
            raise ConfigError(src, "inputs", f"{run}: a guide is derived from the inputs' simulations, and this is "
                                             f"not a simulation's run folder (no {RUN_JSON} of kind simulation)")
        configs.append(folder.record["config"])
    data = blend_configs([{k: v for k, v in c.items() if k not in NOT_BLENDED} for c in configs],
                         [w for _, w in runs], src=src)
    data.update({k: configs[0][k] for k in NOT_BLENDED if k in configs[0]})
    grid = data["grid"]
    n, h = [int(v) for v in grid["resolution"]], float(grid["cell_size"])
    ng = [int(v) for v in resolution]
    if len(ng) != 3 or min(ng) < 2:
        raise ConfigError("--guide-grid", "NX,NY,NZ", f"expected three cell counts of at least 2, got {resolution!r}")
    box = [c * h for c in n]
    # cubic cells of the x axis's size; every axis must then cover the box to within half
    # a cell, as the guide is checked when it is read (clfluid.deform.guide.Guide)
    hg = box[0] / ng[0]
    if any(abs(c * hg - b) > 0.5 * hg * (1 + CELL_TOLERANCE) for c, b in zip(ng, box)):
        keep = ", ".join(str(max(2, round(c * ng[0] / n[0]))) for c in n)
        raise ConfigError("--guide-grid", "NX,NY,NZ",
                          f"the guide covers the inputs' box of {' x '.join(f'{b:g}' for b in box)} m with cubic "
                          f"cells, so its grid keeps the inputs' proportions {tuple(n)} to within half a cell: "
                          f"got {tuple(ng)} (e.g. {keep})")
    if not hg > h * (1 + CELL_TOLERANCE):
        raise ConfigError("--guide-grid", "NX,NY,NZ", f"expected a grid coarser than the inputs' {tuple(n)}, got {tuple(ng)}")
    t = data["time"]
    duration = float(t["dt"]) * int(t["steps"])
    steps = max(1, round(duration / (float(t["dt"]) * hg / h)))
    data["grid"] = {**grid, "resolution": ng, "cell_size": hg}
    data["time"] = {**t, "dt": duration / steps, "steps": steps, "save_every": 1}
    probe = data.get("probe") or {}
    if probe.get("cell") is not None:
        data["probe"] = {**probe, "cell": [min(int((c + 0.5) * g / f), g - 1) for c, g, f in zip(probe["cell"], ng, n)]}
    data["name"] = f"{data.get('name', 'simulation')}_guide"
    return simulation_config_from_dict(drop_unread(SimulationConfig, data), src=f"the guide of {src}")


def guide_folder(out) -> Path:
    """Where ``clfluid interpolate --out OUT --guide-grid ...`` keeps its guide: beside OUT."""
    out = Path(out)
    return out.with_name(f"{out.name}-guide")


def run_guide(cfg: InterpolationConfig, resolution, out, rt, *, src="<config>", progress=True) -> Path:
    """Simulate the guide of ``cfg`` on ``resolution`` into ``out`` (kept as it is when it
    holds a complete run of the same config); returns ``out``."""
    from clfluid.sim.runner import resolve_schedules, run_simulation   # local: the simulator loads pyopencl

    sim = guide_simulation(cfg, resolution, src)
    out = Path(out)
    folder = RunFolder(out)
    if folder.has_record():
        rec = folder.record
        if rec.get("status") == "complete" and rec.get("config_hash") == config_hash(to_dict(resolve_schedules(sim))):
            return out
    run_simulation(sim, out, rt, overwrite=True, progress=progress, label=f"guide {out.name}")
    return out
