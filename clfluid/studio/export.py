""""Save as run": the studio's settings as an interpolation config, run by ``clfluid
interpolate`` itself.

An export writes ``ROOT/NAME.yaml`` (the config the view shows: the method's config with
``t`` constant at the page's value, the inputs as absolute paths) and then runs
``python -m clfluid interpolate ROOT/NAME.yaml --out ROOT/NAME`` in a child process: the
command's own code path, folder guard and lock, so the run is the one that command
gives, byte for byte, and the studio keeps serving (and its OpenCL context stays its
own) while it runs. Only new names are taken: the YAML is created exclusively, and the
command refuses an existing folder (no ``--overwrite``). Progress is the command's
progress bar, read from its standard error.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
import subprocess
import sys
import threading
from pathlib import Path

from clfluid.config.interpolation import interpolation_config_from_dict
from clfluid.config.loader import config_yaml, read_dict
from clfluid.studio.params import BadRequest

#: tqdm's "done/total" in the command's progress bar
_PROGRESS = re.compile(r"(\d+)/(\d+) \[")
#: lines of the command's output kept for the page
_TAIL = 20


@dataclasses.dataclass
class ExportJob:
    """One export: ``state`` running, complete or failed; ``done`` of ``total`` frames."""

    id: int
    name: str
    config: Path
    folder: Path
    total: int
    state: str = "running"
    done: int = 0
    message: str = ""
    returncode: int | None = None
    lines: list = dataclasses.field(default_factory=list)

    def to_dict(self) -> dict:
        return {"id": self.id, "name": self.name, "state": self.state, "done": self.done, "total": self.total,
                "config": str(self.config), "folder": str(self.folder), "message": self.message,
                "returncode": self.returncode}


def export_config(studio, t: float, method: str, fmt: str, name: str, s=None):
    """The interpolation config an export saves: ``method``'s with ``t`` constant (the
    studio's :meth:`~clfluid.studio.session.Studio.export_settings`: over a family, the
    pair around ``t`` at its own ratio; over a 2D family, the members around ``(t, s)``
    with their weights, where ``t`` is not read)."""
    cfg, t = studio.export_settings(t, method) if s is None else studio.export_settings(t, method, s=s)
    data = read_dict(cfg)
    data["name"] = name
    if t is not None:
        data["t"] = {"kind": "constant", "value": float(t)}
    data["output"] = {"format": fmt}
    return interpolation_config_from_dict(data, src=f"{name}.yaml")


class Exports:
    """The exports of one studio under ``root``, each in its own child process."""

    def __init__(self, studio, root, *, device=None):
        self.studio, self.root, self.device = studio, Path(root), device
        self.jobs: dict = {}
        self._lock = threading.Lock()
        self._ids = itertools.count(1)

    def _name(self, method, t, s=None):
        for n in itertools.count(1):
            name = f"{method}_t{t:.3f}" + (f"_s{s:.3f}" if s is not None else "") + (f"_{n}" if n > 1 else "")
            if not (self.root / name).exists() and not (self.root / f"{name}.yaml").exists():
                return name

    def start(self, t: float, method: str, fmt: str = "exr", name: str | None = None, *, s=None) -> ExportJob:
        """Write the config and start the command; refuse a name already taken. ``s``:
        the position along a 2D family's second key (None elsewhere)."""
        with self._lock:
            name = name or self._name(method, t, s)
            folder, path = self.root / name, self.root / f"{name}.yaml"
            for p in (folder, path):
                if p.exists():
                    raise BadRequest("name", f"a name not yet taken under {self.root} (the studio writes only "
                                             "new runs)", name)
            cfg = export_config(self.studio, t, method, fmt, name, s=s)
            self.root.mkdir(parents=True, exist_ok=True)
            with open(path, "x") as f:     # exclusive: a second tab cannot take the same name
                f.write(f"# written by clfluid studio; the same run: clfluid interpolate {path} --out DIR\n")
                f.write(config_yaml(cfg))
            job = ExportJob(next(self._ids), name, path, folder, total=self.studio.n_frames)
            self.jobs[job.id] = job
        cmd = [sys.executable, "-m", "clfluid", "interpolate", str(path), "--out", str(folder)]
        if self.device is not None:
            cmd += ["--device", self.device]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        threading.Thread(target=self._follow, args=(job, proc), daemon=True, name=f"export-{job.id}").start()
        return job

    def _follow(self, job: ExportJob, proc):
        buf = b""
        while True:
            chunk = proc.stdout.read1(4096) if hasattr(proc.stdout, "read1") else proc.stdout.read(4096)
            if not chunk:
                break
            buf += chunk
            *parts, buf = re.split(rb"[\r\n]", buf)
            for part in parts:
                self._line(job, part.decode(errors="replace").strip())
        self._line(job, buf.decode(errors="replace").strip())
        job.returncode = proc.wait()
        if job.returncode == 0:
            job.done, job.state = job.total, "complete"
            job.message = next((ln for ln in reversed(job.lines) if ln.startswith("complete")), "complete")
        else:
            job.state = "failed"
            job.message = next((ln for ln in reversed(job.lines) if "error" in ln), "\n".join(job.lines[-3:]))

    def _line(self, job, line):
        if not line:
            return
        m = _PROGRESS.search(line)
        if m:
            job.done, job.total = int(m.group(1)), int(m.group(2))
            return
        job.lines = (job.lines + [line])[-_TAIL:]

    def get(self, job_id: int) -> ExportJob | None:
        return self.jobs.get(job_id)

    def close(self):
        """Nothing to do for finished jobs; running ones finish on their own (their run
        folders stay complete or are left as the command leaves an interrupted run)."""


__all__ = ["ExportJob", "Exports", "export_config"]
