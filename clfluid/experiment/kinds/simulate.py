"""``simulate``: a smoke simulation (``config``: a simulation YAML, plus ``set`` overrides)."""

from __future__ import annotations

from clfluid.config.simulation import SimulationConfig, simulation_config_from_dict
from clfluid.experiment.kinds import StageKind
from clfluid.sim.runner import NextCommands, run_simulation


class Simulate(StageKind):
    name = "simulate"
    description = "a smoke simulation"
    needs_config = True
    has_config = True
    resumable = True
    forms_families = True

    def config_schema(self):
        return SimulationConfig

    def load_config(self, data, src):
        return simulation_config_from_dict(data, src=src)

    def run(self, stage, plan, rt, *, resume, progress):
        # the same experiment again resumes an interrupted stage, and starts over a failed one
        again = NextCommands(resume=plan.command, restart=plan.command, start=plan.command)
        rec = run_simulation(stage.config, stage.folder, rt, resume=resume, overwrite=not resume, progress=progress,
                             label=stage.name, commands=again)
        t = rec["timings"]
        return {"compute_s": t["simulate_s"], "io_s": t["frame_io_s"], "frames": rec["frames"]["count"],
                "compile_s": t["compile_s"]}


KIND = Simulate()
