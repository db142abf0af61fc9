"""The smoke simulator: a MAC grid stepped by OpenCL kernels."""
