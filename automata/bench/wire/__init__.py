"""The wire bench: the real `automata run|collect` process on fake devices that speak the real
bytes (``devices``), with the simulator behind them (``sim_world``): ``bench`` (the fakes on
their links and the process), ``car`` (waiting on the car), ``lap`` (what `make bench` drives)
and ``collect`` (a real collection between walls)."""
