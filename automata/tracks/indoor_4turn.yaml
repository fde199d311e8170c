# The indoor 4-turn track of the bench's unseen-terrain test (this project's own design, not
# the paper's track, whose layout is not public). A smooth wooden floor: see
# automata/bench/sim/terrain.py (INDOOR). Coordinates in metres, map frame; same shape as
# backyard_8turn.yaml. Counter-clockwise: T1 is a 180-degree hairpin (nodes 2-5), T2 a gentle
# S-bend on the back straight (nodes 6-7), T3 and T4 split the far end's 180 degrees
# (nodes 8-9 and 10-0). Lap 22.3 m.
name: indoor_4turn
source: "automata bench: designed for the generalisation test (hard T1 at 2.4-2.8 m/s)"
nodes:
  0: [0.0, 0.0]
  1: [4.0, 0.0]
  2: [7.4, 0.2]
  3: [8.8, 0.8]
  4: [9.0, 2.0]
  5: [7.9, 2.7]
  6: [5.8, 2.6]
  7: [4.3, 3.2]
  8: [2.2, 3.3]
  9: [0.5, 2.8]
  10: [-0.5, 1.5]
edges: [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 7], [7, 8], [8, 9], [9, 10], [10, 0]]
lap: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 0]
turns:
  T1: [9.2, 1.4]
  T2: [5.0, 3.0]
  T3: [0.8, 3.2]
  T4: [-0.6, 0.5]
