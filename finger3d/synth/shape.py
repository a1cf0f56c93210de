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
        q2 = np.square(np.minimum(p, 0.0) * (1.0 / 20.0))
        return (self.half_width * (1.0 + self.width_taper * q2),
                self.half_depth * (1.0 + self.depth_taper * q2))

    def rho(self, p: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """Radial perturbation factor (about 1); float32 in, float32 out (fast SIMD cos)."""
        dtype = np.result_type(p, phi, np.float32)
        out = np.ones(np.broadcast(p, phi).shape, dtype)
        for amp, kp, n, ph in self.perturbations:
            out += amp * np.cos(kp * p + n * phi + ph)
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

    def point_and_tangents(self, p: np.ndarray, phi: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """S(p, phi), dS/dp and dS/dphi (each (3, ...), float64), in closed form."""
        p = np.asarray(p, np.float64)
        phi = np.asarray(phi, np.float64)
        r = np.ones(np.broadcast(p, phi).shape)
        r_p = np.zeros_like(r)
        r_f = np.zeros_like(r)
        for amp, kp, n, ph in self.perturbations:
            arg = kp * p + n * phi + ph
            r += amp * np.cos(arg)
            sn = np.sin(arg)
            r_p -= amp * kp * sn
            r_f -= amp * n * sn
        cf, sf = np.cos(phi), np.sin(phi)
        cap = p > 0
        q = np.minimum(p, 0.0) / 20.0
        a_s = np.where(cap, self.half_width, self.half_width * (1.0 + self.width_taper * q * q))
        b_s = np.where(cap, self.half_depth, self.half_depth * (1.0 + self.depth_taper * q * q))
        da = np.where(cap, 0.0, self.half_width * self.width_taper * 2 * q / 20.0)
        db = np.where(cap, 0.0, self.half_depth * self.depth_taper * 2 * q / 20.0)
        alpha = np.clip(p, 0.0, None) / self.cap_length
        ca, sa = np.cos(alpha), np.sin(alpha)
        # radial factor c(p) = rho cos(alpha) (shaft: rho), its p-derivative
        c = r * ca
        c_p = r_p * ca - np.where(cap, r * sa / self.cap_length, 0.0)
        pt = np.stack([a_s * c * sf, np.where(cap, self.cap_length * r * sa, p), -b_s * c * cf])
        d_p = np.stack([(da * c + a_s * c_p) * sf,
                        np.where(cap, self.cap_length * r_p * sa + r * ca, 1.0),
                        -(db * c + b_s * c_p) * cf])
        c_f = r_f * ca
        d_f = np.stack([a_s * (c_f * sf + c * cf),
                        np.where(cap, self.cap_length * r_f * sa, 0.0),
                        -b_s * (c_f * cf - c * sf)])
        return pt, d_p, d_f

    def tangents(self, p: np.ndarray, phi: np.ndarray, h: float = 1e-6,
                 at: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(dS/dp, dS/dphi), each (3, ...), mm per unit parameter, by finite differences.

        Central differences, or forward differences from ``at`` = S(p, phi) when given (half the
        cost; relative error ~1e-6 with h = 1e-6 in float64).
        """
        p = np.asarray(p, np.float64)
        phi = np.asarray(phi, np.float64)
        if at is not None:
            return ((self.point(p + h, phi) - at) / h, (self.point(p, phi + h) - at) / h)
        sp = (self.point(p + h, phi) - self.point(p - h, phi)) / (2 * h)
        sf = (self.point(p, phi + h) - self.point(p, phi - h)) / (2 * h)
        return sp, sf

    def implicit(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(G, p, phi) of points (3, ...) in the finger frame; G < 0 inside, 0 on the surface.

        G = R - rho(p, phi) where R is the normalised elliptic radius of the point; (p, phi)
        are the surface parameters of the point's radial projection, exact on the surface.
        """
        x, y, z = xyz[0], xyz[1], xyz[2]
        a_s, b_s = self.axes(y)          # constant (A0, B0) on the cap, y > 0
        xa = x / a_s
        zb = z / -b_s
        q = np.hypot(xa, zb)
        w = np.maximum(y, 0.0) * (1.0 / self.cap_length)
        radius = np.hypot(q, w)
        phi = np.arctan2(xa, zb)
        p = np.where(y > 0, self.cap_length * np.arctan2(w, q), y)
        return radius - self.rho(p, phi), p, phi

    # ------------------------------------------------------------------ arc length
    def arc_length_tables(self, n_p: int = 420, n_phi: int = 1081) -> "ArcLengthTables":
        """Tables of u(p, phi) and v(p) (mm) on a regular (p, phi) grid, for fast look-up."""
        ps = np.linspace(self.p_min, self.p_max, n_p)
        phis = np.linspace(-np.pi, np.pi, n_phi)
        pg, fg = np.meshgrid(ps, phis, indexing="ij")
        _, _, sf = self.point_and_tangents(pg, fg)
        speed_phi = np.linalg.norm(sf, axis=0)
        dphi = phis[1] - phis[0]
        # cumulative trapezoid from phi = 0 (the middle column)
        cum = np.concatenate([np.zeros((n_p, 1)),
                              np.cumsum(0.5 * (speed_phi[:, 1:] + speed_phi[:, :-1]) * dphi, axis=1)],
                             axis=1)
        mid = n_phi // 2
        u = cum - cum[:, mid:mid + 1]
        _, sp0, _ = self.point_and_tangents(ps, np.zeros_like(ps))
        speed_p = np.linalg.norm(sp0, axis=0)
        dp = ps[1] - ps[0]
        vcum = np.concatenate([[0.0], np.cumsum(0.5 * (speed_p[1:] + speed_p[:-1]) * dp)])
        v = vcum - np.interp(self.pad_centre_p, ps, vcum)
        du_dp = np.gradient(u, dp, axis=0)
        return ArcLengthTables(ps=ps, phis=phis, v=v, dv_dp=speed_p,
                               stack=np.stack([u, du_dp, speed_phi]))


@dataclass(frozen=True)
class ArcLengthTables:
    """Look-up tables of the arc-length coordinates on a regular (p, phi) grid (mm)."""

    ps: np.ndarray
    phis: np.ndarray
    v: np.ndarray          # (n_p,)
    dv_dp: np.ndarray      # (n_p,) = |dS/dp| on phi = 0
    stack: np.ndarray      # (3, n_p, n_phi): u, du/dp, du/dphi (= |dS/dphi|)

    @property
    def u(self) -> np.ndarray:
        return self.stack[0]

    def _index(self, p, phi):
        ip = (p - self.ps[0]) / (self.ps[1] - self.ps[0])
        jf = (phi - self.phis[0]) / (self.phis[1] - self.phis[0])
        return ip, jf

    def uv(self, p: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) in mm at surface parameters (p, phi)."""
        ip, jf = self._index(p, phi)
        return bilinear(self.u, ip, jf), np.interp(p, self.ps, self.v)

    def uv_and_jacobian(self, p: np.ndarray, phi: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u, v) in mm and d(u, v)/d(p, phi), shape (2, 2, ...), in one look-up."""
        ip, jf = self._index(p, phi)
        u, du_dp, du_dphi = bilinear(self.stack, ip, jf)
        v = np.interp(p, self.ps, self.v)
        dv_dp = np.interp(p, self.ps, self.dv_dp)
        return u, v, np.array([[du_dp, du_dphi], [dv_dp, np.zeros_like(dv_dp)]])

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
