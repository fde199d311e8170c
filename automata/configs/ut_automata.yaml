# The real car: UT Automata (1/10 scale, VN-100 + Hokuyo UST-10LX + VESC), current era.
# Copy to /etc/automata/car.yaml and edit there. Check with:
#   automata check-config /etc/automata/car.yaml
# Relative paths resolve against this file's directory: in a copy, make route.file and
# controller.model absolute. Units: m, s, m/s, 1/m, rad.

imu:
  port: /dev/vn100          # udev symlink (systemd/): stable across USB re-enumeration
  baud: 115200              # factory default; 200 Hz binary output uses 66% of it
  rate_hz: 200              # the IKD model's IMU window is 100 samples = 0.5 s at 200 Hz
  mode: binary              # TimeStartup+AngularRate+Accel; ASCII at 200 Hz would not fit the line
  required: true            # no IMU, no learned command: the car must not start without it

vesc:
  port: /dev/vesc           # udev symlink to the VESC's USB-CDC port
  baud: 115200              # ignored by USB-CDC, used when wired to the UART
  command_rate_hz: 25.0     # keepalive after 40 ms without a command; >= 20 Hz feeds the firmware
  poll_rate_hz: 50.0        # GET_VALUES rate: wheel odometry for recording and staleness
  brake_current_a: 20.0     # current used to hold the car once stopped (e-stop, shutdown)
  required: true            # the motor controller is the car

lidar:
  transport: tcp            # the UST-10LX speaks SCIP 2.0 over TCP only
  host: 192.168.0.10        # the sensor's factory address
  port: 10940               # the sensor's factory port (udp: the local port the relay sends to)
  bind_host: 127.0.0.1      # udp only: where a relay's datagrams arrive; loopback, like poses
  allow_sources: []         # udp only: the relay addresses accepted; empty: any sender
  first_step: 0             # the whole 270 degree field of view ...
  last_step: 1080           # ... 1081 steps of 0.25 degree
  cluster: 1                # full resolution: obstacles at 3 m are a few beams wide
  mount_x: 0.2              # m ahead of the rear axle, where the sensor sits on the car
  required: true            # obstacle checks need scans
  republish: 127.0.0.1:10941  # tcp: a copy of each scan for ENML (bridges.udp_scan -> /scan)

localization:
  bind_host: 127.0.0.1      # the ENML bridge runs on the Jetson: never listen off-board
  port: 5005                # where the bridge sends LOC2 datagrams
  allow_sources: []         # empty: any sender on loopback
  age_from: auto            # auto: by stamp on a loopback bind (a lagging ENML is stale)
  required: true            # the route is followed in the map frame

joystick:
  device: /dev/joystick     # the F710 receiver, by its stable udev name (systemd/99-automata.rules)
  throttle_axis: 1          # left stick vertical
  steering_axis: 3          # right stick horizontal
  invert_throttle: true     # the stick reads negative when pushed forward
  invert_steering: true     # the stick reads positive to the right; curvature is left-positive
  deadman_button: 4         # LB: hold to run, release to stop
  estop_button: 1           # B: latches a stop until the deadman is released and pressed again
  teleop_max_speed: 3.0     # m/s at full throttle in collect mode: the paper's 0..3 m/s
  required: true            # the real car always has an operator holding the deadman

heartbeat:
  bind_host: 127.0.0.1      # OPHB deadman heartbeats; a laptop on the car's network needs the
  port: 5006                #   car's address here and its own in allow_sources
  allow_sources: []         # empty: any sender on loopback (required when bind_host is not)

car:
  wheelbase: 0.324          # m, front to rear axle: curvature -> steering angle
  length: 0.535             # m, bumper to bumper: the collision footprint
  width: 0.281              # m
  rear_overhang: 0.1055     # m, rear axle to rear bumper: where the footprint starts
  speed_to_erpm_gain: 5356.0         # ERPM per m/s (check the sign on the car: drivers disagree)
  speed_to_erpm_offset: 180.0        # ERPM at rest; the 2021 experiments used 160
  steering_angle_to_servo_gain: -0.9015  # servo units per rad; negative: left is below centre
  steering_angle_to_servo_offset: 0.5    # servo centre (2021 experiments: 0.426)
  servo_min: 0.05           # the car's servo clamp: steering never commands past it
  servo_max: 0.95           # ... and its other end
  erpm_limit: 53740.0       # the VESC's configured limit (2021 experiments: 44000)
  max_speed: 3.0            # m/s, every command is clipped to it; the paper's data is 0..3 m/s
  max_accel: 6.0            # m/s^2, the car's configured limit (PROTOCOLS.md)
  max_decel: 6.0            # m/s^2, ditto; every supervisor stop brakes at this rate
  max_curvature: 1.35       # 1/m, the plan's arcs and the joystick's full stick: the paper's range
  max_command_curvature: null  # 1/m, what may be commanded, the IKD's correction included
                            # (null: all the servo steers, about 1.68; the model steers past the
                            # plan where the ground understeers)

