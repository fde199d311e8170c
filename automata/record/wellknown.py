"""The car's values as Foxglove's well-known messages: what its 3D panel draws (sans-IO).

Frames: ``map`` (the localizer's), ``base_link`` (the rear axle, x forward, y left) and
``laser`` (the Hokuyo, ``lidar.mount_x`` ahead of it). Every timestamp is the host clock the
recording's log times use (``t_host_ns``, monotonic or the bench's virtual ns), so the 3D panel
finds the transform of each scan and each plan at its own time; what holds at all times (the
laser mount, the route, the car's body) is stamped 0, as a static transform is in ROS.

The builders return ``foxglove.messages`` values; their ``encode()`` (protobuf, in the SDK's
Rust core) is what the recorder and the live view send.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, TypeAlias

from foxglove import messages as fm

from automata.config import Config
from automata.control.step import StepResult
from automata.messages import Pose, Scan
from automata.planning.route import Route

# What the builders return.
Drawn: TypeAlias = fm.LaserScan | fm.FrameTransform | fm.PoseInFrame | fm.SceneUpdate

FRAME_MAP: Final = "map"
FRAME_BASE: Final = "base_link"
FRAME_LASER: Final = "laser"

ENTITY_ROUTE: Final = "route"
ENTITY_CAR: Final = "car"
ENTITY_PLAN: Final = "plan"

# Points drawn along an arc: a smooth curve at the planner's 3-4 m horizon (each point costs
# the recorder ~0.4 us to build, 40 times a second).
_ARC_POINTS: Final = 16
_CAR_HEIGHT_M: Final = 0.15  # drawn only: the body as a box this tall
_ORIGIN: Final = fm.Timestamp(sec=0, nsec=0)

_ROUTE_COLOR: Final = fm.Color(r=0.3, g=0.6, b=1.0, a=0.9)
_CAR_COLOR: Final = fm.Color(r=0.9, g=0.9, b=0.9, a=0.6)
_BASELINE_COLOR: Final = fm.Color(r=0.2, g=0.9, b=0.3, a=1.0)  # u_B's arc
_FINAL_COLOR: Final = fm.Color(r=1.0, g=0.3, b=0.2, a=1.0)  # the arc actually commanded
_CARROT_COLOR: Final = fm.Color(r=1.0, g=0.6, b=0.0, a=1.0)


@dataclass(frozen=True, slots=True)
class CarBody:
    """What the 3D panel needs of the car: its box and where the LiDAR sits (config ``car``,
    ``lidar.mount_x``)."""

    length: float
    width: float
    rear_overhang: float  # rear axle (base_link) to the rear bumper
    laser_x: float  # m ahead of the rear axle

    @classmethod
    def of(cls, cfg: Config) -> CarBody:
        car = cfg.car
        return cls(car.length, car.width, car.rear_overhang, cfg.lidar.mount_x)


def timestamp(t_ns: int) -> fm.Timestamp:
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return fm.Timestamp(sec=sec, nsec=nsec)


def _yaw(theta: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0))


def _at_origin() -> fm.Pose:
    """No offset from the frame: a primitive drawn where its points say."""
    return fm.Pose(position=fm.Vector3(), orientation=_yaw(0.0))


def laser_scan(scan: Scan) -> fm.LaserScan:
    """The scan in the laser frame. Ranges are float32 made float64: exact both ways; the
    angles are only first and last (the recorder keeps the exact table beside it)."""
    angles = scan.angles
    first, last = (float(angles[0]), float(angles[-1])) if angles.size else (0.0, 0.0)
    return fm.LaserScan(
        timestamp=timestamp(scan.t_host_ns),
        frame_id=FRAME_LASER,
        pose=_at_origin(),
        start_angle=first,
        end_angle=last,
        ranges=scan.ranges_m.tolist(),  # float32 -> Python float is exact
    )


def _finite(pose: Pose) -> bool:
    return math.isfinite(pose.x) and math.isfinite(pose.y) and math.isfinite(pose.theta)


def pose_transform(pose: Pose) -> fm.FrameTransform | None:
    """map -> base_link at the pose's host time (None: the pose is not finite)."""
    if not _finite(pose):
        return None
    return fm.FrameTransform(
        timestamp=timestamp(pose.t_host_ns),
        parent_frame_id=FRAME_MAP,
        child_frame_id=FRAME_BASE,
        translation=fm.Vector3(x=pose.x, y=pose.y, z=0.0),
        rotation=_yaw(pose.theta),
    )


