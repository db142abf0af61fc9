"""The options of ``clfluid bench deform`` that its two modules read, in a module of their
own: ``clfluid --help`` builds every parser, and this one needs neither
:mod:`clfluid.bench.deform` nor :mod:`clfluid.bench.deform_volume` (the interpolation,
pyopencl and the SciPy references, most of a second of import)."""

from __future__ import annotations


def interpolation_arguments(parser):
    """``--interpolation`` and ``--set`` (:func:`clfluid.bench.deform.main_interpolation`)."""
    parser.add_argument("--interpolation", metavar="CONFIG", default=None,
                        help="time this interpolation config end to end instead (file I/O in the loop, left out; "
                             "--repeats runs, default 9)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="with --interpolation: override a config value, as for clfluid interpolate")


def volume_arguments(parser):
    """``--space`` and ``--lattice`` (:func:`clfluid.bench.deform_volume.main_volume`)."""
    parser.add_argument("--space", choices=["view", "volume"], default="view",
                        help="view (the view-plane deformations: the tube and the paper's MLS; default) or "
                             "volume (the 3D tube deformation; --points then sets the stations per curve, "
                             "default 150)")
    parser.add_argument("--lattice", type=int, action="append", default=None, metavar="L",
                        help="--space volume: lattice step(s) of the maps, repeatable (default: 1, 2 and 3)")
