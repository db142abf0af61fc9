"""The interpolation: centre curves (tracked by default, the paper's row lines), the deformation
(the tube map by default, the paper's MLS map), applied slice by slice or in 3D, and the blend."""
