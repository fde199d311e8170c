"""The safety warnings: a config that can be used, but weakens the safety case.

`check-config` prints them after the config and `automata run` logs them at start; neither
refuses the config, because each is a choice an operator may make on purpose (a laptop's
address to accept heartbeats from, a random drive on open ground). What cannot be used at all
is a rule (`rules`) and refused at load. Every warning is here, in the order `warnings`
lists them.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from automata.config.derived import geofenced
from automata.config.problems import Problem
from automata.config.schema import Config
from automata.udp_sources import is_loopback


@dataclass(frozen=True, slots=True)
class UdpInput:
    """An input that listens for datagrams: where it binds and whom it accepts, with the keys
    that set them (for the warning's key path)."""

    bind_key: str  # e.g. "localization.bind_host"
    bind_host: str
    allow_key: str  # e.g. "localization.allow_sources"
    allow_sources: tuple[str, ...] = ()

    @classmethod
    def of(cls, section: str, cfg: Any) -> UdpInput:
        """The input of a config section with ``bind_host`` and ``allow_sources`` keys."""
        return cls(
            f"{section}.bind_host", cfg.bind_host, f"{section}.allow_sources", cfg.allow_sources
        )


def udp_inputs(cfg: Config) -> tuple[UdpInput, ...]:
    """Every input of ``cfg`` that binds a UDP socket; a new datagram input adds one line."""
    inputs = [UdpInput.of("localization", cfg.localization)]
    if cfg.lidar.transport == "udp":
        inputs.append(UdpInput.of("lidar", cfg.lidar))
    inputs.append(UdpInput.of("heartbeat", cfg.heartbeat))  # always bound (operator link)
    return tuple(inputs)


def off_loopback_warnings(inputs: Iterable[UdpInput]) -> list[Problem]:
    """One warning per input bound to an address other hosts can reach."""
    out = []
    for i in inputs:
        if is_loopback(i.bind_host):
            continue
        if i.allow_sources:
            who = f"only {i.allow_key} ({', '.join(i.allow_sources)}) are accepted"
            why = "but a source address is easy to forge on a shared network"
        else:
            who = f"{i.allow_key} is empty, so any host on that network"
            why = "can send this input (list the sender there, or bind 127.0.0.1)"
        out.append(Problem(i.bind_key, f"{i.bind_host!r} is not loopback: {who} {why}"))
    return out


def warnings(cfg: Config) -> tuple[Problem, ...]:
    """What `check-config` warns about (and `automata run` logs): allowed, but worth a look."""
    out = off_loopback_warnings(udp_inputs(cfg))
    loc = cfg.localization
    loopback = is_loopback(loc.bind_host)
    if loc.age_from == "arrival" and loopback:
        out.append(
            Problem(
                "localization.age_from",
                "'arrival' with a loopback bind: a localizer that lags still looks fresh "
                "while its datagrams arrive on time (auto judges by the pose's stamp here)",
            )
        )
    if loc.age_from == "stamp" and not loopback:
        out.append(
            Problem(
                "localization.age_from",
                f"'stamp' with localization.bind_host {loc.bind_host!r}: the sender's clock "
                "must agree with this computer's (NTP or PTP), or every pose is stale or "
                "from the future",
            )
        )
    target = cfg.lidar.republish_target
    if target is not None and not is_loopback(target[0]):
        out.append(
            Problem(
                "lidar.republish",
                f"{target[0]} is not loopback: every scan goes onto that network (the bridge "
                "is meant to run on this computer)",
            )
        )
    viz = cfg.viz
    if viz.enabled and not is_loopback(viz.host):
        out.append(
            Problem(
                "viz.host",
                f"{viz.host!r} is not loopback: anyone on that network can open the live view "
                "and watch the car (read-only), and every viewer adds to the car's CPU load "
                "(watch through an ssh tunnel to 127.0.0.1 instead)",
            )
        )
    if cfg.vesc.command_rate_hz > cfg.controller.rate_hz:
        out.append(
            Problem(
                "vesc.command_rate_hz",
                f"{cfg.vesc.command_rate_hz:g} Hz is over controller.rate_hz "
                f"{cfg.controller.rate_hz:g}: the keepalive repeats every command before the "
                "next step writes its own (twice the frames, nothing gained); at or under the "
                "control rate it fires only when the loop is late",
            )
        )
    out.extend(operator_link_warnings(cfg))
    out.extend(collect_warnings(cfg))
    return tuple(out)


# What check-config prints for a config that loads but leaves a hazard to the operator.
GAMEPAD_LIVENESS_WARNING = (
    "the deadman is the gamepad's button (supervisor.deadman_link: joystick), and a gamepad on "
    "the Linux joystick API cannot prove it is alive: it reports changes only, and the F710's "
    "receiver stays plugged in when the pad goes out of range or its batteries die. A deadman "
    "held at that moment stays held: the car drives on, and the pad's own e-stop no longer "
    "reaches it. Keep the pad close with fresh batteries and a hand ready to stop the car "
    "another way, or use supervisor.deadman_link: heartbeat (python -m "
    "automata.bridges.heartbeat), whose silence stops the car within "
    "supervisor.joystick_max_age"
)


def operator_link_warnings(cfg: Config) -> tuple[Problem, ...]:
    """What the operator must know about the deadman's link, naming the key that decides it.

    (``require_deadman: false`` is the bench's choice, logged loudly by the runtime.)
    """
    sup = cfg.supervisor
    if sup.require_deadman and sup.deadman_link == "joystick":
        return (Problem("supervisor.deadman_link", GAMEPAD_LIVENESS_WARNING),)
    return ()


def collect_warnings(cfg: Config) -> tuple[Problem, ...]:
    """What the collect drives leave to the operator (part of ``warnings``)."""
    out: list[Problem] = []
    col = cfg.collect
    if col.drive == "random":
        if not geofenced(cfg):
            out.append(
                Problem(
                    "collect.geofence_m",
                    "collect.drive is 'random' with no geofence: only the LiDAR collision "
                    "check keeps the car off obstacles, and nothing keeps it in the area "
                    "(set route.file with collect.geofence_m, or collect.geofence_polygon)",
                )
            )
        else:
            radius = 1.0 / max(min(col.curvature_max, cfg.car.max_curvature), 1e-9)
            if col.geofence_margin < radius:
                out.append(
                    Problem(
                        "collect.geofence_margin",
                        f"{col.geofence_margin:g} m is less than the tightest turning radius "
                        f"{radius:.2f} m: heading straight out, the car can cross the fence by "
                        f"up to {radius - col.geofence_margin:.2f} m before it has turned back",
                    )
                )
    return tuple(out)
