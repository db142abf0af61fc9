"""OpenCL plumbing: one runtime (context + queue) and one kernel loader."""

from clfluid.cl.runtime import Runtime, get_runtime, NoOpenCLDeviceError
from clfluid.cl.loader import build, load_kernels, kernel_dir, KernelSet

__all__ = [
    "Runtime", "get_runtime", "NoOpenCLDeviceError",
    "build", "load_kernels", "kernel_dir", "KernelSet",
]
