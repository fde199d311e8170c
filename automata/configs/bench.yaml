# The mocked car (automata/bench): the real process against fake devices on this machine.
# The fakes create their serial ports as ptys behind stable symlinks; the bench passes the
# paths it actually made (and any ephemeral TCP/UDP ports) as overrides, e.g.
#   automata run --config automata/configs/bench.yaml \
#       --set imu.port=/tmp/bench-1234/vn100 --set vesc.port=/tmp/bench-1234/vesc \
#       --set lidar.port=40123 --set record.directory=/tmp/bench-1234/rec
# or from Python: config.load(config.shipped("bench"), overrides={"imu.port": ...}).
# Everything not stated here is the real car's default (automata/config.py), so the bench
# drives with the same car constants and supervisor limits.

imu:
  port: /tmp/automata-bench/vn100   # FakeVn100's pty symlink (overridden by the bench)
  mode: binary              # the fake boots in VNYMR and must be configured, like the sensor

vesc:
  port: /tmp/automata-bench/vesc    # FakeVesc's pty symlink (overridden by the bench)

lidar:
  transport: tcp            # FakeHokuyo is a SCIP 2.0 TCP server, like the sensor
  host: 127.0.0.1           # the fake listens on loopback only
  port: 10940               # the bench usually passes an ephemeral port instead
  bind_host: 127.0.0.1      # with transport udp: where FakeHokuyo's relay sends its scans

localization:
  bind_host: 127.0.0.1      # PosePublisher sends LOC2 datagrams over loopback
  port: 5005                # the bench usually passes an ephemeral port instead
  age_from: auto            # loopback: by stamp, so the fault bench's pose lag shows as stale

joystick:
  device: /tmp/automata-bench/js0   # no gamepad on the bench
  required: false           # the process must start without one

heartbeat:
  bind_host: 127.0.0.1      # FakeHeartbeat sends OPHB datagrams over loopback
  port: 5006                # the bench usually passes an ephemeral port instead

collect:
  # The simulated tracks are 1.0 m corridors (automata/bench/sim/track.py): the random driver's
  # fence hugs the route, with room for the car's half width to the walls.
  curvature_perturbation: 0.5  # 1/m, route drive: added to the planner's curvature, +-
  geofence_m: 0.3           # m from the route: 0.14 m of car and 0.06 m to spare to the walls
  geofence_polygon: []      # no polygon: the corridor follows the route
  geofence_margin: 0.12     # m: heading out within this of the fence, it steers back
  reaction_time: 0.3        # s: the simulated car's 0.09 s latency and 0.2 s motor lag

supervisor:
  lidar_blind_fraction: 0.5  # as the car: over half the beams ahead failing is a stop
  # BENCH ONLY: the mocked car has no operator to hold the deadman button, so the car arms
  # as soon as every input is fresh. The runtime logs a loud warning when this is false.
  # Never copy this line into a real car's config.
  require_deadman: false
  joystick_max_age: 0.250   # s, as on the car: what the fault bench measures against
  deadman_link: joystick    # the bench's FakeJoystick (when a test plugs one in)

route:
  file: ../tracks/backyard_8turn.yaml  # the same track as the real car

record:
  directory: /tmp/automata-bench/recordings  # scratch space; tests pass their tmp_path

status:
  interval: 1.0             # s between status lines

viz:
  enabled: true             # the live view of the mocked car (automata bench wire-lap --viz)
  port: 0                   # any free port, logged at start: two runs never collide
