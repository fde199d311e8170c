"""The corridor width makes the backyard drivable slowly and its sharp turns hard when fast.

An ideal-kinematics pure-pursuit driver (tests/bench/sim_pursuit.py) on the backyard terrain:
the numbers behind ``automata.bench.sim.track.CORRIDOR_WIDTH`` (its docstring has the full sweep).
"""

from __future__ import annotations

from sim_pursuit import drive

from automata.bench.sim.simulator import SimConfig, Simulator
from automata.bench.sim.terrain import backyard, indoor
from automata.bench.sim.track import Track

SHARP = {"T4", "T5", "T6", "T7"}
FAST = SimConfig(imu=False)  # nothing reads the IMU here


def test_backyard_is_drivable_at_1_6(backyard_track: Track) -> None:
    for seed in (0, 1):
        sim = Simulator(backyard_track, backyard(seed), seed=seed, config=FAST)
        result = drive(sim, speed=1.6, laps=1.0)
        assert result.failures == [], [f.turn for f in result.failures]
        assert sim.lap == 1


def test_backyard_sharp_turns_are_hard_at_2_5(backyard_track: Track) -> None:
    failed = []
    for seed in (0, 1):
        sim = Simulator(backyard_track, backyard(seed), seed=seed, config=FAST)
        failed += [f.turn for f in drive(sim, speed=2.5, laps=1.0).failures]
    # Two laps pass 8 sharp-turn attempts; most must fail, mostly into a wall.
    assert sum(t in SHARP for t in failed) >= 5, failed


def test_indoor_first_turn_is_hard_at_2_6(indoor_track: Track) -> None:
    failed = []
    for seed in (0, 1):
        sim = Simulator(indoor_track, indoor(seed), seed=seed, config=FAST)
        failed += [f.turn for f in drive(sim, speed=2.6, laps=1.0).failures]
    assert "T1" in failed
    sim = Simulator(indoor_track, indoor(0), seed=0, config=FAST)
    assert drive(sim, speed=1.8, laps=1.0).failures == []
