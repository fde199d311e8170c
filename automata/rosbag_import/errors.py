"""What can go wrong importing a bag, and whose fault it was: each names the bag, the topic
and the rule."""

from __future__ import annotations

from typing import Final

# The rules a bag must keep; an error names the first one it breaks.
RULES: Final[dict[str, str]] = {
    "unreadable": "the file is not a ROS 1 bag, a ROS 2 bag directory or an MCAP bag rosbags "
    "reads, or a message in it does not decode",
    "missing_topic": "a topic training needs (IMU, odometry, commands) is not in the bag",
    "wrong_type": "a mapped topic carries another message type than its role reads",
    "imu_rate": "the IMU is slower than the rate of the model's window: its samples cannot "
    "fill the window the policy is trained on",
    "imu_frame": "gravity does not point along +z down after the frame conversion: the IMU is "
    "in another frame than --imu-frame says (the recordings' is the VN-100's x forward, "
    "y right, z down)",
    "time_backwards": "a topic's stamps go backwards: the samples' order is not their time's",
    "output_exists": "--out names a directory that is not empty: nothing is overwritten",
}


class BagImportError(Exception):
    """Base of every error ``automata import`` raises."""

    def __init__(self, bag: str, topic: str, rule: str, detail: str) -> None:
        self.bag = bag
        self.topic = topic
        self.rule = rule
        self.detail = detail
        where = f"{bag}: {topic}" if topic else bag
        super().__init__(f"{where}: {detail} (rule: {rule})")


class BagReadError(BagImportError, OSError):
    """The bag cannot be opened or one of its messages decoded."""

    def __init__(self, bag: str, detail: str, topic: str = "") -> None:
        super().__init__(bag, topic, "unreadable", detail)


class BagRuleError(BagImportError, ValueError):
    """The bag reads but breaks a rule (``RULES``): nothing of it is written."""


class OutputExistsError(BagImportError, FileExistsError):
    def __init__(self, out: str) -> None:
        super().__init__(out, "", "output_exists", "exists and is not empty")
