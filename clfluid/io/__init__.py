"""Run folders and their frames.

* :mod:`clfluid.io.run_folder`: :class:`~clfluid.io.run_folder.RunFolder`, the one place
  that reads and writes a run folder (frames by index, fractional frames, run.json,
  checkpoints), provenance and records;
* :mod:`clfluid.io.formats`: the frame formats behind it (``exr``, ``zarr``, ``vdb``)
  and their registry;
* :mod:`clfluid.io.frames`: the OpenEXR frame layout;
* :mod:`clfluid.io.pipeline`: reader and writer threads that overlap frame I/O with
  the computation;
* :mod:`clfluid.io.export`: ``clfluid export``;
* :mod:`clfluid.io.guard`, :mod:`clfluid.io.atomic`: output-folder claims and locks,
  atomic files and staged folders.
"""
