"""The mocked car, in rooms, each importing only those below it (import-linter keeps them so):

- ``cli``: `automata bench ...`, parsing and printing only;
- ``faults``: the fault matrix on the wire bench (its scenarios, the operator's script, the
  analysis against the safety goals, the report);
- ``fast``: the fast mode (the runtime's control step on the simulator's virtual clock) and
  the paper's experiment on it (collection, training, laps, tables, plots, pace, seeds);
- ``wire``: the wire bench (the real process on fake devices that speak the real bytes over
  ptys, sockets and datagrams, with the simulator behind them);
- ``worlds``: the one registry of the bench's worlds (track, terrain, corridor, carrot);
- ``sim``: the simulator (car dynamics, terrain, track and walls, IMU and LiDAR synthesis,
  failures).
"""
