"""The result every unwarping method returns."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class UnwarpResult:
    """An unwarped 500 ppi print with its geometry.

    image: float32 (Hp, Wp) in [0, 1], print frame (1 px = PRINT_PIXEL_MM = 0.0508 mm),
        background 1.0 (white) outside ``mask``.
    mask: bool (Hp, Wp), print pixels that see the finger.
    u, v: float32 (H, W) forward map: print (x = col, y = row) coordinates, in print px, of every
        preprocessed pixel inside the source mask; NaN outside it.
    map_x, map_y: float32 (Hp, Wp) backward maps: preprocessed (x, y) sampled by each print pixel,
        ready for ``cv2.remap(src, map_x, map_y, cv2.INTER_LINEAR)``; -1 where nothing is seen.
    method: method name.
    seconds: wall time of the unwarp (maps + remap), s.
    energy: nonparametric distance-change energy sum (d_ij - r_ij)^2 in mm^2 at the end (None for
        other methods); ``energy_initial`` the same energy of the ellipsoidal initialisation.
    roll_deg: roll used by the rotate methods (deg, about the vertical finger axis), else None.
    """

    image: np.ndarray
    mask: np.ndarray
    u: np.ndarray
    v: np.ndarray
    map_x: np.ndarray
    map_y: np.ndarray
    method: str
    seconds: float
    energy: float | None = None
    energy_initial: float | None = None
    roll_deg: float | None = None
