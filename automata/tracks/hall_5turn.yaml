# The hall 5-turn track of the bench's harder unseen test: this project's own
# design. A sealed concrete floor (cement, as on the backyard's patio) with patches of wet tile
# (automata/bench/sim/terrain.py, HALL and MATERIALS["wet_tile"]) under T2 and T4: smooth, so the
# IMU reads easy ground, but slippery, so the car turns much less than commanded there.
# Coordinates in metres, map frame; same shape as backyard_8turn.yaml.
# How it was designed: an L-shaped hall, counter-clockwise, so that it has both a right turn
# (T3, the inside corner of the L) and a 180-degree hairpin (T4), unlike indoor_4turn. T1 and
# T2 are roughly 90-degree left corners split over two nodes each, 1.3-1.6 m apart, like the
# backyard's T4; T5 closes the lap with a long left. T1 and T5 lie on plain concrete, T2 and T4
# on wet tile, T3 just past T2's patch. The patches, not the geometry, decide the failures:
# with the patches replaced by concrete the baseline (carrot 1.3 m) cleared every turn of 2 laps
# at 1.8, 2.2 and 2.6 m/s and failed 3 of 10 at 3.0 m/s; with them (3 laps per speed) it
# failed 1 of 15 turns at 1.6 m/s (T4), 3 at 1.8, 4 at 2.0, 6 at 2.2 and at 2.4 (T2 and T4 in
# every lap), never T1, T3 or T5: the experiment drives 1.6-2.4 m/s (HALL_SPEEDS in
# automata/bench/fast/experiment.py). Legs stay more than a corridor width apart
# (tests/bench/test_sim_track.py). Lap 22.7 m.
name: hall_5turn
source: "automata bench: designed for the unseen-terrain test (low vibration, poor grip)"
nodes:
  0: [0.0, 0.0]
  1: [5.4, 0.0]
  2: [6.7, 0.4]
  3: [7.2, 1.6]
  4: [7.0, 2.8]
  5: [5.9, 3.3]
  6: [4.6, 3.4]
  7: [3.9, 4.1]
  8: [3.7, 5.3]
  9: [2.9, 6.1]
  10: [1.7, 6.0]
  11: [1.0, 5.0]
  12: [0.8, 3.0]
  13: [0.5, 1.2]
edges: [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7], [7, 8], [8, 9], [9, 10],
        [10, 11], [11, 12], [12, 13], [13, 0]]
lap: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 0]
turns:
  T1: [6.9, 0.6]
  T2: [6.9, 3.0]
  T3: [4.3, 3.6]
  T4: [3.2, 5.9]
  T5: [0.5, 0.6]
