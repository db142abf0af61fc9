"""Plain-NumPy references of the OpenCL kernels, written independently of them.

They are slow and simple on purpose: the tests compare every kernel against them, and
benchmarks quote the kernels' speed as a ratio to them.
"""
