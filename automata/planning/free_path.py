"""Free path length along constant-curvature arcs for a rectangular car, from obstacle points.

The car's base is the rear axle centre (x forward, y left). Driving an arc of curvature c the
car turns about the centre (0, 1/c); a body point at radius rho from it sweeps the circle of
radius rho, so an obstacle point is hit iff its radius lies between the inner side's and the
outer front corner's, and it is hit first by the body point at the same radius that leads
(on the inner side if it is nearer than the inner front corner, else on the front face, or
the outer rear corner swinging out for a point just beside the outer side). The free path is
the arc length the base travels before that contact: r * (angle of the obstacle - angle of
the contact point) about the centre. Exact for the rectangle, driving forward.

Everything is vectorised over arcs x points: the hit test runs on the full matrix (one small
matrix product and a comparison), the angles only on the pairs that hit; both in float32,
which is exact to ~0.1 mm even for the 1 km radius that stands in for the straight line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

_MIN_ABS_CURVATURE = 1e-3  # 1/m: a straight line as a 1 km radius (the maths needs a centre)


@dataclass(frozen=True, slots=True)
class Footprint:
    """The car's rectangle relative to the rear axle, margin included (m)."""

    front: float  # rear axle to the front edge
    rear: float  # rear axle to the rear edge
    half_width: float

    @classmethod
    def of_car(cls, length: float, width: float, rear_overhang: float, margin: float) -> Footprint:
        """The rectangle of a car ``length`` x ``width`` with ``margin`` added on every side."""
        return cls(length - rear_overhang + margin, rear_overhang + margin, width / 2 + margin)

    def contains(self, x: F64, y: F64) -> npt.NDArray[np.bool_]:
        """Which points lie inside (or on) the rectangle."""
        return (x >= -self.rear) & (x <= self.front) & (np.abs(y) <= self.half_width)


