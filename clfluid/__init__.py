"""clfluid: OpenCL smoke simulation and interpolation of 3D fluid movies (after Tani et al.).

Sub-packages, one per concern:

- :mod:`clfluid.cl`      OpenCL runtime (context, queue, device choice) and the kernel loader
- :mod:`clfluid.sim`     the smoke simulator (MAC grid, advection, forces, pressure projection)
- :mod:`clfluid.config`  YAML configs loaded into validated, frozen dataclasses
- :mod:`clfluid.io`      OpenEXR volume frames and run folders
- :mod:`clfluid.reference` plain-NumPy references of every kernel (tests and benchmarks)
- :mod:`clfluid.cli`     the ``clfluid`` command line
"""

__version__ = "0.1.0"
