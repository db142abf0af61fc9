"""clfluid.io"""
