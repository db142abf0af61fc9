"""The staggered (MAC) grid: shapes, boundary kinds and NDRange sizes.

Arrays are NumPy-ordered ``[z, y, x]`` (x fastest). With ``(nx, ny, nz)`` cells:

========  =====================  ==========================
field     array shape            location
========  =====================  ==========================
scalars   ``(nz, ny, nx)``       cell centres
``u``     ``(nz, ny, nx + 1)``   x-faces; face i between cells i-1 and i
``v``     ``(nz, ny + 1, nx)``   y-faces (y is up)
``w``     ``(nz + 1, ny, nx)``   z-faces (z is depth)
========  =====================  ==========================
"""

from __future__ import annotations

from dataclasses import dataclass

FACES = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")
BC_KINDS = {"wall": 0, "open": 1}


@dataclass(frozen=True)
class Boundaries:
    """Kind of each domain face: ``"wall"`` (solid, no flow through it, pressure
    Neumann) or ``"open"`` (pressure fixed to 0 just outside, flow passes freely)."""

    xlo: str = "wall"
    xhi: str = "wall"
    ylo: str = "wall"
    yhi: str = "wall"
    zlo: str = "wall"
    zhi: str = "wall"

    def __post_init__(self):
        for face in FACES:
            kind = getattr(self, face)
            if kind not in BC_KINDS:
                raise ValueError(f"boundary {face}: expected one of {sorted(BC_KINDS)}, got {kind!r}")

    def defines(self) -> dict:
        """``-D`` defines ``BC_XLO`` ... ``BC_ZHI`` (values ``BC_WALL``/``BC_OPEN``)."""
        return {f"BC_{face.upper()}": BC_KINDS[getattr(self, face)] for face in FACES}

    def is_open(self, face: str) -> bool:
        return getattr(self, face) == "open"


@dataclass(frozen=True)
class Grid:
    """Cell counts ``(nx, ny, nz)`` and cell size ``h`` in metres."""

    nx: int
    ny: int
    nz: int
    h: float = 1.0

    def __post_init__(self):
        for name in ("nx", "ny", "nz"):
            n = getattr(self, name)
            if not isinstance(n, int) or n < 2:
                raise ValueError(f"grid {name}: expected an integer >= 2, got {n!r}")
        if not self.h > 0:
            raise ValueError(f"grid cell size h: expected > 0 metres, got {self.h!r}")

    @property
    def resolution(self) -> tuple[int, int, int]:
        return (self.nx, self.ny, self.nz)

    @property
    def shape(self) -> tuple[int, int, int]:
        """NumPy shape of a cell-centred field, ``(nz, ny, nx)``."""
        return (self.nz, self.ny, self.nx)

    @property
    def u_shape(self):
        return (self.nz, self.ny, self.nx + 1)

    @property
    def v_shape(self):
        return (self.nz, self.ny + 1, self.nx)

    @property
    def w_shape(self):
        return (self.nz + 1, self.ny, self.nx)

    @property
    def ncells(self) -> int:
        return self.nx * self.ny * self.nz


def ndrange(shape) -> tuple[int, int, int]:
    """Global NDRange ``(x, y, z)`` for a NumPy ``[z, y, x]`` array shape."""
    nz, ny, nx = shape
    return (nx, ny, nz)
