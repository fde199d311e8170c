"""Dataset rules on hand-made recordings with known answers."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from learn_scenarios import CMD_DT, T0_NS, Scenario

from automata.learn.dataset import RULES, DatasetConfig, build_dataset
from automata.learn.errors import DataError
from automata.messages import ImuSample
from automata.record.writer import RecordingWriter

Write = Callable[[Scenario], list[Path]]


def _rel(t_ns: np.ndarray) -> np.ndarray:
    return (t_ns - T0_NS) * 1e-9


def test_constant_turn_gives_exact_curvature_left_positive(write_scenario: Write) -> None:
    ds = build_dataset(write_scenario(Scenario(duration=10.0, yaw_rate=1.0)), split="none")
    assert len(ds) > 300
    np.testing.assert_allclose(ds.desired[:, 0], 2.0, rtol=1e-6)
    np.testing.assert_allclose(ds.desired[:, 1], 0.5, rtol=1e-6)  # omega/v, z-down flipped
    np.testing.assert_allclose(ds.command, np.tile([2.0, 0.5], (len(ds), 1)), rtol=1e-6)
    assert ds.imu.shape == (len(ds), 100, 6)
    np.testing.assert_allclose(ds.imu[:, :, 5], -1.0)  # y is the raw body-frame gyro

    right = build_dataset(write_scenario(Scenario(duration=5.0, yaw_rate=-0.6)), split="none")
    np.testing.assert_allclose(right.desired[:, 1], -0.3, rtol=1e-6)


def test_curvature_is_the_ratio_of_interval_averages(write_scenario: Write) -> None:
    s = Scenario(duration=10.0, yaw_rate=0.5)
    s.odom_v = 1.0 + 0.1 * s.odom_t  # accelerating: v is linear in time
    cfg = DatasetConfig(latency_s=0.08)
    ds = build_dataset(write_scenario(s), cfg, split="none")
    a = _rel(ds.t_ns) + 0.08
    b = a + CMD_DT
    v_expected = 1.0 + 0.1 * (a + b) / 2
    np.testing.assert_allclose(ds.desired[:, 0], v_expected, rtol=1e-5)
    np.testing.assert_allclose(ds.desired[:, 1], 0.5 / v_expected, rtol=1e-5)


def test_latency_shift_moves_the_measured_interval(write_scenario: Write) -> None:
    # The car starts turning at t = 15 s: the IMU reads 0 up to 14.995 s and 1 rad/s from
    # 15.000 s (linear in between). Commands sit at 12.5 ms + k * 25 ms.
    s = Scenario(duration=17.0, speed=2.0, yaw_rate=0.0)
    s.gyro[s.imu_t >= 15.0 - 1e-9, 2] = -1.0
    files = write_scenario(s)

    def c_r(latency: float) -> dict[float, float]:
        ds = build_dataset(files, DatasetConfig(latency_s=latency), split="none")
        rel = _rel(ds.t_ns)
        return {round(float(t), 4): float(c) for t, c in zip(rel, ds.desired[:, 1], strict=True)}

    shifted, unshifted = c_r(0.08), c_r(0.0)
    # Shifted by 80 ms: [t + 0.08, t + 0.105] reaches the turn for earlier commands.
    assert shifted[14.8875] == pytest.approx(0.0, abs=1e-7)
    assert shifted[14.9125] == pytest.approx(0.4, rel=1e-5)  # (0.0025 + 0.0175) / 0.025 / 2
    assert shifted[14.9375] == pytest.approx(0.5, rel=1e-6)
    # Unshifted: the same command measures no turn yet.
    assert unshifted[14.9375] == pytest.approx(0.0, abs=1e-7)
    assert unshifted[14.9875] == pytest.approx(0.3, rel=1e-5)  # (0.0025 + 0.0125) / 0.025 / 2
    assert unshifted[15.0125] == pytest.approx(0.5, rel=1e-6)


def test_each_drop_rule_counts_its_samples(write_scenario: Write) -> None:
    base = build_dataset(write_scenario(Scenario()), split="none")
    assert base.drops["command_gap"] == 1  # the last command has no interval
    assert base.drops["imu_window"] == 20  # the first 0.5 s has no full window
    assert sum(base.drops.values()) == 21

    s = Scenario()
    # command_gap: a 0.5 s pause in the commands: the command before it loses its interval.
    s.cmd_t = np.concatenate([s.cmd_t[s.cmd_t < 3.0], s.cmd_t[s.cmd_t >= 3.5]])
    s.cmd = s.cmd[: s.cmd_t.shape[0]]
    # imu_gap + imu_window: no IMU samples strictly between 10.0 and 10.1 s.
    keep = ~((s.imu_t > 10.0 + 1e-9) & (s.imu_t < 10.1 - 1e-9))
    s.imu_t, s.accel, s.gyro = s.imu_t[keep], s.accel[keep], s.gyro[keep]
    # odom_gap: no odometry strictly between 15.0 and 15.2 s.
    keep = ~((s.odom_t > 15.0 + 1e-9) & (s.odom_t < 15.2 - 1e-9))
    s.odom_t, s.odom_v = s.odom_t[keep], s.odom_v[keep]
    # non_finite: one NaN IMU sample at 20.0 s, one NaN command at 22.0125 s.
    s.accel[np.argmin(np.abs(s.imu_t - 20.0)), 0] = np.nan
    s.cmd[np.argmin(np.abs(s.cmd_t - 22.0125)), 1] = np.nan
    # low_speed: odometry 0.2 m/s from 5.0 to 6.0 s.
    s.odom_v[(s.odom_t >= 5.0 - 1e-9) & (s.odom_t <= 6.0 + 1e-9)] = 0.2
    # reverse, speed_outlier, curvature_outlier: by the commands.
    s.cmd[s.cmd_at(8.0, 9.0), 0] = -1.0
    s.cmd[s.cmd_at(12.0, 12.5), 0] = 7.0
    s.cmd[s.cmd_at(13.0, 13.25), 1] = 5.0
    ds = build_dataset(write_scenario(s), split="none")
    d = ds.drops
    assert d["command_gap"] == 2
    assert d["imu_gap"] == 5  # intervals [t+0.08, t+0.105] across the gap: t in (9.895, 10.02)
    # Stale (newest sample 10.0 older than 25 ms): 10.0375, 10.0625, 10.0875; window holding
    # the gap: 10.1125 ... 10.5875 (20). The first 0.5 s: 20.
    assert d["imu_window"] == 20 + 3 + 20
    assert d["odom_gap"] == 9  # t in (14.895, 15.12)
    assert d["non_finite"] == 20 + 1 + 1  # windows holding 20.0 s, the interval over it, cmd
    assert 39 <= d["low_speed"] <= 43  # 39 intervals wholly at 0.2 m/s, plus the ramps
    assert d["reverse"] == 40
    assert d["speed_outlier"] == 20
    assert d["curvature_outlier"] == 10
    assert len(ds) + sum(d.values()) == ds.candidates
    assert set(d) == set(RULES)


def test_gaps_are_measured_on_the_sensor_clock(write_scenario: Write) -> None:
    # The driver reads IMU packets in bursts of four: host stamps 20 ms apart, each burst on
    # one stamp, while the sensor's clock ticks every 5 ms.
    s = Scenario(duration=10.0, yaw_rate=1.0)
    s.imu_host_t = (np.floor(s.imu_t / 0.02 + 1e-9) + 1) * 0.02
    ds = build_dataset(write_scenario(s), split="none")
    assert ds.drops["imu_gap"] == 0
    assert ds.drops["imu_window"] == 20  # only the first half second, as without bursts
    np.testing.assert_allclose(ds.desired[:, 1], 0.5, rtol=1e-6)
    assert ds.imu.shape[1] == 100  # every sample of a burst is in the window
    no_sensor = Scenario(duration=10.0, yaw_rate=1.0)
    no_sensor.imu_t = s.imu_host_t  # the same stamps without a sensor clock: 20 ms gaps
    with pytest.raises(DataError, match="imu_gap"):
        build_dataset(write_scenario(no_sensor), split="none")


def test_block_split_with_guard(write_scenario: Write) -> None:
    cfg = DatasetConfig(block_s=5.0, val_fraction=0.2, guard_s=1.0)
    ds = build_dataset(write_scenario(Scenario()), cfg)
    rel = _rel(ds.t_ns)
    start = 0.5125  # the first sample with a full IMU window
    val_rel, train_rel = rel[ds.val] - start, rel[~ds.val] - start
    # Every 5th block of 5 s validates: block 4, [20, 25) s after the first sample.
    assert val_rel.min() >= 20.0 - 1e-6
    assert val_rel.max() < 25.0
    assert len(val_rel) == 200
    # Training samples within 1 s of it are dropped: (19, 20) and [25, 26).
    assert ds.drops["split_guard"] == 39 + 40
    gaps = np.abs(train_rel[:, None] - val_rel[None, :])
    assert gaps.min() >= 1.0 - 1e-6  # no training sample shares IMU data with validation
    assert ds.summary()["val_samples"] == 200


def test_sessions_are_split_and_never_merged(write_scenario: Write) -> None:
    a, b = write_scenario(Scenario()), write_scenario(Scenario())  # same clock, two runs
    cfg = DatasetConfig(block_s=5.0)
    ds = build_dataset([*a, *b], cfg)
    assert len(ds.sources) == 2
    for sess in (0, 1):
        in_sess = ds.session == sess
        assert ds.val[in_sess].any()
        assert (~ds.val[in_sess]).any()
        assert np.all(np.diff(ds.t_ns[in_sess]) > 0)  # each session in its own time order


def test_content_hash_follows_data_and_rules(write_scenario: Write) -> None:
    files = write_scenario(Scenario())
    cfg = DatasetConfig(block_s=5.0)
    h1 = build_dataset(files, cfg).content_hash
    assert h1 == build_dataset(files, cfg).content_hash
    assert h1.startswith("sha256:")
    assert build_dataset(files, dataclasses.replace(cfg, latency_s=0.05)).content_hash != h1
    other = write_scenario(Scenario(yaw_rate=0.9))  # same times, other values
    assert build_dataset(other, cfg).content_hash != h1
    src = build_dataset(files, cfg).sources[0]
    assert src.path == str(files[0])
    assert len(src.sha256) == 64


def test_no_commands_is_an_error_naming_the_file(tmp_path: Path) -> None:
    with RecordingWriter(tmp_path) as w:
        for i in range(400):
            t = T0_NS + i * 5_000_000
            w.put("/imu", t, ImuSample(t, None, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0)))
    with pytest.raises(DataError, match="needs /command/final") as e:
        build_dataset(w.files)
    assert str(w.files[0]) in str(e.value)


def test_all_dropped_names_the_rule(write_scenario: Write) -> None:
    files = write_scenario(Scenario(duration=5.0, speed=0.1))
    with pytest.raises(DataError, match="low_speed") as e:
        build_dataset(files)
    assert e.value.rule == "low_speed"
    assert str(files[0]) in str(e.value)


def test_too_short_for_a_split(write_scenario: Write) -> None:
    with pytest.raises(DataError, match="block split"):
        build_dataset(write_scenario(Scenario(duration=5.0)))


def test_unreadable_and_missing_input(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not a recording at all")
    with pytest.raises(DataError, match=r"bad\.mcap"):
        build_dataset([bad])
    with pytest.raises(DataError, match="no recording files"):
        build_dataset([])


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="val_fraction"):
        DatasetConfig(val_fraction=1.5)
    with pytest.raises(ValueError, match="latency_s"):
        dataclasses.replace(DatasetConfig(), latency_s=float("nan"))
