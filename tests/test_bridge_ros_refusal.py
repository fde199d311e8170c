"""A publisher's refusal, read out of rospy's report and said once."""

from __future__ import annotations

import logging

import pytest

from automata.bridges.ros_refusal import ROSPY_INTERNAL, RefusalLog, parse

OTHER_TYPE = (
    "unable to create subscriber transport: remote error reported: topic types do not match: "
    "[amrl_msgs/Localization2DMsg] vs. [geometry_msgs/Pose2D].  Will try again in 0.5s"
)
OTHER_LAYOUT = (
    "unable to create subscriber transport: remote error reported: Client [/b] wants topic "
    "[/localization] to have datatype/md5sum [amrl_msgs/Localization2DMsg/4ce450daa8564e2fb59b"
    "919aebbbe26e], but our version has [amrl_msgs/Localization2DMsg/2f850cd7d3f9c12cf45451076"
    "0afdfaa] Dropping connection..  Will try again in 1.0s"
)


def test_another_type_names_both_types() -> None:
    r = parse(OTHER_TYPE, "/localization")
    assert r is not None
    assert (r.topic, r.want_type, r.have_type) == (
        "/localization",
        "amrl_msgs/Localization2DMsg",
        "geometry_msgs/Pose2D",
    )
    assert "another message type" in str(r)


def test_another_layout_names_both_md5s() -> None:
    r = parse(OTHER_LAYOUT, "/ignored")
    assert r is not None
    assert r.topic == "/localization"
    assert (r.want_md5, r.have_md5) == (
        "4ce450daa8564e2fb59b919aebbbe26e",
        "2f850cd7d3f9c12cf454510760afdfaa",
    )
    assert "layout" in str(r)
    assert "md5 2f850cd7" in str(r)


def test_other_reports_are_not_refusals() -> None:
    assert parse("unable to create subscriber transport: connection refused", "/scan") is None


def test_each_refusal_is_logged_once(caplog: pytest.LogCaptureFixture) -> None:
    handler = RefusalLog.install("/localization")
    rospy_log = logging.getLogger(ROSPY_INTERNAL)
    try:
        with caplog.at_level(logging.ERROR, logger="automata.bridges.ros_refusal"):
            for _ in range(3):
                rospy_log.error(OTHER_TYPE)
                rospy_log.error(OTHER_LAYOUT)
            rospy_log.error("unrelated")
    finally:
        rospy_log.removeHandler(handler)
    said = [r.getMessage() for r in caplog.records if r.name == "automata.bridges.ros_refusal"]
    assert len(said) == 2
    assert said[0].startswith("refusing /localization: its publisher sends geometry_msgs/Pose2D")
