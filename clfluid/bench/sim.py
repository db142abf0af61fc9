"""``clfluid bench sim``: ms per step by stage on the paper's grids, as printed figures.

For each grid: a plume with wind is run for ``--warmup`` untimed steps (so the solver
sees a developed, warm-started flow), then ``--steps`` timed steps. Printed per grid:
median ms per step by stage, solver iterations, Mcell/s, max |div u| after projection
in cells per step (the quantity Mantaflow's default CG accuracy of 1e-3 bounds), the
projected time for the paper's 180 steps, and the step time in units of a copy kernel
measured in the same run (memory-bandwidth yardstick).
"""

from __future__ import annotations

import statistics
import time

import pyopencl.array as cla
from tqdm import tqdm

from clfluid.bench.bandwidth import copy_bandwidth
from clfluid.bench.table import print_table
from clfluid.cl import get_runtime
from clfluid.cl.memory import check_fits
from clfluid.cl.profile import KernelProfile
from clfluid.config.loader import ConfigError
from clfluid.config.simulation import simulation_config_from_dict
from clfluid.io.run_folder import write_json
from clfluid.reference.advect import advect_scalar as ref_advect
from clfluid.sim.simulation import STAGES, Simulation, memory_estimate

PAPER_GRIDS = [(100, 100, 50), (200, 200, 100)]
PAPER_STEPS = 180
# Minimal device traffic of one step, in whole-grid float32 fields: advection reads
# u, v, w, D, T and writes them (10), the sources/forces pass reads D, T and updates
# u, v, w (~8), one projection iteration is counted separately as ~10 fields per
# multigrid-preconditioned CG iteration. Used only to express time as a bandwidth fraction.
FIELDS_PER_STEP_NO_SOLVER = 18
FIELDS_PER_CG_ITERATION = 10


def bench_config(res, tolerance=None, velocity_trace=None):
    """The wind plume of ``experiments/simulations/wind_paper.yaml`` at resolution ``res``:
    the same 0.96 m wide box and source, the inflow wind ramping from 0 to 0.6 m/s over
    3.6 s, dt = 2.08 h s (0.02 s at the paper's grid, 180 steps for the ramp), so every
    grid sees the same flow in cells per step. ``velocity_trace`` sets
    ``advection.velocity_trace`` (None: the schema's default)."""
    nx, ny, nz = res
    h = 0.96 / nx
    data = {
        "name": f"bench_{nx}x{ny}x{nz}",
        "grid": {"resolution": [nx, ny, nz], "cell_size": h},
        "time": {"dt": 0.02 * 100 / nx, "steps": 100000},
        "boundaries": {"xlo": "wall", "xhi": "open", "ylo": "wall", "yhi": "open", "zlo": "wall", "zhi": "wall"},
        "fluid": {"buoyancy_beta": 2.0, "vorticity_epsilon": 0.25},
        "wind": {"mode": "inflow", "strength": {"kind": "ramp", "start": 0.0, "end": 0.6, "t0": 0.0, "t1": 3.6}},
        "sources": [{"shape": "sphere", "centre": [0.3, 0.1, nz * h / 2], "radius": 0.06,
                     "density_rate": 4.0, "temperature": 1.0}],
        "pressure": {"tolerance": 1e-3 if tolerance is None else tolerance, "max_iterations": 100},
    }
    if velocity_trace is not None:
        data["advection"] = {"velocity_trace": velocity_trace}
    return simulation_config_from_dict(data, src="bench")


def bench_grid(rt, res, *, steps, warmup, tolerance=None, velocity_trace=None, progress=True) -> dict:
    cfg = bench_config(res, tolerance, velocity_trace)
    sim = Simulation(cfg, rt)
    for _ in tqdm(range(warmup), desc=f"warm-up {res}", disable=not progress, leave=False):
        sim.step()
    per_stage = {s: [] for s in STAGES}
    totals, iters, divs = [], [], []
    for _ in tqdm(range(steps), desc=f"timed {res}", disable=not progress, leave=False):
        before = dict(sim.timer.totals)
        t0 = time.perf_counter()
        rec = sim.step()
        totals.append(time.perf_counter() - t0)
        for s in STAGES:
            per_stage[s].append(sim.timer.totals[s] - before[s])
        iters.append(rec.iterations)
        divs.append(sim.solver.max_divergence(sim.u, sim.v, sim.w) * cfg.time.dt / cfg.grid.cell_size)
    med = statistics.median(totals)
    ratio = numpy_ratio(rt, sim)
    nx, ny, nz = res
    ncells = nx * ny * nz
    return {
        "resolution": list(res),
        "ms_per_step": 1e3 * med,
        "stages_ms": {s: 1e3 * statistics.median(v) for s, v in per_stage.items()},
        "iterations_median": statistics.median(iters),
        "iterations_max": max(iters),
        "max_div_cells_per_step": max(divs),
        "mcells_per_s": ncells / med / 1e6,
        "projected_180_steps_s": PAPER_STEPS * med,
        "tolerance": cfg.pressure.tolerance,
        "velocity_trace": cfg.advection.resolved_velocity_trace(),
        "ncells": ncells,
        "numpy_reference": ratio,
    }


