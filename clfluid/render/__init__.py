"""Volume rendering of density frames: OpenCL ray marching to OpenEXR and PNG,
animations and matplotlib layouts of rendered frames."""
