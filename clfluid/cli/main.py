"""The ``clfluid`` command line.

Exit status: 0 success; 1 the computation failed (e.g. a field became non-finite);
2 bad input or environment (config, arguments, output folder, locks, permissions, disk
full, memory, missing device); 130 / 143 interrupted by SIGINT / SIGTERM. The mapping
lives in :func:`clfluid.errors.exit_code_of`; ``main`` catches :class:`ClfluidError`,
``OSError`` and ``MemoryError`` and prints one line, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import signal
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from clfluid.bench.options import interpolation_arguments, volume_arguments
from clfluid.cl import get_runtime
from clfluid.cl.runtime import DEVICE_ENV
from clfluid.cli import experiment
from clfluid.cli.command_line import command_line
from clfluid.errors import ClfluidError, Interrupted, Terminated, UsageError, describe_os_error, exit_code_of
from clfluid.io.formats import FORMAT_NAMES
from clfluid.io.selection import FrameSelectionError, parse_frames

EPILOG = f"""\
device selection: --device PLATFORM:DEVICE (e.g. 0:0) or a name substring (e.g. pocl);
default: ${DEVICE_ENV} if set, else the PoCL CPU device. `clfluid devices` lists them.
"""


INTERPOLATE_HELP = """\
Deform two simulation run folders onto an interpolated centre curve and blend them with
ratio t. The default (centre_lines.auto.method: track, deformation.method: tube,
deformation.space: view-plane, speed.mode: none) tracks each plume's centre curve from
its source, deforms both inputs along the curves with the tube map (fold-free near them,
mass kept), one map for every depth slice, and blends the frames of the same simulated
time. The paper's method (centre_lines.auto.method: rows, deformation.method: mls with
variant rigid; for the wind case speed.mode: paper, D1 played at v2/v1 its speed) is the
configs experiments/interpolations/*_paper.yaml. Writes DIR/frames/density_NNNN.exr (same
layout and output.format as simulate) and DIR/run.json (resolved config, t and fractional
source indices per output frame, centre curves, speeds, timings); keys:
docs/configuration.md.
"""


STUDIO_HELP = """\
Start a local web server that shows the in-between of two simulations beside them, every
image rendered by clfluid's renderer: a frame scrubber with play, the t slider, the
method (clfluid's tube, the paper's rows + rigid MLS, a cross-fade), the centre curves
over the images (drag a point of the in-between curve to move it: key frames of both
inputs' curves), the camera orbiting by drag, a reference simulation with the difference
and its image L1 (--reference). 'Save as run' writes the settings as an interpolation
config ROOT/NAME.yaml and runs clfluid interpolate on it into ROOT/NAME. Prints the URL
to open, with a token (every request needs it); Ctrl-C stops it. Needs the extra:
pip install 'clfluid[studio]'. docs/studio.md tells more.
"""


def _add_device(p):
    p.add_argument("--device", default=None,
                   help=f"OpenCL device: PLATFORM:DEVICE indices or a name substring (default: ${DEVICE_ENV}, else PoCL CPU)")


def _add_run_args(p, kind, example):
    """The arguments every run command shares."""
    p.add_argument("config", help=f"{kind} config (YAML); keys and units: docs/configuration.md")
    p.add_argument("--out", help="output run folder (created; required unless --print-config)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help=f"override a config value, dotted key, YAML value (repeatable), e.g. {example}")
    p.add_argument("--print-config", action="store_true",
                   help="print the resolved config (YAML: the keys the run reads, --set applied) and exit; "
                        "runs and writes nothing")
    p.add_argument("--overwrite", action="store_true", help="replace the frames of an existing run folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_device(p)


def _add_bench_parsers(sub):
    """``clfluid bench sim|deform|render``, each with its own options."""
    b = sub.add_parser("bench", help="benchmarks (print figures; never part of the tests)",
                       description="Benchmarks: print timing tables (never asserted by the tests). "
                                   "`clfluid bench WHAT --help` lists the options of each; docs/benchmarks.md "
                                   "gives the numbers measured so far and the commands that made them.")
    bsub = b.add_subparsers(dest="what", metavar="WHAT", required=True)

    def grid_options(p, default):
        p.add_argument("--resolution", action="append", default=None, metavar="NX,NY,NZ",
                       help=f"grid to time, repeatable (default: {default})")
        p.add_argument("--json", default=None, help="also write the results to this JSON file")
        _add_device(p)

    s = bsub.add_parser("sim", help="the simulator's stages, ms per step",
                        description="Time the simulator's stages (advection, sources, forces, projection) per "
                                    "step on the paper's grids, with solver iterations, max |div u|, Mcell/s, the "
                                    "copy-kernel bandwidth and the advection kernel against its NumPy reference.",
                        epilog="example: clfluid bench sim --resolution 100,100,50 --steps 30 --warmup 30")
    grid_options(s, "100,100,50 and 200,200,100")
    s.add_argument("--steps", type=int, default=20, help="timed steps per grid after warm-up (default 20)")
    s.add_argument("--warmup", type=int, default=30, help="untimed steps first, so the plume develops (default 30)")
    s.add_argument("--tolerance", type=float, default=None, help="pressure relative-residual tolerance (default: config)")
    s.add_argument("--velocity-trace", choices=("faces", "cells"), default=None,
                   help="advection.velocity_trace: each velocity face traces its own RK2 midpoint (faces) or takes "
                        "the mean of its two cells' (cells); default: the config's (auto: cells)")
    s.add_argument("--profile", action="store_true",
                   help="also time every kernel with OpenCL profiling events over the timed steps: launches "
                        "and ms per step, the GB/s of its buffers beside the copy kernel's, the device's idle "
                        "time between launches and the blocking read-backs per step")

    d = bsub.add_parser("deform", help="the interpolation per output frame (maps, warp, blend), against NumPy",
                        description="Time one interpolated output frame, file I/O excluded, against the NumPy "
                                    "reference route: the tube deformation (the default: curves, maps, weights, "
                                    "weighted warp + blend) and the paper's MLS maps with the fused warp + blend; "
                                    "with --space volume the 3D tube deformation.",
                        epilog="example: clfluid bench deform --resolution 100,100,50 --points 32 --repeats 5")
    grid_options(d, "100,100,50 and 200,200,100")
    d.add_argument("--points", type=int, action="append", default=None, metavar="N",
                   help="control points per line, repeatable (default: 32, 64 and 128)")
    d.add_argument("--repeats", type=int, default=9, help="timed repeats per case (default 9)")
    volume_arguments(d)
    interpolation_arguments(d)

    io = bsub.add_parser("io", help="frame formats and codecs: write and read ms per frame, size",
                         description="Write and read frames of a run folder (any format) in every frame format "
                                     "and codec, one frame at a time: ms per frame, MB per frame, compression ratio "
                                     "and the largest error (0: lossless).",
                         epilog="example: clfluid bench io runs/calm --frames 8")
    io.add_argument("run", help="a run folder written by clfluid simulate or clfluid interpolate")
    io.add_argument("--frames", type=int, default=8, help="frames to time, spread over the run (default 8)")
    io.add_argument("--repeats", type=int, default=1, help="repeats of every case (default 1)")
    io.add_argument("--case", action="append", default=None, metavar="FORMAT:CODEC",
                    help="time only this case, repeatable (e.g. zarr:lz4; default: every format and codec)")
    io.add_argument("--workdir", default=None, help="where the temporary frames go (default: the system's temp)")
    io.add_argument("--json", default=None, help="also write the results to this JSON file")

    st = bsub.add_parser("studio", help="clfluid studio's latency in Chromium: t moved to image on screen, playback",
                         description="Serve two procedural plume sequences with clfluid studio and drive its page "
                                     "in headless Chromium (Playwright, the system's browser): the latency from "
                                     "the input event to the decoded image when t is let go (full size) and while "
                                     "it is dragged (preview, half the edge), playback frames per second, and the "
                                     "server's split (frame: read + deform + blend, render, encode). Needs "
                                     "pip install 'clfluid[studio]' playwright and a chromium binary.",
                         epilog="example: clfluid bench studio --resolution 100,100,50 --size 384 --moves 15")
    st.add_argument("--resolution", default=None, metavar="NX,NY,NZ", help="grid (default 100,100,50: the paper's wind grid)")
    st.add_argument("--frames", type=int, default=24, help="frames of each input (default 24)")
    st.add_argument("--size", type=int, default=384, help="image edge, pixels, one the page offers: 128, 256, 384, "
                                                          "512, 768 or 1024 (default 384)")
    st.add_argument("--moves", type=int, default=15, help="t moves timed per case (default 15)")
    st.add_argument("--play-s", type=float, default=4.0, help="seconds of playback timed (default 4)")
    st.add_argument("--chromium", default=None, help="the browser binary (default: chromium on PATH)")
    st.add_argument("--json", default=None, help="also write the results to this JSON file")
    _add_device(st)

    r = bsub.add_parser("render", help="the renderer per image (light and view pass), against NumPy",
                        description="Time the light pass and the view pass of one image of a procedural plume, "
                                    "against the NumPy reference renderer.",
                        epilog="example: clfluid bench render --resolution 100,100,50 --repeats 7")
    grid_options(r, "100,100,50 and 200,200,100")
    r.add_argument("--repeats", type=int, default=9, help="timed repeats per grid (default 9)")
    r.add_argument("--image", default=None, metavar="N|WxH", help="image size (default 512)")


def _version() -> str:
    try:
        return version("clfluid")
    except PackageNotFoundError:   # run from a source tree without an install
        return "unknown (not installed)"


def _parser():
    parser = argparse.ArgumentParser(
        prog="clfluid",
        description="OpenCL smoke simulation and interpolation of 3D fluid movies (after Tani et al.).",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    parser.add_argument("--version", action="version", version=f"clfluid {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    s = sub.add_parser("simulate", help="run a smoke simulation from a YAML config",
                       description="Run a smoke simulation. Writes DIR/frames/density_NNNN.exr (one OpenEXR per "
                                   "saved frame; output.format: zarr or vdb for the other formats, "
                                   "docs/run-folders.md), DIR/run.json (resolved config, provenance, timings, solver and "
                                   "probe records) and, while resumable, DIR/checkpoint.npz.",
                       epilog="example: clfluid simulate experiments/simulations/wind_quick.yaml --out runs/wind --set wind.strength.end=0.8",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_run_args(s, "simulation", "time.steps=20")
    s.add_argument("--resume", action="store_true", help="continue an interrupted run from its last checkpoint")

    i = sub.add_parser("interpolate", help="deform two simulated sequences onto an in-between centre curve and blend them",
                       description=INTERPOLATE_HELP,
                       epilog="example: clfluid interpolate experiments/interpolations/wind_quick.yaml --out runs/wind_interp",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_run_args(i, "interpolation", "'t={kind: constant, value: 0.25}'")
    i.add_argument("--family", metavar="OUT[:NAME]",
                   help="take the inputs from a family of simulations run by `clfluid run` (its output folder, "
                        "and the family's name when it has several): the members around --at, with linear "
                        "(1D) or bilinear (2D) weights, instead of the config's inputs (docs/families.md)")
    i.add_argument("--at", metavar="VALUE[,VALUE]",
                   help="with --family: the parameter value (1D) or point (2D, in the order of the family's keys) "
                        "of the in-between, e.g. --at 0.2 or --at 0.15,0.25")
    i.add_argument("--guide-grid", metavar="NX,NY,NZ",
                   help="first simulate the target parameter on this coarser grid over the inputs' box (the "
                        "number in which the inputs' configs differ, blended at t or at the members' weights; the "
                        "time step scaled with the cells), into OUT-guide (kept when it is up to date), then "
                        "interpolate guided by it: the guide sets the large-scale smoke, the inputs the detail "
                        "(inputs.guide; docs/validation.md, \"Guided in-betweens\")")
    i.add_argument("--io-threads", action=argparse.BooleanOptionalAction, default=True,
                   help="read and write the OpenEXR frames in two threads beside the device work (default); "
                        "--no-io-threads does all I/O in the frame loop with the device idle, so compute_s is "
                        "the computation alone, without the codec threads competing for the cores")

    r = sub.add_parser("render", help="render the frames of a run folder to OpenEXR and PNG images",
                       description="Render the density frames of a simulation or interpolation run folder with "
                                   "the OpenCL volume renderer (ray marching, single scattering, self-shadowing). "
                                   "Writes DIR/images/frame_NNNN.exr (linear RGBA) and .png (sRGB), optionally "
                                   "DIR/animation.gif / .mp4, and DIR/render.json (resolved config, frames, camera, "
                                   "timings).",
                       epilog="example: clfluid render runs/wind_smoke-quick/gradual --out runs/gradual_yaw20 --frames 0:90:10 "
                              "--set camera.yaw=20 --set animation.gif=true",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("run_dir", help="run folder written by clfluid simulate or clfluid interpolate (any frame format)")
    r.add_argument("--out", required=True, help="output folder (created)")
    r.add_argument("--config", default=None, help="render config (YAML; default: the built-in defaults); keys: docs/configuration.md")
    r.add_argument("--frames", default=None, metavar="A:B:STEP",
                   help="frames to render: a slice of the run's frames (e.g. 0:90:10) or indices (e.g. 0,45,89); default all")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a render config value, dotted key, YAML value (repeatable), e.g. camera.yaw=30")
    r.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_device(r)

    e = sub.add_parser("export", help="write a run folder's frames in another format (exr, zarr, vdb)",
                       description="Export the frames of a simulation or interpolation run folder (any format) to "
                                   "another frame format: exr (frames/density_NNNN.exr), zarr (one store, "
                                   "frames.zarr, that xarray and Dask open lazily) or vdb (frames/density_NNNN.vdb, "
                                   "for Blender and OpenVDB tools). Frames keep their indices, time and voxel size; "
                                   "DIR/run.json is the source's record plus where the frames came from. DIR is "
                                   "written through a staging folder: nothing half-written is left. Formats and "
                                   "codecs: docs/run-folders.md.",
                       epilog="example: clfluid export runs/calm --format zarr --out runs/calm_zarr --frames 0:90:10",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("run_dir", metavar="RUN", help="run folder written by clfluid simulate or clfluid interpolate")
    e.add_argument("--format", required=True, choices=FORMAT_NAMES, help="the frame format to write")
    e.add_argument("--codec", default=None,
                   help="the format's codec (default: its own, lossless): exr zip, zips, piz, rle, none, zip-half, "
                        "piz-half; zarr lz4, zstd, none")
    e.add_argument("--out", required=True, help="output run folder (created)")
    e.add_argument("--frames", default=None, metavar="A:B:STEP",
                   help="frames to export: a slice of the run's frames (e.g. 0:10) or indices (e.g. 1,5,9); default all")
    e.add_argument("--overwrite", action="store_true", help="replace an existing output folder clfluid wrote")
    e.add_argument("--no-progress", action="store_true", help="no progress bar")

    st = sub.add_parser("studio", help="look at in-betweens live in the browser: scrub, drag t, orbit, save as run",
                        description=STUDIO_HELP,
                        epilog="examples: clfluid studio runs/calm runs/windy\n"
                               "          clfluid studio experiments/interpolations/wind_quick.yaml --port 0\n"
                               "          clfluid studio runs/wind_smoke-quick --stage interp_paper",
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    st.add_argument("source", nargs="*", metavar="SOURCE",
                    help="two simulation run folders (RUN_A RUN_B: t = 0 and t = 1, clfluid's default "
                         "interpolation), an interpolation config (YAML) with inputs.first and inputs.second, an "
                         "interpolation run folder (its run.json's config), or an experiment's output folder "
                         "(an interpolate stage and its inputs, see --stage)")
    st.add_argument("--family", default=None, metavar="OUT[:NAME]",
                    help="instead of SOURCE: a family of simulations run by `clfluid run` (its output folder, "
                         "and the family's name when it has several). Over one key the t slider runs over the "
                         "family's values, each in-between made from the two members around it, and a member "
                         "between two others can be held out as the reference; over two keys a point dragged on "
                         "the parameter plane, the in-between of the members around it with their bilinear "
                         "weights (docs/studio.md)")
    st.add_argument("--stage", default=None, metavar="NAME",
                    help="with an experiment's output folder: the interpolate stage to open (default: the first "
                         "with two inputs)")
    st.add_argument("--reference", default=None, metavar="RUN",
                    help="a simulation of the in-between's parameter (e.g. a validation's held-out member): the "
                         "page shows it beside the in-between, with the difference of their depth-integrated "
                         "images and that frame's image L1 (frame k against frame k, as the validation scores)")
    st.add_argument("--port", type=int, default=8642, help="TCP port (default 8642; 0: any free port)")
    st.add_argument("--host", default="127.0.0.1",
                    help="address to listen on (default 127.0.0.1, this machine only; another one prints a warning)")
    st.add_argument("--out", default="runs/studio", metavar="ROOT",
                    help="where 'Save as run' writes ROOT/NAME.yaml and the run folder ROOT/NAME "
                         "(default runs/studio; new names only)")
    st.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a value of the interpolation config (dotted key, YAML value; repeatable), "
                         "e.g. speed.mode=paper")
    _add_device(st)

    _add_bench_parsers(sub)

    experiment.add_parsers(sub, _add_device)

    d = sub.add_parser("devices", help="list the OpenCL platforms and devices")
    del d
    return parser


def _die(msg, code=2):
    print(f"clfluid: error: {msg}", file=sys.stderr)
    return code


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    args.command_line = [str(a) for a in (sys.argv[1:] if argv is None else argv)]   # what messages repeat
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if args.command is None:
        parser.print_help()
        return 2

    def terminate(signum, frame):
        raise Terminated

    try:
        previous = signal.signal(signal.SIGTERM, terminate)
        # SIGINT as Ctrl-C, also where it was inherited ignored (a background job of a script, whose
        # shell ignores SIGINT for it): the serial simulation's own handler stops it after a step
        # either way, and a run on Dask workers must stop alike
        previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    except ValueError:               # not in the main thread: leave the signals alone
        previous = previous_int = None
    try:
        return _dispatch(args)
    except Interrupted as exc:
        print(f"clfluid: {exc}", file=sys.stderr)
        return exc.exit_code
    except ClfluidError as exc:
        return _die(str(exc), exc.exit_code)
    except KeyboardInterrupt as exc:
        print("clfluid: " + ("terminated (SIGTERM)" if isinstance(exc, Terminated) else "aborted"), file=sys.stderr)
        return exit_code_of(exc)
    except BrokenPipeError:          # stdout piped into e.g. `head`, which has exited
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:
        return _die(describe_os_error(exc), exit_code_of(exc))
    except MemoryError:
        return _die("out of memory (the run needs more than the host could give; use a smaller grid)",
                    exit_code_of(MemoryError()))
    except FloatingPointError as exc:
        return _die(str(exc), exit_code_of(exc))
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
            signal.signal(signal.SIGINT, previous_int)


def _dispatch(args) -> int:
    if args.command in ("simulate", "interpolate") and args.out is None and not args.print_config:
        raise UsageError(f"{args.command}: --out is required (the run folder to write), unless --print-config")
    if args.command == "simulate":
        return _simulate(args)
    if args.command == "interpolate":
        return _interpolate(args)
    if args.command == "render":
        return _render(args)
    if args.command == "export":
        return _export(args)
    if args.command == "bench":
        # here, not at the top (and so in the commands below): what a command runs costs
        # import time that `clfluid --help` and the other commands do not need: the
        # benchmarks 0.7-0.9 s (pyopencl, the SciPy references; bench io 0.03 s), the
        # runs 0.2-0.3 s (pyopencl), their configs 0.05-0.08 s (PyYAML)
        if args.what == "io":
            from clfluid.bench.io import main as bench_io
            return bench_io(args)
        if args.what == "deform":
            from clfluid.bench.deform import main as bench_deform
            return bench_deform(args)
        if args.what == "render":
            from clfluid.bench.render import main as bench_render
            return bench_render(args)
        if args.what == "studio":
            from clfluid.studio.bench import main as bench_studio   # the studio's extras and Playwright
            return bench_studio(args)
        from clfluid.bench.sim import main as bench_sim
        return bench_sim(args)
    if args.command == "devices":
        return _devices()
    if args.command == "studio":
        return _studio(args)
    if args.command in ("run", "figures", "report"):
        return getattr(experiment, args.command)(args)
    return 2
    return 2


def _simulate(args) -> int:
    # local: the config (PyYAML) and the run (see _dispatch)
    from clfluid.config.simulation import load_simulation_config
    from clfluid.sim.runner import NextCommands, run_simulation

    cfg = load_simulation_config(args.config, args.overrides)   # refused configs write nothing
    if args.print_config:
        return _print_config(cfg)
    rt = get_runtime(args.device)
    argv = args.command_line
    commands = NextCommands(resume=command_line(argv, drop=("--overwrite",), add=("--resume",)),
                            restart=command_line(argv, drop=("--resume",), add=("--overwrite",)),
                            start=command_line(argv, drop=("--resume", "--overwrite")))
    rec = run_simulation(cfg, args.out, rt, resume=args.resume, overwrite=args.overwrite,
                         progress=not args.no_progress, commands=commands)
    t = rec["timings"]
    st = t["stages_ms_per_step"]
    print(f"{rec['status']}: {rec['steps_done']} steps, {rec['frames']['count']} frames in {args.out}/{rec['frames'].get('pattern', 'frames').split('/')[0]}\n"
          f"  compute {t['simulate_s']:.2f} s (median {t['median_ms_per_step']:.1f} ms/step; mean by stage: "
          f"advection {st['advection']:.1f}, forces {st['forces']:.1f}, projection {st['projection']:.1f} ms), "
          f"frame I/O {t['frame_io_s']:.2f} s\n"
          f"  solver: mean {rec['solver']['mean_iterations']:.1f} iterations, max |div u| "
          f"{max(rec['solver']['max_divergence_cells_per_step'], default=0.0):.2e} cells/step; "
          f"probe mean speed {rec['probe']['mean_speed_m_s']:.4g} m/s")
    return 0


def _interpolate(args) -> int:
    # local: the config (PyYAML) and the run (see _dispatch)
    from clfluid.config.interpolation import load_interpolation_config
    from clfluid.deform.runner import run_interpolation, warm_up_interpolation
    from clfluid.sim.runner import COMPILING

    cfg = load_interpolation_config(args.config, args.overrides, members=_family_members(args))
    if args.guide_grid is not None:
        cfg = _with_guide(cfg, args)
    if args.print_config:
        return _print_config(cfg)
    rt = get_runtime(args.device)
    if not args.no_progress:   # compile the kernels first, so that the timings below leave it out
        print(f"interpolate {Path(args.out).name}: {COMPILING} ...", end="", file=sys.stderr, flush=True)
    try:
        warmup_s = warm_up_interpolation(cfg, rt, src=args.config)
    except BaseException:
        if not args.no_progress:   # the message starts a line of its own
            print(file=sys.stderr, flush=True)
        raise
    if not args.no_progress:
        print(f" {warmup_s:.1f} s", file=sys.stderr, flush=True)
    rec = run_interpolation(cfg, args.out, rt, src=args.config, overwrite=args.overwrite,
                            progress=not args.no_progress, io_threads=args.io_threads)
    t = rec["timings"]
    if args.io_threads:
        io = (f"I/O threads busy {t['io_s']:.2f} s (read {t['read_s']:.2f}, write {t['write_s']:.2f}), "
              f"{t['io_hidden_s']:.2f} s of it beside the compute; with threads 'compute' is the loop's time "
              "outside I/O waits (device work runs on during them), not the computation's cost: "
              "--no-io-threads measures that")
    else:
        io = f"I/O in the loop {t['io_s']:.2f} s (read {t['read_s']:.2f}, write {t['write_s']:.2f}), device idle meanwhile"
    if "members" in rec["inputs"]:
        blend = "members " + ", ".join(f"{Path(m['dir']).name} x {m['weight']:.3g}" for m in rec["inputs"]["members"])
    else:
        blend = f"t {rec['t'][0]:.3g} -> {rec['t'][-1]:.3g}"
    print(f"complete: {rec['frames']['count']} frames in {args.out}/{rec['frames'].get('pattern', 'frames').split('/')[0]} ({blend}, "
          f"speed mode {rec['speed']['mode']}); wall {t['total_s']:.2f} s, frame loop {t['frame_loop_wall_s']:.2f} s "
          f"= compute {t['compute_s']:.2f} s ({t['compute_ms_per_frame']:.1f} ms/frame) + I/O wait "
          f"{t['io_wait_s']:.2f} s (kernel compilation before it: {warmup_s:.2f} s, not included)\n  {io}")
    return 0


def _with_guide(cfg, args):
    """``--guide-grid``: the guide simulated (or found up to date) beside ``--out``, and
    ``cfg`` with ``inputs.guide`` set to it."""
    from clfluid.deform.guide_run import guide_folder, guide_simulation, run_guide   # local: see _dispatch

    try:
        grid = tuple(int(v) for v in args.guide_grid.split(","))
    except ValueError:
        raise UsageError(f"--guide-grid: expected three cell counts NX,NY,NZ, got {args.guide_grid!r}") from None
    if cfg.inputs.guide is not None:
        raise UsageError(f"--guide-grid: the config already names a guide (inputs.guide: {cfg.inputs.guide})")
    folder = guide_folder(args.out)
    if args.print_config:    # the guide it would simulate is checked, nothing is run
        guide_simulation(cfg, grid, src=args.config)
    else:
        run_guide(cfg, grid, folder, get_runtime(args.device), src=args.config, progress=not args.no_progress)
    return dataclasses.replace(cfg, inputs=dataclasses.replace(cfg.inputs, guide=str(folder)))


def _print_config(cfg) -> int:
    from clfluid.config.loader import config_yaml   # local: PyYAML (see _dispatch)

    print(config_yaml(cfg), end="")
    return 0


def _family_members(args):
    """``--family OUT[:NAME] --at VALUE[,VALUE]``: the bracketing members and weights, or None."""
    if args.family is None:
        if args.at is not None:
            raise UsageError("--at: needs --family (the family of simulations to interpolate in)")
        return None
    if args.at is None:
        raise UsageError("--family: needs --at VALUE (1D) or --at VALUE,VALUE (2D), the point to interpolate at")
    from clfluid.experiment.family import Family   # local: PyYAML (see _dispatch)

    out, _, name = args.family.partition(":")
    try:
        point = [float(v) for v in args.at.split(",")]
    except ValueError:
        raise UsageError(f"--at: expected numbers separated by commas, got {args.at!r}") from None
    fam = Family(out, name or None)
    members = fam.bracket(point[0] if len(point) == 1 else point)
    print(f"family {fam.name} at {', '.join(f'{k} = {v:g}' for k, v in zip(fam.keys, point))}: "
          + ", ".join(f"{Path(d).name} x {w:.3g}" for d, w in members), file=sys.stderr)
    return fam.blend_at(point[0] if len(point) == 1 else point)   # on a member: itself and a copy of weight 0


def _export(args) -> int:
    from clfluid.io.export import ExportError, export_run   # local: 0.03 s of import (see _dispatch)

    try:
        frames = parse_frames(args.frames) if args.frames is not None else None
    except FrameSelectionError as exc:
        raise ExportError(str(exc)) from None
    rec = export_run(args.run_dir, args.out, format=args.format, codec=args.codec, frames=frames,
                     overwrite=args.overwrite, progress=not args.no_progress)
    f = rec["frames"]
    print(f"exported {f['count']} frames of {args.run_dir} ({rec['export']['source_format']}) to {args.out}/"
          f"{f['pattern'].split('/')[0]} as {f['format']} ({f['codec']}) in {rec['export']['seconds']:.2f} s")
    return 0


#: the optional extra clfluid studio needs (setup.cfg: extras_require studio)
STUDIO_MODULES = ("starlette", "uvicorn")


def _studio(args) -> int:
    # local: the web server (Starlette, uvicorn; an optional extra) and the runs (see _dispatch)
    try:
        from clfluid.studio.server import main as studio_main
    except ModuleNotFoundError as exc:
        if exc.name not in STUDIO_MODULES:
            raise
        raise UsageError(f"studio: needs the optional extra 'studio' ({', '.join(STUDIO_MODULES)}; {exc.name} is "
                         "missing): pip install 'clfluid[studio]'") from None
    return studio_main(args)


def _render(args) -> int:
    # local: the config (PyYAML) and the run (see _dispatch)
    from clfluid.config.render import load_render_config
    from clfluid.render.runner import render_run

    cfg = load_render_config(args.config, args.overrides)
    frames = parse_frames(args.frames) if args.frames is not None else None
    rt = get_runtime(args.device)
    rec = render_run(args.run_dir, args.out, cfg, rt, frames=frames, overwrite=args.overwrite,
                     progress=not args.no_progress)
    t = rec["timings"]
    anim = ", ".join(rec["animation"].values())
    print(f"complete: {rec['frames']['count']} images in {args.out}/images"
          + (f" and {anim}" if anim else "")
          + f"; render {t['render_s']:.2f} s (median light {t['light_ms_median']:.1f} ms, view "
            f"{t['view_ms_median']:.1f} ms per frame), I/O {t['io_s']:.2f} s")
    return 0


def _devices() -> int:
    import pyopencl as cl   # local: 0.05 s of import (see _dispatch)

    try:
        platforms = cl.get_platforms()
    except cl.Error:
        platforms = []
    if not platforms:
        print("no OpenCL platform found; install PoCL with `pip install 'pyopencl[pocl]'`")
        return 2
    for ip, p in enumerate(platforms):
        for idev, d in enumerate(p.get_devices()):
            print(f"{ip}:{idev}  {p.name.strip()} / {d.name.strip()}  ({cl.device_type.to_string(d.type)}, "
                  f"{d.max_compute_units} compute units, {d.global_mem_size >> 20} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
