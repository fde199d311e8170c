"""The rules a config must keep beyond each key's own type and range, each stated once.

One function per section checks the keys of that section against each other; the
cross-section rules follow, each naming the key to change. `check` runs them all (after the
file converted without a problem) and reports every broken rule, so one pass lists them all.
A rule for a new key goes into its section's function, or into a cross-section function when
it reads another section. What is allowed but weakens the safety case is not a rule but a
warning (`safety`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from automata.config.derived import geofenced
from automata.config.schema import (
    LIDAR_DEFAULT_HOST,
    VN100_ASCII_RATES,
    CarConfig,
    CollectConfig,
    Config,
    ControllerConfig,
    HeartbeatConfig,
    ImuConfig,
    JoystickConfig,
    LidarConfig,
    LocalizationConfig,
    VizConfig,
)
from automata.model_contract import IMU_WINDOW_RATE_HZ
from automata.udp_sources import is_loopback, parse_address
from firmware_protocol import vn100

Report = Callable[[str, str], None]
"""Where a broken rule goes: ``report(key, why)``."""


def check(cfg: Config, report: Report) -> None:
    """Report every rule ``cfg`` breaks: the sections' own, then those across sections."""
    _imu(cfg.imu, report)
    _lidar(cfg.lidar, report)
    _localization(cfg.localization, report)
    _joystick(cfg.joystick, report)
    _heartbeat(cfg.heartbeat, report)
    _car(cfg.car, report)
    _controller(cfg.controller, report)
    _collect(cfg.collect, report)
    _viz(cfg.viz, report)
    _imu_clocks_the_step(cfg, report)
    _collect_drive_needs(cfg, report)
    _supervisor_ages(cfg, report)


# --- the sections' own rules, in the schema's order ----------------------------------------


def _imu(imu: ImuConfig, report: Report) -> None:
    if imu.mode == "binary" and vn100.BINARY_BASE_RATE_HZ % imu.rate_hz:
        rates = [r for r in range(1, 401) if vn100.BINARY_BASE_RATE_HZ % r == 0]
        report(
            "imu.rate_hz",
            f"{imu.rate_hz} is not 800 Hz divided by a whole number in binary mode "
            f"(allowed: {', '.join(map(str, rates))})",
        )
    if imu.mode == "ascii" and imu.rate_hz not in VN100_ASCII_RATES:
        report(
            "imu.rate_hz",
            f"{imu.rate_hz} is not an ASCII output rate of the VN-100 "
            f"(allowed: {', '.join(map(str, VN100_ASCII_RATES))})",
        )


def _lidar(lidar: LidarConfig, report: Report) -> None:
    if lidar.first_step > lidar.last_step:
        report("lidar.first_step", "must not exceed lidar.last_step")
    if lidar.transport == "udp" and lidar.host not in (LIDAR_DEFAULT_HOST, lidar.bind_host):
        # lidar.host was the UDP bind address before lidar.bind_host existed: a config that
        # still says so must not silently bind loopback instead.
        report(
            "lidar.host",
            f"{lidar.host!r} is not used with lidar.transport 'udp' (the sensor's address is "
            f"for tcp); the relay's datagrams arrive at lidar.bind_host ({lidar.bind_host!r})",
        )
    if lidar.republish and (problem := _republish_problem(lidar)):
        report("lidar.republish", problem)
    _allow_sources("lidar", lidar.allow_sources, report)


def _localization(loc: LocalizationConfig, report: Report) -> None:
    _allow_sources("localization", loc.allow_sources, report)


def _joystick(js: JoystickConfig, report: Report) -> None:
    if js.deadman_button == js.estop_button:
        report("joystick.estop_button", "must differ from joystick.deadman_button")
    if js.throttle_axis == js.steering_axis:
        report("joystick.steering_axis", "must differ from joystick.throttle_axis")


def _heartbeat(hb: HeartbeatConfig, report: Report) -> None:
    _allow_sources("heartbeat", hb.allow_sources, report)
    if not is_loopback(hb.bind_host) and not hb.allow_sources:
        report(
            "heartbeat.allow_sources",
            f"must name the senders when heartbeat.bind_host {hb.bind_host!r} is not loopback "
            "(anyone on that network could otherwise hold the deadman)",
        )


