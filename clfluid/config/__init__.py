"""clfluid.config"""
