"""A non-editable wheel ships kernels/ and runs a tiny simulation in a fresh venv."""

import os
import site
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]


def _run(cmd, cwd, timeout, env=None):
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    assert proc.returncode == 0, f"{cmd} failed ({proc.returncode})\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    return proc


def test_wheel_installs_and_simulates_in_a_fresh_venv(tmp_path):
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels), str(REPO)],
         cwd=tmp_path, timeout=300)
    (wheel,) = wheels.glob("clfluid-*.whl")
    import zipfile

    names = zipfile.ZipFile(wheel).namelist()
    assert "clfluid/kernels/common.h" in names
    assert any(n.startswith("clfluid/kernels/") and n.endswith(".cl") for n in names)

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp_path, timeout=120)
    py = venv / "bin" / "python"
    # The dependencies (pyopencl, PoCL, numpy, ...) come from this environment through a
    # path file; clfluid itself comes only from the wheel installed below.
    venv_site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          cwd=tmp_path, timeout=60).stdout.strip())
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)],
         cwd=tmp_path, timeout=300)
    # written after the install, so that pip does not see this environment's clfluid
    deps = [p for p in site.getsitepackages() + [sysconfig.get_paths()["purelib"]] if Path(p).is_dir()]
    (venv_site / "_clfluid_test_deps.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")

    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(textwrap.dedent("""
        name: tiny
        grid: {resolution: [12, 12, 6], cell_size: 0.05}
        time: {dt: 0.05, steps: 3}
        sources: [{shape: sphere, centre: [0.3, 0.1, 0.15], radius: 0.08}]
        pressure: {tolerance: 1.0e-3, max_iterations: 50}
    """))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    probe = _run([str(py), "-c", "import clfluid.cl.loader as l, clfluid; print(l.kernel_dir()); print(clfluid.__file__)"],
                 cwd=tmp_path, timeout=60, env=env).stdout.split()
    assert all(str(venv) in p for p in probe), f"clfluid was not imported from the wheel: {probe}"
    _run([str(venv / "bin" / "clfluid"), "simulate", str(cfg), "--out", str(tmp_path / "run"), "--no-progress"],
         cwd=tmp_path, timeout=300, env=env)
    frames = sorted((tmp_path / "run" / "frames").glob("density_*.exr"))
    assert len(frames) == 3
    assert (tmp_path / "run" / "run.json").is_file()
