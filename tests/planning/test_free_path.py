"""Free path along arcs: the closed form against sweeping the footprint in millimetre steps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from automata.planning.free_path import _MIN_ABS_CURVATURE, Footprint, FreePath

BODY = Footprint.of_car(0.535, 0.281, 0.1055, 0.0)
ENVELOPE = Footprint.of_car(0.535, 0.281, 0.1055, 0.05)
HORIZON = 2.0
STEP = 0.001  # m between swept poses in the reference


def swept_free_path(c: float, x: np.ndarray, y: np.ndarray) -> float:
    """First arc length at which any point is inside the envelope, by brute force."""
    s = np.arange(0.0, HORIZON + STEP, STEP)
    heading = c * s
    if abs(c) < 1e-12:
        bx, by = s, np.zeros_like(s)
    else:
        bx, by = np.sin(heading) / c, (1.0 - np.cos(heading)) / c
    dx = x[None, :] - bx[:, None]
    dy = y[None, :] - by[:, None]
    cos_h, sin_h = np.cos(heading)[:, None], np.sin(heading)[:, None]
    lx = cos_h * dx + sin_h * dy
    ly = -sin_h * dx + cos_h * dy
    inside = (lx >= -ENVELOPE.rear) & (lx <= ENVELOPE.front) & (np.abs(ly) <= ENVELOPE.half_width)
    hit_rows = np.flatnonzero(inside.any(axis=1))
    return float(s[hit_rows[0]]) if hit_rows.size else HORIZON


CURVATURES = [-1.35, -0.6, -0.05, 0.0, 0.02, 0.3, 0.9, 1.35]


@pytest.mark.parametrize("seed", range(6))
def test_closed_form_matches_sweeping_the_footprint(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 40
    x = rng.uniform(-1.0, 2.5, n)
    y = rng.uniform(-1.8, 1.8, n)
    outside = ~ENVELOPE.contains(x, y)
    x, y = x[outside], y[outside]
    fp = FreePath(CURVATURES, body=BODY, envelope=ENVELOPE, horizon=HORIZON)
    got = fp.compute(x, y)
    for i, c in enumerate(CURVATURES):
        want = swept_free_path(c, x, y)
        # The sweep finds the contact to within one step.
        assert got[i] == pytest.approx(want, abs=2 * STEP), f"curvature {c}"


def test_point_straight_ahead_is_hit_by_the_front_bumper() -> None:
    fp = FreePath([0.0], body=BODY, envelope=ENVELOPE, horizon=HORIZON)
    got = fp.compute(np.array([1.5]), np.array([0.0]))
    # Float32 pairs: the straight arc is a 1 km circle (_MIN_ABS_CURVATURE), and its angle is
    # pi plus an atan2 near -pi, so one float32 step at pi (2.4e-7 rad) is 0.24 mm along it;
    # numpy's float32 atan2 rounds its last bit differently on different CPUs.
    one_step = float(np.spacing(np.float32(math.pi))) / _MIN_ABS_CURVATURE
    assert got[0] == pytest.approx(1.5 - ENVELOPE.front, abs=2 * one_step)


def test_point_beside_the_car_is_hit_by_the_inner_side_of_a_turn_towards_it() -> None:
    c = 1.35
    fp = FreePath([c, -c], body=BODY, envelope=ENVELOPE, horizon=HORIZON)
    # Ahead on the left, nearer the turn centre than the inner front corner.
    x0, y0 = 0.6, 0.4
    r = 1.0 / c
    assert math.hypot(x0, y0 - r) < math.hypot(ENVELOPE.front, r - ENVELOPE.half_width)
    left, right = fp.compute(np.array([x0]), np.array([y0]))
    assert 0.0 < left < 0.5
    assert right == HORIZON  # turning away never touches it
    want = swept_free_path(c, np.array([x0]), np.array([y0]))
    assert left == pytest.approx(want, abs=2 * STEP)


@pytest.mark.parametrize("c", [1.35, 0.7, -0.7, -1.35])
def test_the_rear_corner_swinging_out_hits_a_point_beside_the_outer_side(c: float) -> None:
    # Just outside the margin beside the rear half, on the side away from the turn centre.
    side = -1.0 if c > 0 else 1.0
    x = np.array([-0.03, 0.0, 0.05])
    y = side * np.full(3, ENVELOPE.half_width + 0.003)
    fp = FreePath([c], body=BODY, envelope=ENVELOPE, horizon=HORIZON)
    got = fp.compute(x, y)[0]
    want = swept_free_path(c, x, y)
    assert want < 0.1  # the rear swing, not the front after nearly a full circle
    assert got == pytest.approx(want, abs=2 * STEP)


def test_nan_points_and_own_body_returns_are_ignored() -> None:
    fp = FreePath(CURVATURES, body=BODY, envelope=ENVELOPE, horizon=HORIZON)
    x = np.array([np.nan, 0.2, 5.0, np.inf])
    y = np.array([0.0, 0.0, np.nan, 0.0])
    assert np.all(fp.compute(x, y) == HORIZON)


def test_a_point_within_the_margin_blocks_every_arc() -> None:
    fp = FreePath(CURVATURES, body=BODY, envelope=ENVELOPE, horizon=HORIZON)
    got = fp.compute(np.array([BODY.front + 0.02]), np.array([0.0]))
    assert np.all(got == 0.0)


def test_empty_scan_is_all_free() -> None:
    fp = FreePath(CURVATURES, body=BODY, envelope=ENVELOPE, horizon=HORIZON)
    assert np.all(fp.compute(np.array([]), np.array([])) == HORIZON)


def test_free_path_is_capped_at_the_horizon() -> None:
    fp = FreePath([0.0], body=BODY, envelope=ENVELOPE, horizon=1.0)
    assert fp.compute(np.array([4.0]), np.array([0.0]))[0] == 1.0


def test_rejects_a_turn_centre_inside_the_car() -> None:
    with pytest.raises(ValueError, match="turning radius"):
        FreePath([1.0 / (ENVELOPE.half_width * 0.9)], body=BODY, envelope=ENVELOPE, horizon=1.0)
    with pytest.raises(ValueError, match="horizon"):
        FreePath([0.0], body=BODY, envelope=ENVELOPE, horizon=0.0)