def numpy_ratio(rt, sim, repeats=3) -> dict:
    """Advection of one scalar: the kernel versus the NumPy reference, same data, same run."""
    q = rt.queue
    cfg = sim.config
    host = [a.get() for a in (sim.density, sim.u, sim.v, sim.w)]
    out = cla.empty_like(sim.density)
    kernel_t, numpy_t = [], []
    for _ in range(repeats):
        q.finish()
        t0 = time.perf_counter()
        sim.advector.advect_scalar(sim.density, sim.u, sim.v, sim.w, cfg.time.dt, out=out)
        q.finish()
        kernel_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref_advect(*host, cfg.time.dt, cfg.grid.cell_size)
        numpy_t.append(time.perf_counter() - t0)
    k, n = statistics.median(kernel_t), statistics.median(numpy_t)
    return {"advect_scalar_kernel_ms": 1e3 * k, "advect_scalar_numpy_ms": 1e3 * n, "speedup": n / k}


def _table(results, bw):
    lines = [f"copy-kernel bandwidth (same run): {bw:.1f} GB/s", ""]
    head = (f"{'grid (nx,ny,nz)':>16} {'ms/step':>8} {'advect':>7} {'sources':>7} {'forces':>7} {'project':>7} "
            f"{'checks':>6} {'CG it':>6} {'max|div|':>9} {'Mcell/s':>8} {'BW frac':>7} {'180 st (s)':>10}")
    lines.append(head)
    lines.append("-" * len(head))
    for r in results:
        field_s = r["ncells"] * 4 * 2 / (bw * 1e9)      # time to copy one field at copy bandwidth
        fields = FIELDS_PER_STEP_NO_SOLVER + FIELDS_PER_CG_ITERATION * r["iterations_median"]
        frac = fields * field_s / (r["ms_per_step"] / 1e3) / 2
        st = r["stages_ms"]
        lines.append(
            f"{str(tuple(r['resolution'])):>16} {r['ms_per_step']:8.1f} {st['advection']:7.1f} {st['sources']:7.1f} "
            f"{st['forces']:7.1f} {st['projection']:7.1f} {st['checks']:6.1f} {r['iterations_median']:6.1f} "
            f"{r['max_div_cells_per_step']:9.2e} {r['mcells_per_s']:8.1f} {frac:7.2f} {r['projected_180_steps_s']:10.1f}"
        )
    lines.append("")
    for r in results:
        n = r["numpy_reference"]
        lines.append(f"advection of one scalar at {tuple(r['resolution'])}: kernel {n['advect_scalar_kernel_ms']:.1f} ms, "
                     f"NumPy reference {n['advect_scalar_numpy_ms']:.0f} ms: {n['speedup']:.0f}x")
    traces = sorted({r["velocity_trace"] for r in results})
    lines += ["", "ms are medians over the timed steps (advection.velocity_trace: " + ", ".join(traces)
              + "); max|div| is after projection, in cells per step "
              "(Mantaflow's default CG accuracy bounds it by 1e-3); BW frac = modelled minimal traffic "
              f"({FIELDS_PER_STEP_NO_SOLVER} fields + {FIELDS_PER_CG_ITERATION} per CG iteration, read+write) "
              "over step time, relative to the copy kernel."]
    return "\n".join(lines)