def _car(car: CarConfig, report: Report) -> None:
    if car.speed_to_erpm_gain == 0:
        report("car.speed_to_erpm_gain", "must not be 0 (speed could not be commanded)")
    if car.steering_angle_to_servo_gain == 0:
        report("car.steering_angle_to_servo_gain", "must not be 0 (steering could not move)")
    if car.servo_min >= car.servo_max:
        report("car.servo_min", f"{car.servo_min:g} must be below car.servo_max {car.servo_max:g}")
    elif not car.servo_min <= car.steering_angle_to_servo_offset <= car.servo_max:
        report(
            "car.steering_angle_to_servo_offset",
            f"{car.steering_angle_to_servo_offset:g} is outside the servo clamp "
            f"(allowed: car.servo_min {car.servo_min:g} to car.servo_max {car.servo_max:g})",
        )
    if abs(car.speed_to_erpm_offset) >= car.erpm_limit:
        report(
            "car.speed_to_erpm_offset",
            f"{car.speed_to_erpm_offset:g} must be smaller in size than car.erpm_limit "
            f"{car.erpm_limit:g}",
        )
    if car.max_command_curvature is not None and car.max_command_curvature < car.max_curvature:
        report(
            "car.max_command_curvature",
            f"{car.max_command_curvature:g} must not be below car.max_curvature "
            f"{car.max_curvature:g}: the supervisor would cut the plan's own arcs",
        )


def _controller(c: ControllerConfig, report: Report) -> None:
    # target_speed (and the collect ranges) may exceed car.max_speed: lowering the car's
    # limit for a cautious first run must not need three edits; the supervisor clips.
    if c.mode != "baseline" and c.model is None:
        report("controller.model", f"required when controller.mode is {c.mode!r} (an ONNX file)")
    if c.uncertainty_low >= c.uncertainty_high:
        report(
            "controller.uncertainty_low",
            f"{c.uncertainty_low:g} must be below controller.uncertainty_high "
            f"{c.uncertainty_high:g}",
        )


def _collect(col: CollectConfig, report: Report) -> None:
    if col.speed_min > col.speed_max:
        report("collect.speed_min", f"{col.speed_min:g} must not exceed collect.speed_max")
    if col.hold_min > col.hold_max:
        report("collect.hold_min", f"{col.hold_min:g} must not exceed collect.hold_max")
    if col.geofence_m is not None and 2.0 * col.geofence_margin >= col.geofence_m:
        report(
            "collect.geofence_margin",
            f"{col.geofence_margin:g} must be less than half of collect.geofence_m "
            f"{col.geofence_m:g} (the car steers back until it is twice the margin inside)",
        )
    _polygon(col.geofence_polygon, "collect.geofence_polygon", report)


def _viz(viz: VizConfig, report: Report) -> None:
    if not is_loopback(viz.host):  # loopback names are fine: nothing to look up off-board
        try:
            parse_address(viz.host)
        except ValueError:
            report(
                "viz.host",
                f"{viz.host!r} is not an IP address (the address the live view listens on; "
                "loopback is 127.0.0.1, every interface 0.0.0.0)",
            )


# --- across sections ----------------------------------------------------------------------


def _imu_clocks_the_step(cfg: Config, report: Report) -> None:
    """The IMU's rate against the control step's: the model's window and the step's clock."""
    c = cfg.controller
    if c.mode == "learned" and cfg.imu.rate_hz != IMU_WINDOW_RATE_HZ:
        report(
            "imu.rate_hz",
            f"{cfg.imu.rate_hz} is not allowed with controller.mode 'learned' "
            f"(allowed: {IMU_WINDOW_RATE_HZ}, the rate the IKD model's IMU window is "
            "defined at)",
        )
    # Each step is woken by the IMU packet that completes its period, so a period must be a
    # whole number of IMU packets.
    packets = cfg.imu.rate_hz / c.rate_hz
    if abs(packets - round(packets)) > 1e-9 or round(packets) < 1:
        whole = [r for r in range(1, 201) if cfg.imu.rate_hz % r == 0]
        report(
            "controller.rate_hz",
            f"{c.rate_hz:g} is not imu.rate_hz {cfg.imu.rate_hz} divided by a whole number "
            "(the IMU packet that completes a control period wakes the step; allowed, in "
            f"whole Hz: {', '.join(map(str, whole))}; or change imu.rate_hz)",
        )


