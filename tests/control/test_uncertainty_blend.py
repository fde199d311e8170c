"""The uncertainty blend: u from the ensemble's outputs, the ramp, the rate bound (virtual time)."""

from __future__ import annotations

import itertools
import math

import pytest

from automata.control.uncertainty_blend import (
    BlendSettings,
    UncertaintyBlend,
    blend,
    uncertainty,
)

STEP_NS = 25_000_000  # 40 Hz
SETTINGS = BlendSettings(low=1.5, high=3.0, blend_time_s=0.2)


def settled(u: float, w0: float = 0.0) -> UncertaintyBlend:
    b = UncertaintyBlend(SETTINGS)
    b.weight = w0
    b.update(u, 0)
    return b


def test_uncertainty_is_the_larger_term_in_calibration_units() -> None:
    ref = (0.1, 0.2)
    assert uncertainty((0.1, 0.1), 0.5, ref, 1.0) == pytest.approx(1.0)  # speed at its p95
    assert uncertainty((0.05, 0.6), 0.5, ref, 1.0) == pytest.approx(3.0)  # curvature
    assert uncertainty((0.0, 0.0), 2.5, ref, 1.0) == pytest.approx(2.5)  # the IMU's
    assert uncertainty((0.0, 0.0), 2.5, ref, 5.0) == pytest.approx(0.5)  # imu_z_max = 5


def test_one_member_has_no_spread_term_and_non_finite_is_maximal() -> None:
    assert uncertainty((0.3, 0.3), 0.2, (0.0, 0.0), 1.0) == pytest.approx(0.2)
    assert uncertainty((math.nan, 0.0), 0.2, (0.1, 0.1), 1.0) == math.inf
    assert uncertainty((0.0, 0.0), math.nan, (0.1, 0.1), 1.0) == math.inf


def test_target_ramps_from_low_to_high() -> None:
    b = UncertaintyBlend(SETTINGS)
    assert b.target(0.0) == 0.0
    assert b.target(1.5) == 0.0
    assert b.target(2.25) == pytest.approx(0.5)
    assert b.target(3.0) == 1.0
    assert b.target(math.inf) == 1.0


def test_weight_moves_at_most_dt_over_blend_time() -> None:
    b = settled(0.0)
    assert b.weight == 0.0
    ws = [b.update(math.inf, STEP_NS * i) for i in range(1, 12)]
    steps = [ws[0]] + [b - a for a, b in itertools.pairwise(ws)]
    assert max(steps) <= STEP_NS * 1e-9 / 0.2 + 1e-12  # 0.125 per 25 ms step
    assert ws[3] < 1.0  # not there after 0.1 s
    assert ws[7] == pytest.approx(1.0)  # there after 0.2 s
    # and back down at the same bounded rate
    t = STEP_NS * 11  # the last step above
    down = [b.update(0.0, t + STEP_NS * i) for i in range(1, 4)]
    assert down == pytest.approx([0.875, 0.75, 0.625])


def test_a_long_gap_allows_at_most_the_swing_of_its_length() -> None:
    b = settled(0.0)
    assert b.update(math.inf, 50_000_000) == pytest.approx(0.25)  # 50 ms: a quarter
    assert b.update(math.inf, 50_000_000) == pytest.approx(0.25)  # no time: no change
    assert b.update(math.inf, 40_000_000) == pytest.approx(0.25)  # time going back: none


def test_starts_from_the_baseline_and_glides_in() -> None:
    b = UncertaintyBlend(SETTINGS)
    assert b.update(0.0, 1_000_000_000) == 1.0  # the first step: no time has passed
    assert b.update(0.0, 1_000_000_000 + STEP_NS) == pytest.approx(0.875)
    b.on_baseline(2_000_000_000)
    assert b.weight == 1.0
    assert b.update(0.0, 2_000_000_000 + STEP_NS) == pytest.approx(0.875)


def test_blend_is_exact_at_both_ends() -> None:
    assert blend(2.3, 2.0, 0.0) == 2.3
    assert blend(2.3, 2.0, 1.0) == 2.0
    assert blend(2.4, 2.0, 0.25) == pytest.approx(2.3)


def test_settings_refuse_an_empty_ramp() -> None:
    with pytest.raises(ValueError, match="low < high"):
        BlendSettings(low=2.0, high=2.0)


def test_config_refuses_thresholds_out_of_order() -> None:
    from automata import config

    with pytest.raises(config.ConfigError) as e:
        config.load(
            config.shipped("ut_automata"),
            overrides={"controller.uncertainty_low": "3.0", "controller.uncertainty_high": "2.0"},
        )
    assert "controller.uncertainty_low" in e.value.keys


def test_config_keys_reach_the_blend() -> None:
    from automata import config
    from automata.control.ikd import blend_settings

    cfg = config.load(config.shipped("ut_automata"), overrides={"controller.imu_z_max": "4.0"})
    s = blend_settings(cfg.controller)
    assert (s.low, s.high, s.blend_time_s, s.imu_z_max) == (1.5, 3.0, 0.2, 4.0)
