"""The shipped udev rules: each car device matched by vendor, product and serial."""

from __future__ import annotations

import pytest
from deploy_files import RULES, UNIT, parse_rule, parse_unit, rules

USB_IDS = {"vesc": ("0483", "5740"), "vn100": ("0403", "6001"), "joystick": ("046d", "c21f")}


def _rules() -> list[list[tuple[str, str, str]]]:
    return rules(RULES.read_text(encoding="utf-8"))


def _naming_rule(name: str) -> dict[str, tuple[str, str]]:
    found = [r for r in _rules() if ("SYMLINK", "+=", name) in r]
    assert len(found) == 1, f"{len(found)} rules name /dev/{name}"
    return {key: (op, value) for key, op, value in found[0]}


def test_parser_reads_keys_operators_and_values() -> None:
    rule = parse_rule('SUBSYSTEM=="tty", ATTRS{serial}=="A1", SYMLINK+="x", ATTR{device/t}="1"')
    assert rule == [
        ("SUBSYSTEM", "==", "tty"),
        ("ATTRS{serial}", "==", "A1"),
        ("SYMLINK", "+=", "x"),
        ("ATTR{device/t}", "=", "1"),
    ]
    with pytest.raises(ValueError, match="cannot parse"):
        parse_rule('SUBSYSTEM=="tty" SYMLINK+="x"')


@pytest.mark.parametrize("name", sorted(USB_IDS))
def test_device_matched_by_vendor_product_and_serial(name: str) -> None:
    rule = _naming_rule(name)
    vendor, product = USB_IDS[name]
    assert rule["ATTRS{idVendor}"] == ("==", vendor)
    assert rule["ATTRS{idProduct}"] == ("==", product)
    op, serial = rule["ATTRS{serial}"]
    assert op == "=="
    assert serial
    assert not set(serial) & set("*?[]|"), "a pattern would match more than one board"


@pytest.mark.parametrize("name", sorted(USB_IDS))
def test_device_is_tagged_for_systemd_and_owned_by_a_service_group(name: str) -> None:
    rule = _naming_rule(name)
    assert rule["TAG"] == ("+=", "systemd")
    groups = parse_unit(UNIT.read_text(encoding="utf-8"))["Service"]["SupplementaryGroups"]
    assert rule["GROUP"][1] in groups[0].split()
    # Owner and group only: other users get nothing.
    assert rule["MODE"] == ("=", "0660")


@pytest.mark.parametrize("name", ["vesc", "vn100"])
def test_serial_ports_are_kept_from_modemmanager(name: str) -> None:
    assert _naming_rule(name)["ENV{ID_MM_DEVICE_IGNORE}"] == ("=", "1")


def test_serials_are_placeholders_until_filled_in() -> None:
    # The shipped file must not match somebody's real board by accident.
    for name in USB_IDS:
        assert _naming_rule(name)["ATTRS{serial}"][1].startswith("CHANGE-ME")


def test_ftdi_latency_timer_for_the_imu_only() -> None:
    vn100 = _naming_rule("vn100")
    latency = [r for r in _rules() if any(k == "ATTR{device/latency_timer}" for k, _, _ in r)]
    assert len(latency) == 1
    rule = {key: (op, value) for key, op, value in latency[0]}
    assert rule["ACTION"] == ("==", "add")
    assert rule["ATTR{device/latency_timer}"] == ("=", "1")
    for key in ("SUBSYSTEM", "KERNEL", "ATTRS{idVendor}", "ATTRS{idProduct}", "ATTRS{serial}"):
        assert rule[key] == vn100[key], key


def test_every_rule_matches_before_it_assigns() -> None:
    for rule in _rules():
        ops = [op for _, op, _ in rule]
        assert "==" in ops
        first_assign = next(i for i, op in enumerate(ops) if op != "==")
        assert all(op != "==" for op in ops[first_assign:]), rule