def pose_in_map(pose: Pose) -> fm.PoseInFrame | None:
    """The pose as a pose in the map frame (None: not finite)."""
    if not _finite(pose):
        return None
    return fm.PoseInFrame(
        timestamp=timestamp(pose.t_host_ns),
        frame_id=FRAME_MAP,
        pose=fm.Pose(position=fm.Vector3(x=pose.x, y=pose.y, z=0.0), orientation=_yaw(pose.theta)),
    )


def laser_mount(body: CarBody) -> fm.FrameTransform:
    """base_link -> laser, valid at all times."""
    return fm.FrameTransform(
        timestamp=_ORIGIN,
        parent_frame_id=FRAME_BASE,
        child_frame_id=FRAME_LASER,
        translation=fm.Vector3(x=body.laser_x, y=0.0, z=0.0),
        rotation=_yaw(0.0),
    )


def car_scene(body: CarBody) -> fm.SceneUpdate:
    """The car's body as a box on base_link, locked to that frame as it moves."""
    centre_x = body.length / 2.0 - body.rear_overhang
    box = fm.CubePrimitive(
        pose=fm.Pose(
            position=fm.Vector3(x=centre_x, y=0.0, z=_CAR_HEIGHT_M / 2.0), orientation=_yaw(0.0)
        ),
        size=fm.Vector3(x=body.length, y=body.width, z=_CAR_HEIGHT_M),
        color=_CAR_COLOR,
    )
    entity = fm.SceneEntity(
        timestamp=_ORIGIN, frame_id=FRAME_BASE, id=ENTITY_CAR, frame_locked=True, cubes=[box]
    )
    return fm.SceneUpdate(entities=[entity])


def route_scene(route: Route) -> fm.SceneUpdate:
    """The route's polyline in the map frame (a closed route's last vertex is its first)."""
    points = [fm.Point3(x=float(x), y=float(y), z=0.0) for x, y in route.points]
    line = fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineStrip,
        pose=_at_origin(),
        thickness=0.05,
        scale_invariant=False,
        points=points,
        color=_ROUTE_COLOR,
    )
    entity = fm.SceneEntity(timestamp=_ORIGIN, frame_id=FRAME_MAP, id=ENTITY_ROUTE, lines=[line])
    return fm.SceneUpdate(entities=[entity])


def _arc_point(curvature: float, s: float) -> fm.Point3:
    if abs(curvature) < 1e-6:
        return fm.Point3(x=s, y=0.0, z=0.02)
    turn = curvature * s
    return fm.Point3(x=math.sin(turn) / curvature, y=(1.0 - math.cos(turn)) / curvature, z=0.02)


def _arc(curvature: float, length: float, color: fm.Color) -> fm.LinePrimitive:
    """An arc from base_link's origin along x, turning left for positive curvature."""
    step = max(length, 0.0) / (_ARC_POINTS - 1)
    return fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineStrip,
        pose=_at_origin(),
        thickness=0.04,
        scale_invariant=False,
        points=[_arc_point(curvature, i * step) for i in range(_ARC_POINTS)],
        color=color,
    )


def plan_scene(result: StepResult, now_ns: int) -> fm.SceneUpdate:
    """One control step in base_link: the carrot, u_B's arc over its free path and the arc
    of the command sent over the same length (the IKD's correction is the gap between them).
    A step without a plan (no pose) or with a value that is not finite deletes the last one:
    a plan the car no longer has must not stay drawn."""
    d = result.decision
    final = result.final.command
    values = () if d is None else (d.carrot_x, d.carrot_y, d.curvature, d.free_path)
    if d is None or not all(math.isfinite(v) for v in (*values, final.curvature)):
        gone = fm.SceneEntityDeletion(
            timestamp=timestamp(now_ns), type=fm.SceneEntityDeletionType.MatchingId, id=ENTITY_PLAN
        )
        return fm.SceneUpdate(deletions=[gone])
    carrot = fm.SpherePrimitive(
        pose=fm.Pose(
            position=fm.Vector3(x=d.carrot_x, y=d.carrot_y, z=0.05), orientation=_yaw(0.0)
        ),
        size=fm.Vector3(x=0.2, y=0.2, z=0.2),
        color=_CARROT_COLOR,
    )
    entity = fm.SceneEntity(
        timestamp=timestamp(now_ns),
        frame_id=FRAME_BASE,
        id=ENTITY_PLAN,
        spheres=[carrot],
        lines=[
            _arc(d.curvature, d.free_path, _BASELINE_COLOR),
            _arc(final.curvature, d.free_path, _FINAL_COLOR),
        ],
    )
    return fm.SceneUpdate(entities=[entity])