def _collect_drive_needs(cfg: Config, report: Report) -> None:
    """What the automatic collect drives need: the sensors their checks read, the route."""
    col = cfg.collect
    if col.drive in ("random", "route") and not cfg.lidar.required:
        report(
            "lidar.required",
            f"must be true when collect.drive is {col.drive!r} (its collision check reads the "
            "scans: without them the car would drive blind)",
        )
    if col.drive == "route":
        if cfg.route.file is None:
            report("route.file", "required when collect.drive is 'route' (the route to follow)")
        if not cfg.localization.required:
            report(
                "localization.required",
                "must be true when collect.drive is 'route' (the route is followed on the pose)",
            )
    if col.drive == "random" and geofenced(cfg) and not cfg.localization.required:
        report(
            "localization.required",
            "must be true when collect.drive is 'random' with a geofence (the fence is "
            "checked on the pose); or drop collect.geofence_m and collect.geofence_polygon",
        )


def _supervisor_ages(cfg: Config, report: Report) -> None:
    """An age shorter than two sample periods makes a healthy device look stale between two
    samples (jitter of a single period is normal on a serial line)."""
    sup, imu, vesc = cfg.supervisor, cfg.imu, cfg.vesc
    if sup.imu_max_age < 2.0 / imu.rate_hz:
        report(
            "supervisor.imu_max_age",
            f"{sup.imu_max_age:g} s is under two IMU periods at imu.rate_hz {imu.rate_hz} "
            f"(allowed: at least {2.0 / imu.rate_hz:g})",
        )
    if sup.vesc_max_age < 2.0 / vesc.poll_rate_hz:
        report(
            "supervisor.vesc_max_age",
            f"{sup.vesc_max_age:g} s is under two telemetry periods at vesc.poll_rate_hz "
            f"{vesc.poll_rate_hz:g} (allowed: at least {2.0 / vesc.poll_rate_hz:g})",
        )


# --- what the rules share -----------------------------------------------------------------


def _allow_sources(section: str, allowed: Sequence[str], report: Report) -> None:
    """Senders are matched by address: each entry of ``<section>.allow_sources`` must be one."""
    for i, source in enumerate(allowed):
        try:
            parse_address(source)
        except ValueError:
            report(
                f"{section}.allow_sources[{i}]",
                f"{source!r} is not an IP address (senders are matched by address)",
            )


def _republish_problem(lidar: LidarConfig) -> str:
    """Why ``lidar.republish`` cannot be used ("" when it can)."""
    if lidar.transport != "tcp":
        return (
            "needs lidar.transport 'tcp': with 'udp' ROS owns the sensor and already has "
            "its scans (docs/lidar.md, 'The LiDAR: who owns it')"
        )
    host, sep, port = lidar.republish.rpartition(":")
    if not sep or not port.isdigit() or not 1 <= int(port) <= 65535:
        return f"{lidar.republish!r} is not 'ip:port' with a port in 1..65535"
    try:
        parse_address(host.strip("[]"))
    except ValueError:
        return (
            f"{host!r} is not an IP address (a name would make each send wait for a "
            "resolver; loopback is 127.0.0.1)"
        )
    return ""


def _polygon(polygon: Sequence[Sequence[float]], key: str, report: Report) -> None:
    if not polygon:
        return
    bad = [i for i, corner in enumerate(polygon) if len(corner) != 2]
    for i in bad:
        report(f"{key}[{i}]", f"expected [x, y], got {len(polygon[i])} numbers")
    if bad:
        return
    if len(polygon) < 3:
        report(key, f"needs at least 3 corners [x, y], got {len(polygon)}")
        return
    n = len(polygon)
    twice_area = sum(
        polygon[i][0] * polygon[(i + 1) % n][1] - polygon[(i + 1) % n][0] * polygon[i][1]
        for i in range(n)
    )
    if abs(twice_area) < 1e-6:
        report(key, "encloses no area (its corners lie on one line)")
        return
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # neighbours through the closing edge
            if _segments_cross(polygon[i], polygon[(i + 1) % n], polygon[j], polygon[(j + 1) % n]):
                report(
                    key,
                    f"edge {i}-{(i + 1) % n} crosses edge {j}-{(j + 1) % n}: the fence must "
                    "not cross itself (inside would be ambiguous)",
                )
                return


def _segments_cross(
    a: Sequence[float], b: Sequence[float], c: Sequence[float], d: Sequence[float]
) -> bool:
    def side(p: Sequence[float], q: Sequence[float], r: Sequence[float]) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    d1, d2 = side(c, d, a), side(c, d, b)
    d3, d4 = side(a, b, c), side(a, b, d)
    return ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and 0.0 not in (d1, d2, d3, d4)
