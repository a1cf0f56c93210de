"""3D finger shape (mm) and its arc-length texture coordinates.

Finger frame F (mm, right-handed): the finger axis is +y (toward the tip), x is lateral, z points
from the pad toward the nail, so the pad faces -z. The surface is a parametric surface S(p, phi):

* shaft, p <= 0:   S = (A(p) rho sin phi,  p,                  -B(p) rho cos phi)
* tip cap, p > 0:  S = (A0 rho cos a sin phi,  L rho sin a,   -B0 rho cos a cos phi),  a = p / L

with an elliptic cross-section of semi-axes A(p) (half width) and B(p) (half depth) that vary
along the finger (A'(0) = B'(0) = 0 so the shaft joins the ellipsoidal cap smoothly), a cap of
length L, and rho(p, phi) = 1 + a few smooth, small sinusoidal perturbations, so that no sample is
an exact ellipsoid. phi = 0 is the pad centre line (facing the camera in the front view); the
tip apex is at p = L pi / 2.

Texture coordinates (the exact "unwarp"): (u, v) in mm, by arc length from the pad centre
(p_c, phi = 0): v is the arc length along the centre line phi = 0 from p_c (positive toward the
tip), u the arc length around the cross-section at constant p from phi = 0 (positive toward
+phi). The master print is laid out in exactly these coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .fields import as_rng, bilinear


@dataclass(frozen=True)
class FingerShape:
    """Parameters of one finger's surface (all lengths in mm)."""

    half_width: float                 # A0, semi-axis along x at the cap joint
    half_depth: float                 # B0, semi-axis along z
    cap_length: float                 # L, semi-axis of the tip cap along y
    width_taper: float = 0.04         # A(p) = A0 (1 + width_taper (p / 20)^2) for p < 0
    depth_taper: float = 0.03
    pad_centre_p: float = -3.0        # p of the pad centre (arc-length origin)
    p_min: float = -40.0              # proximal end of the modelled finger
    perturbations: tuple[tuple[float, float, int, float], ...] = field(default_factory=tuple)
    #: each (amplitude, wavenumber along p in rad/mm, harmonic in phi, phase rad)

    @property
    def p_max(self) -> float:
        """p of the tip apex."""
        return self.cap_length * np.pi / 2.0

    # ------------------------------------------------------------------ radial functions
    def axes(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Semi-axes (A, B) of the shaft cross-section at p (constant on the cap)."""
        q = np.minimum(p, 0.0) / 20.0
        return (self.half_width * (1.0 + self.width_taper * q * q),
                self.half_depth * (1.0 + self.depth_taper * q * q))

    def rho(self, p: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """Radial perturbation factor (about 1)."""
        out = np.ones(np.broadcast(p, phi).shape)
        for amp, kp, n, ph in self.perturbations:
            out = out + amp * np.cos(kp * p + n * phi + ph)
        return out

    # ------------------------------------------------------------------ surface
    def point(self, p: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """Surface point S(p, phi), shape (3, ...) in the finger frame (mm)."""
        p = np.asarray(p, np.float64)
        phi = np.asarray(phi, np.float64)
        r = self.rho(p, phi)
        a_s, b_s = self.axes(p)
        alpha = np.clip(p, 0.0, None) / self.cap_length
        ca, sa = np.cos(alpha), np.sin(alpha)
        cap = p > 0
        x = np.where(cap, self.half_width * r * ca, a_s * r) * np.sin(phi)
        y = np.where(cap, self.cap_length * r * sa, p)
        z = -np.where(cap, self.half_depth * r * ca, b_s * r) * np.cos(phi)
        return np.stack([x, y, z])

    def tangents(self, p: np.ndarray, phi: np.ndarray, h: float = 1e-5
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(dS/dp, dS/dphi), each (3, ...), by central differences (mm per unit parameter)."""
        sp = (self.point(p + h, phi) - self.point(p - h, phi)) / (2 * h)
        sf = (self.point(p, phi + h) - self.point(p, phi - h)) / (2 * h)
        return sp, sf

    def implicit(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(G, p, phi) of points (3, ...) in the finger frame; G < 0 inside, 0 on the surface.

        G = R - rho(p, phi) where R is the normalised elliptic radius of the point; (p, phi)
        are the surface parameters of the point's radial projection, exact on the surface.
        """
        x, y, z = xyz[0], xyz[1], xyz[2]
        a_s, b_s = self.axes(y)
        cap = y > 0
        xa = np.where(cap, x / self.half_width, x / a_s)
        zb = np.where(cap, -z / self.half_depth, -z / b_s)
        q = np.hypot(xa, zb)
        w = np.where(cap, y / self.cap_length, 0.0)
        radius = np.hypot(q, w)
        phi = np.arctan2(xa, zb)
        p = np.where(cap, self.cap_length * np.arctan2(w, q), y)
        return radius - self.rho(p, phi), p, phi

    # ------------------------------------------------------------------ arc length
    def arc_length_tables(self, n_p: int = 900, n_phi: int = 1441) -> "ArcLengthTables":
        """Tables of u(p, phi) and v(p) (mm) on a regular (p, phi) grid, for fast look-up."""
        ps = np.linspace(self.p_min, self.p_max, n_p)
        phis = np.linspace(-np.pi, np.pi, n_phi)
        pg, fg = np.meshgrid(ps, phis, indexing="ij")
        _, sf = self.tangents(pg, fg)
        speed_phi = np.linalg.norm(sf, axis=0)
        dphi = phis[1] - phis[0]
        # cumulative trapezoid from phi = 0 (the middle column)
        cum = np.concatenate([np.zeros((n_p, 1)),
                              np.cumsum(0.5 * (speed_phi[:, 1:] + speed_phi[:, :-1]) * dphi, axis=1)],
                             axis=1)
        mid = n_phi // 2
        u = cum - cum[:, mid:mid + 1]
        sp0, _ = self.tangents(ps, np.zeros_like(ps))
        speed_p = np.linalg.norm(sp0, axis=0)
        dp = ps[1] - ps[0]
        vcum = np.concatenate([[0.0], np.cumsum(0.5 * (speed_p[1:] + speed_p[:-1]) * dp)])
        v = vcum - np.interp(self.pad_centre_p, ps, vcum)
        du_dp = np.gradient(u, dp, axis=0)
        return ArcLengthTables(ps=ps, phis=phis, u=u, v=v, du_dp=du_dp, du_dphi=speed_phi,
                               dv_dp=speed_p)


@dataclass(frozen=True)
class ArcLengthTables:
    """Look-up tables of the arc-length coordinates on a regular (p, phi) grid (mm)."""

    ps: np.ndarray
    phis: np.ndarray
    u: np.ndarray          # (n_p, n_phi)
    v: np.ndarray          # (n_p,)
    du_dp: np.ndarray      # (n_p, n_phi)
    du_dphi: np.ndarray    # (n_p, n_phi) = |dS/dphi|
    dv_dp: np.ndarray      # (n_p,) = |dS/dp| on phi = 0

    def _index(self, p, phi):
        ip = (p - self.ps[0]) / (self.ps[1] - self.ps[0])
        jf = (phi - self.phis[0]) / (self.phis[1] - self.phis[0])
        return ip, jf

    def uv(self, p: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) in mm at surface parameters (p, phi)."""
        ip, jf = self._index(p, phi)
        return bilinear(self.u, ip, jf), np.interp(p, self.ps, self.v)

    def jacobian(self, p: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """d(u, v)/d(p, phi), shape (2, 2, ...) in mm per unit parameter."""
        ip, jf = self._index(p, phi)
        du_dp = bilinear(self.du_dp, ip, jf)
        du_dphi = bilinear(self.du_dphi, ip, jf)
        dv_dp = np.interp(p, self.ps, self.dv_dp)
        return np.array([[du_dp, du_dphi], [dv_dp, np.zeros_like(dv_dp)]])

    def p_of_v(self, v: np.ndarray) -> np.ndarray:
        """Inverse of v(p) (v is increasing in p)."""
        return np.interp(v, self.v, self.ps)


def random_finger_shape(rng_or_seed) -> FingerShape:
    """Draw a realistic finger: width 13-20 mm, depth/width 0.7-0.95, smooth perturbations."""
    rng = as_rng(rng_or_seed)
    width = rng.uniform(13.0, 20.0)
    ratio = rng.uniform(0.70, 0.95)
    a0 = width / 2.0
    cap = a0 * rng.uniform(0.9, 1.25)
    pert = []
    for n in (1, 2, 3):
        pert.append((float(rng.uniform(0.004, 0.015) / n), float(2 * np.pi / rng.uniform(12.0, 40.0)),
                     n, float(rng.uniform(0, 2 * np.pi))))
    pert.append((float(rng.uniform(0.003, 0.01)), float(2 * np.pi / rng.uniform(8.0, 16.0)), 0,
                 float(rng.uniform(0, 2 * np.pi))))
    return FingerShape(half_width=float(a0), half_depth=float(a0 * ratio), cap_length=float(cap),
                       width_taper=float(rng.uniform(0.0, 0.06)), depth_taper=float(rng.uniform(0.0, 0.05)),
                       pad_centre_p=float(cap - rng.uniform(9.5, 12.0)), perturbations=tuple(pert))
