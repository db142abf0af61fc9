"""clfluid.cli"""