def profile_grid(res, *, device, steps, warmup, tolerance=None, velocity_trace=None, progress=True) -> dict:
    """Per-kernel device time over ``steps`` steps (after ``warmup``), from OpenCL
    profiling events on a profiling queue of its own: launches, ms and buffer bytes
    per step for each kernel, the device's busy time (union of the kernels' intervals)
    against the step's wall time, and the blocking read-backs per step."""
    rt = get_runtime(device, profiling=True)
    sim = Simulation(bench_config(res, tolerance, velocity_trace), rt)
    for _ in tqdm(range(warmup), desc=f"warm-up {res} (profile)", disable=not progress, leave=False):
        sim.step()
    rt.queue.finish()
    iters = []
    with KernelProfile() as prof:
        t0 = time.perf_counter()
        for _ in tqdm(range(steps), desc=f"profiled {res}", disable=not progress, leave=False):
            iters.append(sim.step().iterations)
        rt.queue.finish()
        wall = time.perf_counter() - t0
    kernels = {name: {"launches_per_step": st.launches / steps, "ms_per_step": st.ns / 1e6 / steps,
                      "bytes_per_step": st.bytes / steps}
               for name, st in prof.kernels().items()}
    busy = prof.busy_ns() / 1e6 / steps
    return {"resolution": list(res), "steps": steps, "wall_ms_per_step": 1e3 * wall / steps,
            "device_busy_ms_per_step": busy, "kernels": kernels,
            "launches_per_step": sum(k["launches_per_step"] for k in kernels.values()),
            "read_backs_per_step": prof.read_backs / steps,
            "read_back_ms_per_step": 1e3 * prof.read_back_s / steps,
            "iterations_mean": sum(iters) / steps}


def _profile_table(p, bw):
    step = p["wall_ms_per_step"]
    print(f"\nprofile at {tuple(p['resolution'])}, {p['steps']} steps, {p['iterations_mean']:.1f} CG iterations "
          f"a step: {step:.1f} ms/step wall, device busy {p['device_busy_ms_per_step']:.1f} ms "
          f"({p['launches_per_step']:.0f} launches), idle between launches "
          f"{step - p['device_busy_ms_per_step']:.1f} ms; {p['read_backs_per_step']:.1f} blocking read-backs "
          f"a step ({p['read_back_ms_per_step']:.1f} ms of host time)")
    rows = sorted(({"name": k, **v} for k, v in p["kernels"].items()), key=lambda r: -r["ms_per_step"])
    for r in rows:
        r["share"] = r["ms_per_step"] / step
        r["gbs"] = r["bytes_per_step"] / (r["ms_per_step"] / 1e3) / 1e9 if r["ms_per_step"] > 0 else 0.0
        r["bw_frac"] = r["gbs"] / bw
        r["us_per_launch"] = 1e3 * r["ms_per_step"] / r["launches_per_step"]
    print_table([("kernel", "<34", "name"), ("launch/st", "9.1f", "launches_per_step"),
                 ("ms/step", "8.2f", "ms_per_step"), ("share", "6.1%", "share"),
                 ("us/launch", "9.1f", "us_per_launch"), ("GB/s", "6.1f", "gbs"), ("BW frac", "7.2f", "bw_frac")],
                rows)
    print("GB/s: the sizes of a launch's buffer arguments, each counted once, over its device time; "
          "BW frac: that over the copy kernel's bandwidth")


def parse_resolutions(texts):
    """``["100,100,50", ...]`` -> ``[(100, 100, 50), ...]``; ConfigError on a bad one."""
    grids = []
    for text in texts:
        try:
            nx, ny, nz = (int(s) for s in text.split(","))
        except ValueError:
            raise ConfigError("--resolution", None, f"expected NX,NY,NZ integers, got {text!r}") from None
        grids.append((nx, ny, nz))
    return grids


def main(args) -> int:
    rt = get_runtime(args.device)
    grids = parse_resolutions(args.resolution) if args.resolution else PAPER_GRIDS
    for g in grids:                  # every grid checked before the first one runs
        check_fits(memory_estimate(bench_config(g, args.tolerance, args.velocity_trace)), rt,
                   hint="use a smaller --resolution")
    bw = copy_bandwidth(rt)
    results = [bench_grid(rt, g, steps=args.steps, warmup=args.warmup, tolerance=args.tolerance,
                          velocity_trace=args.velocity_trace) for g in grids]
    bw = (bw + copy_bandwidth(rt)) / 2
    print(f"device: {rt.describe()['device']} ({rt.describe()['platform_version']})")
    print(_table(results, bw))
    profiles = []
    if args.profile:
        profiles = [profile_grid(g, device=args.device, steps=args.steps, warmup=args.warmup,
                                 tolerance=args.tolerance, velocity_trace=args.velocity_trace)
                    for g in grids]
        for p in profiles:
            _profile_table(p, bw)
    if args.json:
        write_json(args.json, {"copy_bandwidth_GBs": bw, "grids": results, "device": rt.describe(),
                               **({"profiles": profiles} if profiles else {})})
    return 0