class FreePath:
    """Free path lengths of a fixed set of arcs, capped at ``horizon``.

    ``body`` is the bare car (points inside it are the car's own returns and are ignored);
    ``envelope`` is the car plus the safety margin, the shape that must not touch anything.
    A point already inside the margin but outside the body gives every arc a free path of 0
    (every arc's sweep covers the whole envelope).
    """

    __slots__ = (
        "_abs_r",
        "_arc32",
        "_coef",
        "_feat",
        "_hit",
        "_q",
        "_rfi2",
        "_rw2",
        "_sign",
        "_swing_band",
        "body",
        "curvatures",
        "envelope",
        "horizon",
        "reach_sq",
    )

    def __init__(
        self,
        curvatures: npt.ArrayLike,
        *,
        body: Footprint,
        envelope: Footprint,
        horizon: float,
    ) -> None:
        c = np.asarray(curvatures, dtype=np.float64)
        if c.ndim != 1 or c.size == 0 or not np.all(np.isfinite(c)):
            raise ValueError("curvatures must be a non-empty 1-D array of finite numbers")
        if not horizon > 0.0:
            raise ValueError(f"horizon must be positive, got {horizon!r}")
        w, f = envelope.half_width, envelope.front
        if envelope.rear > f:
            raise ValueError("the footprint's rear overhang may not exceed its front")
        if float(np.max(np.abs(c))) * w >= 1.0:
            raise ValueError(
                "every turning radius must exceed the half width of the car plus margin "
                f"({w:.3f} m): the centre of the turn may not lie inside the car"
            )
        self.curvatures = c
        self.body = body
        self.envelope = envelope
        self.horizon = float(horizon)
        abs_c = np.maximum(np.abs(c), _MIN_ABS_CURVATURE)
        self._sign = np.where(c < 0.0, -1.0, 1.0)
        r = self._abs_r = 1.0 / abs_c
        # q = rho^2 - r^2 = |p|^2 - 2 y / c is affine in (-2y, |p|^2, 1), so the hit test
        # lo <= q <= hi for every arc and point is one small matrix product, scaled so that
        # a hit is |q'| <= 1; float32 keeps it exact to well under a millimetre.
        lo = w * w - 2.0 * r * w  # the inner side's radius
        hi = w * w + 2.0 * r * w + f * f  # the outer front corner's radius
        mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0
        coef = np.stack([self._sign * r / half, 1.0 / half, -mid / half], axis=1)
        self._coef = coef.astype(np.float32)
        self._rw2 = (r - w) ** 2  # the inner side's radius, squared
        self._rfi2 = self._rw2 + f * f  # the inner front corner's radius, squared
        rear2 = envelope.rear**2
        # Per arc, for the pair stage: r, side sign, inner front corner radius^2, inner side
        # radius^2, w - r, outer side radius^2, outer rear corner radius^2.
        rw_out2 = (r + w) ** 2
        self._arc32 = tuple(
            a.astype(np.float32)
            for a in (r, self._sign, self._rfi2, self._rw2, w - r, rw_out2, rw_out2 + rear2)
        )
        self.reach_sq = (horizon + math.hypot(f, w)) ** 2
        # How far outside the outer side the rear corner swings at most (the sharpest arc).
        r_min = float(np.min(r))
        self._swing_band = math.sqrt((r_min + w) ** 2 + rear2) - (r_min + w) + 1e-3
        self._feat = np.empty((3, 0), dtype=np.float32)
        self._q = np.empty((c.size, 0), dtype=np.float32)
        self._hit = np.empty((c.size, 0), dtype=np.bool_)

    def compute(self, x: npt.ArrayLike, y: npt.ArrayLike) -> F64:
        """Free path (m, capped at the horizon) of each arc given obstacle points (base frame).

        NaN points (no return) are ignored, as are points inside the bare car (its own body).
        """
        px = np.asarray(x, dtype=np.float64)
        py = np.asarray(y, dtype=np.float64)
        n, m = self.curvatures.size, px.size
        out = np.full(n, self.horizon)
        if m == 0:
            return out
        body, env = self.body, self.envelope
        ay = np.abs(py)
        in_env = (px >= -env.rear) & (px <= env.front) & (ay <= env.half_width)
        in_body = (px >= -body.rear) & (px <= body.front) & (ay <= body.half_width)
        if (in_env & ~in_body).any():
            # Already within the margin: every arc sweeps over the whole envelope, so none
            # may move at all.
            out[:] = 0.0
            return out
        if self._q.shape[1] != m:
            self._feat = np.empty((3, m), dtype=np.float32)
            self._q = np.empty((n, m), dtype=np.float32)
            self._hit = np.empty((n, m), dtype=np.bool_)
        a = px * px + py * py
        feat, q, hit = self._feat, self._q, self._hit
        feat[0] = -2.0 * py
        feat[1] = a
        # Out of reach within the horizon, NaN, or the car itself: a NaN column never hits.
        feat[2] = np.where((a <= self.reach_sq) & ~in_body, 1.0, np.nan)
        np.matmul(self._coef, feat, out=q)
        np.abs(q, out=q)
        np.less_equal(q, 1.0, out=hit)
        flat = np.flatnonzero(hit)
        if flat.size == 0:
            return out
        arc = flat // m
        pt = flat - arc * m
        # The pairs in float32: as fast again as float64, and to a quarter millimetre on the
        # straight arc's 1 km circle (one float32 step of its angle near pi, times the radius).
        r_t, sign_t, rfi2_t, rw2_t, wr_t, _, _ = self._arc32
        r = r_t[arc]
        x32 = px.astype(np.float32)
        x_p = x32[pt]
        uy = py.astype(np.float32)[pt] * sign_t[arc]  # mirrored: every turn is a left turn
        uy -= r  # the point relative to the centre (0, r)
        rho2 = x_p * x_p
        rho2 += uy * uy
        # Nearer the centre than the inner front corner: the contact is on the inner side.
        side = rho2 < rfi2_t[arc]
        f = np.float32(env.front)
        root = rho2 - np.where(side, rw2_t[arc], f * f)
        np.maximum(root, 0.0, out=root)
        np.sqrt(root, out=root)
        # Minus the contact point relative to the centre; body points move counter-clockwise
        # about it, so the angle from contact to point is pi + atan2 of (-contact) x u, (-contact).u
        # (in [0, 2 pi) without a wrap-around fix).
        ncx = np.where(side, -root, -f)
        ncy = np.where(side, -wr_t[arc], root)
        theta = np.arctan2(ncx * uy - ncy * x_p, ncx * x_p + ncy * uy)
        theta += np.float32(math.pi)
        self._rear_swing(theta, arc, pt, x32, py, r, x_p, uy, rho2)
        length = r * theta
        first = np.empty(arc.size, dtype=np.bool_)  # arcs come in order: where each starts
        first[0] = True
        np.not_equal(arc[1:], arc[:-1], out=first[1:])
        starts = np.flatnonzero(first)
        out[arc[starts]] = np.minimum(np.minimum.reduceat(length, starts), self.horizon)
        return out

    def _rear_swing(
        self,
        theta: npt.NDArray[np.float32],
        arc: npt.NDArray[np.intp],
        pt: npt.NDArray[np.intp],
        px: npt.NDArray[np.float32],
        py: F64,
        r: npt.NDArray[np.float32],
        x_p: npt.NDArray[np.float32],
        uy: npt.NDArray[np.float32],
        rho2: npt.NDArray[np.float32],
    ) -> None:
        """Lower ``theta`` where the rear piece of the body meets the point first.

        Between the outer side's radius and the outer rear corner's the body at a radius is two
        pieces; a point in the gap beside the outer side is first met by the rear piece
        swinging out. Such a point lies within ``rear`` of the axle lengthwise and just outside
        the side: checked per point first, since there rarely is one.
        """
        env = self.envelope
        near = (np.abs(px) <= env.rear) & (np.abs(py) <= env.half_width + self._swing_band)
        if not near.any():
            return
        _, _, _, _, _, rw_out2_t, rrc2_t = self._arc32
        swing = np.flatnonzero(near[pt] & (rho2 > rw_out2_t[arc]) & (rho2 <= rrc2_t[arc]))
        if not swing.size:
            return
        rs, us, xs = r[swing] + np.float32(env.half_width), uy[swing], x_p[swing]
        lead = np.sqrt(np.maximum(rho2[swing] - rs * rs, 0.0))  # the rear piece's edge: -lead
        swing_theta = np.arctan2(rs * xs - lead * us, -lead * xs - rs * us)
        swing_theta[swing_theta < 0.0] += np.float32(2.0 * math.pi)
        theta[swing] = np.minimum(theta[swing], swing_theta)