controller:
  mode: baseline            # baseline | ablation | learned; learned needs model:
  model: null               # e.g. ../../models/backyard_learned.onnx (an exported IKD model)
  rate_hz: 40.0             # the control step's rate: one step per LiDAR scan
  target_speed: 2.0         # m/s along the route (the paper: 1.6..2.5 m/s)
  carrot_distance: 1.0      # m ahead on the route the baseline steers towards
  samples: 100              # candidate curvatures the baseline evaluates per step
  obstacle_margin: 0.05     # m added around the footprint in collision checks
  stop_margin: 0.3          # m kept free ahead of the bumper when stopping for an obstacle
  # An ensemble model (automata train --ensemble K) blends towards the baseline's command when
  # unsure; thresholds in units of the model's own validation calibration (a plain model: unused)
  uncertainty_low: 1.5      # u where the baseline's weight starts to rise from 0
  uncertainty_high: 3.0     # u from which the command is the baseline's
  uncertainty_blend_time: 0.2  # s: the shortest full swing of that weight (a blend, not a jump)
  imu_z_max: null           # IMU score at the edge of the known data; null: the model's own
  coverage_min_samples: 0   # a desired (v, |c|) cell with fewer training samples than this (in
                            # the model's metadata) glides to the baseline, counted; 0: no check

collect:
  drive: joystick           # joystick: the operator drives (the paper); random: the random
                            # driver, checked against the LiDAR and kept in the geofence; route:
                            # the baseline follows route.file at random speeds, perturbed
  speed_min: 0.0            # m/s, lower end of the random driver's speeds
  speed_max: 3.0            # m/s, the paper's 3 m/s
  curvature_max: 1.35       # 1/m, random curvatures in [-1.35, 1.35] as in the paper
  hold_min: 0.5             # s, shortest time one random (v, c) is held
  hold_max: 2.0             # s, longest: long enough to reach steady state
  seed: null                # null: a fresh seed each run (it is logged)
  curvature_perturbation: 0.5  # 1/m, route: added to the planner's curvature, +-, per hold
  speed_top_share: 0.5      # route: share of the holds aimed at speed_max, on the planner's
                            # own line (0: uniform draws only)
  speed_perturbation: 0.0   # m/s, route: added to the planner's speed, +-, per hold, within
                            # the stop the commanded arc's free path allows
  geofence_m: 2.0           # m, random: farthest from route.file; null: no distance fence;
                            # route: no offset pushes the car past geofence_m - margin
  geofence_polygon: []      # random: [[x, y], ...] fence in the map frame (m); []: none
  geofence_margin: 0.8      # m, random: nearer the fence and heading out, it steers back
                            # (>= the 0.74 m turning radius, so it turns before the fence)
  reaction_time: 0.3        # s, random/route: brake command to braking at max_decel (latency
                            # + motor response); the collectors' stops allow for it

route:
  file: ../tracks/backyard_8turn.yaml  # the paper's 8-turn backyard track
  search_window: 3.0        # m ahead of the last progress searched for the car's position

supervisor:
  imu_max_age: 0.020        # s: four IMU periods; an older window misleads the model
  localization_max_age: 0.250  # s: at 3 m/s that is 0.75 m driven on an old pose
  lidar_max_age: 0.150      # s: six scan periods; obstacles must be seen
  lidar_blind_fraction: 0.5 # stop when over half the beams ahead return errors (mud, tape)
  vesc_max_age: 0.250       # s: telemetry proves the motor controller is listening
  require_deadman: true     # the real car drives only while the operator holds LB
  joystick_max_age: 0.250   # s: the deadman's link must have proven itself alive this recently
  deadman_link: joystick    # joystick: the F710's LB (cannot prove liveness: check-config
                            #   warns); heartbeat: the OPHB sender's deadman, whose silence stops

record:
  enabled: true             # every run is training and debugging data
  directory: /var/lib/automata/recordings  # the service's state directory
  rotate_megabytes: 512.0   # a file small enough to copy off the car quickly
  rotate_seconds: 600.0     # ... or ten minutes, whichever comes first

status:
  interval: 1.0             # s between status lines in the journal
  latency_window: 400       # control steps for the step p50/p99: 10 s at 40 Hz

viz:
  enabled: false            # the live Foxglove view; true to watch the car (docs/guide.md: ssh tunnel)
  host: 127.0.0.1           # loopback: anything else lets anyone on the car's network watch
  port: 8765                # Foxglove's default; 0: any free port (logged at start)
  scan_hz: 10.0             # scans a second a viewer gets: plenty for a person
  imu_hz: 50.0              # IMU samples a second a viewer gets (of 200)
  max_hz: 40.0              # every other topic, a second (the control rate)
  backlog: 1024             # messages held per viewer before its oldest are dropped (~2 s)
