"""Config loading: every kind of mistake is an error that names its key path."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import pytest

from automata import config
from automata.config import Config, ConfigError


def _problem(raw: object, **kw: object) -> config.Problem:
    with pytest.raises(ConfigError) as info:
        config.from_dict(raw, **kw)  # type: ignore[arg-type]
    assert len(info.value.problems) == 1, info.value.problems
    return info.value.problems[0]


def _write(tmp_path: Path, text: str, name: str = "car.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# --- defaults and shipped files -----------------------------------------------------------


def test_empty_config_is_the_defaults() -> None:
    assert config.from_dict({}) == Config()


def test_defaults_are_the_current_car_constants() -> None:
    car = Config().car
    assert car.speed_to_erpm_gain == 5356.0
    assert car.speed_to_erpm_offset == 180.0
    assert car.steering_angle_to_servo_gain == -0.9015
    assert car.steering_angle_to_servo_offset == 0.5
    assert car.wheelbase == 0.324
    assert (car.servo_min, car.servo_max) == (0.05, 0.95)
    assert car.erpm_limit == 53740.0
    assert car.max_accel == car.max_decel == 6.0


@pytest.mark.parametrize("name", ["ut_automata", "bench"])
def test_shipped_configs_load_with_the_shipped_track(name: str) -> None:
    cfg = config.load(config.shipped(name))
    assert cfg.source == config.shipped(name).resolve()
    assert cfg.route.file == (config.SHIPPED_DIR.parent / "tracks" / "backyard_8turn.yaml")
    assert cfg.route.file.is_file()


def test_real_car_config_states_the_car_constants_and_requires_the_deadman() -> None:
    cfg = config.load(config.shipped("ut_automata"))
    assert cfg.car == config.CarConfig()
    assert cfg.supervisor.require_deadman is True
    assert cfg.supervisor.imu_max_age == 0.020
    assert cfg.supervisor.localization_max_age == 0.250
    assert cfg.supervisor.lidar_max_age == 0.150
    assert cfg.supervisor.vesc_max_age == 0.250
    assert (cfg.collect.speed_min, cfg.collect.speed_max, cfg.collect.curvature_max) == (
        0.0,
        3.0,
        1.35,
    )


def test_real_car_config_states_every_key() -> None:
    """The real car's file is the reference: every key written out (and so commented)."""
    import yaml

    raw = yaml.safe_load(config.shipped("ut_automata").read_text(encoding="utf-8"))
    assert raw.keys() == config.to_dict(Config()).keys()
    for section, keys in config.to_dict(Config()).items():
        assert raw[section].keys() == keys.keys(), section


def test_every_line_with_a_key_in_the_real_car_config_has_a_comment() -> None:
    checked = 0
    for line in config.shipped("ut_automata").read_text(encoding="utf-8").splitlines():
        stripped = line.strip()
        if stripped and not stripped.startswith("#") and line.startswith("  "):
            assert "#" in line, f"uncommented key: {line!r}"
            checked += 1
    assert checked > 30  # the file's keys were seen, not skipped


def test_bench_config_disables_the_deadman_and_uses_loopback() -> None:
    cfg = config.load(config.shipped("bench"))
    assert cfg.supervisor.require_deadman is False
    assert cfg.lidar.host == "127.0.0.1"
    assert cfg.localization.bind_host == "127.0.0.1"
    assert cfg.joystick.required is False
    assert cfg.car == config.CarConfig()


def test_the_live_view_is_off_on_the_car_on_loopback_and_on_in_the_bench_on_any_port() -> None:
    car = config.load(config.shipped("ut_automata")).viz
    assert (car.enabled, car.host, car.port) == (False, "127.0.0.1", 8765)
    assert car == config.VizConfig()
    bench = config.load(config.shipped("bench")).viz
    assert (bench.enabled, bench.host, bench.port) == (True, "127.0.0.1", 0)
    assert config.from_dict({"viz": {"host": "localhost"}}).viz.host == "localhost"


def test_a_live_view_off_loopback_warns_only_when_on() -> None:
    on = config.from_dict({"viz": {"enabled": True, "host": "0.0.0.0"}})
    (warning,) = (w for w in config.warnings(on) if w.key.startswith("viz."))
    assert warning.key == "viz.host"
    assert "anyone on that network" in warning.message
    off = config.from_dict({"viz": {"host": "0.0.0.0"}})
    assert not [w for w in config.warnings(off) if w.key.startswith("viz.")]


def test_to_yaml_round_trips(tmp_path: Path) -> None:
    cfg = config.load(config.shipped("bench"))
    again = config.load(_write(tmp_path, config.to_yaml(cfg)))
    assert config.to_dict(again) == config.to_dict(cfg)


# --- unknown keys -------------------------------------------------------------------------


def test_unknown_section_suggests_the_close_one() -> None:
    p = _problem({"imuu": {}})
    assert p.key == "imuu"
    assert "unknown key" in p.message
    assert "did you mean 'imu'?" in p.message
    assert "supervisor" in p.message  # the allowed keys are listed


def test_all_unknown_keys_are_reported_at_once() -> None:
    with pytest.raises(ConfigError) as info:
        config.from_dict({"supervisor": {"require_deadmen": False}, "car": {"wheelbse": 0.3}})
    assert info.value.keys == ("supervisor.require_deadmen", "car.wheelbse")
    text = str(info.value)
    assert "did you mean 'require_deadman'?" in text
    assert "did you mean 'wheelbase'?" in text


def test_unknown_key_without_a_close_match_lists_the_allowed() -> None:
    p = _problem({"imu": {"zzzz": 1}})
    assert p.key == "imu.zzzz"
    assert "did you mean" not in p.message
    assert "port, baud, rate_hz, mode, required" in p.message


def test_non_string_key_is_unknown() -> None:
    assert _problem({"imu": {5: 1}}).key == "imu.5"


# --- wrong types --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("raw", "key", "words"),
    [
        ({"imu": {"rate_hz": "fast"}}, "imu.rate_hz", "expected a whole number"),
        ({"imu": {"rate_hz": True}}, "imu.rate_hz", "expected a whole number"),
        ({"imu": {"rate_hz": 200.5}}, "imu.rate_hz", "expected a whole number"),
        ({"car": {"max_speed": "3"}}, "car.max_speed", "expected a number"),
        ({"car": {"max_speed": None}}, "car.max_speed", "expected a number, got null"),
        ({"imu": {"required": "yes"}}, "imu.required", "expected true or false"),
        ({"imu": {"port": 5}}, "imu.port", "expected a string"),
        ({"imu": {"port": ""}}, "imu.port", "must not be empty"),
        ({"localization": {"allow_sources": "1.2.3.4"}}, "localization.allow_sources", "list"),
        ({"localization": {"allow_sources": ["a", 3]}}, "localization.allow_sources[1]", "str"),
        ({"imu": [1, 2]}, "imu", "must be a mapping"),
        ({"imu": "x"}, "imu", "must be a mapping of keys (port, baud"),
    ],
)
def test_wrong_type_names_the_key_and_the_expected_type(raw: object, key: str, words: str) -> None:
    p = _problem(raw)
    assert p.key == key
    assert words in p.message


def test_top_level_must_be_a_mapping() -> None:
    p = _problem([1, 2])
    assert p.key == ""
    assert "top level must be a mapping" in p.message


def test_an_empty_section_means_defaults() -> None:
    assert config.from_dict({"imu": None}).imu == config.ImuConfig()


def test_whole_float_is_accepted_for_an_int_and_int_for_a_float() -> None:
    cfg = config.from_dict(
        {"imu": {"rate_hz": 100.0}, "controller": {"rate_hz": 20}, "car": {"max_speed": 2}}
    )
    assert cfg.imu.rate_hz == 100
    assert isinstance(cfg.imu.rate_hz, int)
    assert cfg.car.max_speed == 2.0
    assert isinstance(cfg.car.max_speed, float)


# --- ranges, choices, literals ------------------------------------------------------------


@pytest.mark.parametrize(
    ("raw", "key", "allowed"),
    [
        ({"controller": {"rate_hz": 0.5}}, "controller.rate_hz", "allowed: 1 to 200"),
        ({"car": {"max_decel": 0}}, "car.max_decel", "allowed: 0.1 to 50"),
        ({"lidar": {"port": 70000}}, "lidar.port", "allowed: 1 to 65535"),
        ({"vesc": {"command_rate_hz": 10}}, "vesc.command_rate_hz", "allowed: 20 to 1000"),
        ({"collect": {"seed": -1}}, "collect.seed", "allowed: 0 to"),
        ({"viz": {"scan_hz": 0}}, "viz.scan_hz", "allowed: 0.1 to 1000"),
        ({"viz": {"imu_hz": 0}}, "viz.imu_hz", "allowed: 0.1 to 1000"),
        ({"viz": {"max_hz": 0}}, "viz.max_hz", "allowed: 0.1 to 1000"),
        ({"viz": {"port": 65536}}, "viz.port", "allowed: 0 to 65535"),
        ({"viz": {"backlog": 8}}, "viz.backlog", "allowed: 32 to"),
    ],
)
def test_out_of_range_names_the_key_and_the_range(raw: object, key: str, allowed: str) -> None:
    p = _problem(raw)
    assert p.key == key
    assert "out of range" in p.message
    assert allowed in p.message


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_non_finite_numbers_are_refused(bad: float) -> None:
    p = _problem({"car": {"max_speed": bad}})
    assert p.key == "car.max_speed"
    assert "finite" in p.message


def test_nan_from_yaml_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        config.load(_write(tmp_path, "car:\n  max_speed: .nan\n"))
    assert info.value.keys == ("car.max_speed",)


def test_numeric_choice_lists_the_allowed_values() -> None:
    p = _problem({"imu": {"baud": 100000}})
    assert p.key == "imu.baud"
    assert "115200" in p.message
    assert "921600" in p.message


def test_bad_literal_lists_the_allowed_and_suggests() -> None:
    p = _problem({"controller": {"mode": "learnd"}})
    assert p.key == "controller.mode"
    assert "'baseline', 'ablation', 'learned'" in p.message
    assert "did you mean 'learned'?" in p.message


def test_literal_of_the_wrong_type() -> None:
    p = _problem({"lidar": {"transport": 5}})
    assert p.key == "lidar.transport"
    assert "'tcp', 'udp'" in p.message


# --- paths --------------------------------------------------------------------------------


def test_relative_paths_resolve_against_the_config_file(tmp_path: Path) -> None:
    (tmp_path / "models").mkdir()
    model = tmp_path / "models" / "m.onnx"
    model.write_bytes(b"x")
    sub = tmp_path / "etc"
    sub.mkdir()
    path = _write(
        sub,
        "controller:\n  mode: learned\n  model: ../models/m.onnx\nrecord:\n  directory: rec\n",
    )
    cfg = config.load(path)
    assert cfg.controller.model == model.resolve()
    assert cfg.record.directory == (sub / "rec").resolve()


def test_missing_file_names_the_key_and_the_resolved_path(tmp_path: Path) -> None:
    path = _write(tmp_path, "route:\n  file: tracks/nope.yaml\n")
    with pytest.raises(ConfigError) as info:
        config.load(path)
    (p,) = info.value.problems
    assert p.key == "route.file"
    assert str(tmp_path / "tracks" / "nope.yaml") in p.message
    assert "does not exist" in p.message
    assert str(path) in str(info.value)  # the file is named too


def test_a_directory_is_not_a_model_file(tmp_path: Path) -> None:
    p = _problem({"controller": {"model": str(tmp_path)}})
    assert p.key == "controller.model"
    assert "is not a file" in p.message


@pytest.mark.parametrize("bad", ["", 5, ["a"]])
def test_a_path_must_be_a_non_empty_string(bad: object) -> None:
    p = _problem({"record": {"directory": bad}})
    assert p.key == "record.directory"
    assert "expected a path" in p.message


@pytest.mark.parametrize("mode", ["ablation", "learned"])
def test_model_is_required_for_ablation_and_learned(mode: str) -> None:
    p = _problem({"controller": {"mode": mode}})
    assert p.key == "controller.model"
    assert "required" in p.message
    assert mode in p.message


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        config.load(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="not valid YAML"):
        config.load(_write(tmp_path, "imu: [\n"))


def test_duplicate_keys_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="duplicate key 'port'"):
        config.load(_write(tmp_path, "imu:\n  port: /dev/a\n  port: /dev/b\n"))


def test_an_empty_file_is_the_defaults(tmp_path: Path) -> None:
    cfg = config.load(_write(tmp_path, "# nothing\n"))
    assert config.to_dict(cfg) == config.to_dict(Config())


# --- what a command asks of a valid config, and derived configs ---------------------------


def test_a_route_is_asked_for_by_its_key() -> None:
    assert config.route_file(config.load(config.shipped("bench"))).is_file()
    cfg = config.load(config.shipped("bench"), overrides={"route.file": "null"})  # still valid
    with pytest.raises(ConfigError) as info:
        config.route_file(cfg)
    assert info.value.keys == ("route.file",)
    assert str(cfg.source) in str(info.value)


def test_with_target_speed_holds_the_key_to_its_range() -> None:
    cfg = Config()
    faster = config.with_target_speed(cfg, 2.7)
    assert faster.controller.target_speed == 2.7
    assert faster.controller == dataclasses.replace(cfg.controller, target_speed=2.7)
    assert faster.car == cfg.car
    with pytest.raises(ConfigError) as info:
        config.with_target_speed(cfg, -1.0)
    assert info.value.keys == ("controller.target_speed",)
    assert "allowed: 0 to 15" in str(info.value)
    with pytest.raises(ConfigError, match="must be finite"):
        config.with_target_speed(cfg, float("nan"))


def test_the_command_rate_floor_is_the_one_the_firmware_timeout_needs() -> None:
    assert config.MIN_COMMAND_RATE_HZ == 20.0
    assert config.from_dict({"vesc": {"command_rate_hz": 20}}).vesc.command_rate_hz == 20.0
    assert _problem({"vesc": {"command_rate_hz": 19.9}}).key == "vesc.command_rate_hz"


# --- rules across keys --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("raw", "key"),
    [
        ({"car": {"servo_min": 0.9, "servo_max": 0.1}}, "car.servo_min"),
        ({"car": {"servo_min": 0.5, "servo_max": 0.5}}, "car.servo_min"),  # could not steer
        ({"car": {"steering_angle_to_servo_offset": 0.99}}, "car.steering_angle_to_servo_offset"),
        ({"car": {"speed_to_erpm_gain": 0}}, "car.speed_to_erpm_gain"),
        ({"car": {"steering_angle_to_servo_gain": 0}}, "car.steering_angle_to_servo_gain"),
        ({"car": {"speed_to_erpm_offset": 60000}}, "car.speed_to_erpm_offset"),
        ({"car": {"max_command_curvature": 1.2}}, "car.max_command_curvature"),  # < the plan's
        ({"lidar": {"first_step": 900, "last_step": 100}}, "lidar.first_step"),
        ({"joystick": {"estop_button": 4}}, "joystick.estop_button"),
        ({"joystick": {"steering_axis": 1}}, "joystick.steering_axis"),
        ({"collect": {"speed_min": 2.5, "speed_max": 2.0}}, "collect.speed_min"),
        ({"collect": {"hold_min": 3.0}}, "collect.hold_min"),
        ({"imu": {"rate_hz": 300}, "controller": {"rate_hz": 20}}, "imu.rate_hz"),
        ({"controller": {"rate_hz": 30}}, "controller.rate_hz"),  # not 200 Hz / a whole number
        (
            {"imu": {"mode": "ascii", "rate_hz": 80}, "supervisor": {"imu_max_age": 1}},
            "imu.rate_hz",
        ),
        ({"supervisor": {"imu_max_age": 0.005}}, "supervisor.imu_max_age"),
        ({"vesc": {"poll_rate_hz": 5}}, "supervisor.vesc_max_age"),
        (
            {"localization": {"allow_sources": ["127.0.0.1", "bridge.local"]}},
            "localization.allow_sources[1]",
        ),
        ({"lidar": {"allow_sources": ["10.0.0"]}}, "lidar.allow_sources[0]"),
        # lidar.host was the UDP bind address: such a config must not silently bind loopback.
        ({"lidar": {"transport": "udp", "host": "0.0.0.0"}}, "lidar.host"),
        ({"heartbeat": {"bind_host": "0.0.0.0"}}, "heartbeat.allow_sources"),
        ({"heartbeat": {"bind_host": "192.168.1.20"}}, "heartbeat.allow_sources"),
        ({"viz": {"host": "car.local"}}, "viz.host"),  # a name would need a resolver
        ({"collect": {"drive": "route"}}, "route.file"),
        ({"collect": {"drive": "random"}, "lidar": {"required": False}}, "lidar.required"),
        ({"collect": {"drive": "route", "geofence_m": None}, "lidar": {"required": False}}, ""),
        ({"collect": {"geofence_margin": 1.0}}, "collect.geofence_margin"),
        ({"collect": {"geofence_polygon": [[0, 0], [1, 0]]}}, "collect.geofence_polygon"),
        ({"collect": {"geofence_polygon": [[0, 0], [1, 0, 2], [1, 1]]}}, ""),
        ({"collect": {"geofence_polygon": [[0, 0], [1, 1], [2, 2]]}}, "collect.geofence_polygon"),
        (
            {"collect": {"geofence_polygon": [[0, 0], [3, 0], [0, 1], [2, 2]]}},
            "collect.geofence_polygon",
        ),
    ],
)
def test_cross_field_rules_name_the_key_to_change(raw: object, key: str) -> None:
    if key:
        assert _problem(raw).key == key
        return
    with pytest.raises(ConfigError) as info:  # more than one problem, each named
        config.from_dict(raw)
    assert len(info.value.problems) >= 1
    assert all(p.key for p in info.value.problems)


def test_collect_drive_errors_name_each_key_and_the_reason() -> None:
    with pytest.raises(ConfigError) as info:
        config.from_dict(
            {"collect": {"drive": "route"}, "lidar": {"required": False}},
        )
    assert set(info.value.keys) == {"lidar.required", "route.file"}
    assert "drive blind" in str(info.value)
    with pytest.raises(ConfigError) as info:
        config.from_dict({"collect": {"geofence_polygon": [[0, 0], [1, 0, 2], [1, 1]]}})
    assert info.value.keys == ("collect.geofence_polygon[1]",)
    crossing = {"collect": {"geofence_polygon": [[0, 0], [3, 0], [0, 1], [2, 2]]}}
    assert "crosses" in _problem(crossing).message


def test_a_fenced_random_drive_needs_the_pose() -> None:
    route = str(config.SHIPPED_DIR.parent / "tracks" / "backyard_8turn.yaml")
    raw = {
        "collect": {"drive": "random"},
        "route": {"file": route},
        "localization": {"required": False},
    }
    assert _problem(raw).key == "localization.required"
    raw["collect"] = {"drive": "random", "geofence_m": None}  # no fence: no pose needed
    assert config.from_dict(raw).collect.geofence_m is None


def test_warnings_say_when_random_drive_has_no_geofence() -> None:
    unfenced = config.from_dict({"collect": {"drive": "random"}})  # no route.file
    warnings = config.collect_warnings(unfenced)
    assert [w.key for w in warnings] == ["collect.geofence_m"]
    assert "no geofence" in warnings[0].message
    real = config.load(config.shipped("ut_automata"), overrides={"collect.drive": "random"})
    assert config.collect_warnings(real) == ()  # fenced 2 m off the route, margin 0.8 m
    tight = config.load(
        config.shipped("ut_automata"),
        overrides={"collect.drive": "random", "collect.geofence_margin": "0.5"},
    )
    (w,) = config.collect_warnings(tight)
    assert w.key == "collect.geofence_margin"
    assert "turning radius 0.74 m" in w.message
    assert config.collect_warnings(config.load(config.shipped("ut_automata"))) == ()  # joystick


def test_a_geofence_polygon_round_trips_through_yaml(tmp_path: Path) -> None:
    cfg = config.from_dict({"collect": {"geofence_polygon": [[0, 0], [4, 0], [4, 3.5]]}})
    assert cfg.collect.geofence_polygon == ((0.0, 0.0), (4.0, 0.0), (4.0, 3.5))
    path = _write(tmp_path, config.to_yaml(cfg))
    assert config.load(path).collect.geofence_polygon == cfg.collect.geofence_polygon


def test_learned_mode_needs_the_models_imu_rate(tmp_path: Path) -> None:
    model = tmp_path / "m.onnx"
    model.write_bytes(b"x")
    raw = {
        "controller": {"mode": "learned", "model": str(model), "rate_hz": 20},
        "imu": {"rate_hz": 100},
    }
    p = _problem(raw)
    assert p.key == "imu.rate_hz"
    assert "200" in p.message


def test_a_control_period_is_a_whole_number_of_imu_packets() -> None:
    assert config.imu_divisor(config.from_dict({})) == 5  # 200 Hz IMU, 40 Hz control
    cfg = config.from_dict({"imu": {"rate_hz": 100}, "controller": {"rate_hz": 50.0}})
    assert config.imu_divisor(cfg) == 2
    p = _problem({"controller": {"rate_hz": 30}})
    assert p.key == "controller.rate_hz"
    assert "imu.rate_hz 200" in p.message  # both keys named: either can be changed
    assert "25, 40, 50" in p.message
    p = _problem({"imu": {"mode": "ascii", "rate_hz": 25}, "supervisor": {"imu_max_age": 1}})
    assert p.key == "controller.rate_hz"  # an IMU slower than the control loop
    assert p.message.startswith("40 is not imu.rate_hz 25 divided by a whole number")


def test_lowering_the_car_speed_limit_needs_one_edit() -> None:
    cfg = config.from_dict({"car": {"max_speed": 1.0, "max_curvature": 0.5}})
    assert cfg.car.max_speed == 1.0  # target_speed 2 and collect.speed_max 3 stay legal


def test_cross_field_rules_wait_for_clean_fields() -> None:
    # A wrong type must not be hidden behind (or produce) a confusing cross-field message.
    with pytest.raises(ConfigError) as info:
        config.from_dict({"car": {"servo_min": "x"}, "joystick": {"estop_button": 4}})
    assert info.value.keys == ("car.servo_min",)


# --- overrides ----------------------------------------------------------------------------


def test_overrides_set_keys_by_dotted_path(tmp_path: Path) -> None:
    cfg = config.load(
        config.shipped("bench"),
        overrides={
            "imu.port": "/dev/pts/5",
            "vesc.baud": "230400",
            "supervisor.require_deadman": "true",
            "lidar.port": 4000,
            "collect.seed": "7",
        },
    )
    assert cfg.imu.port == "/dev/pts/5"
    assert cfg.vesc.baud == 230400
    assert cfg.supervisor.require_deadman is True
    assert cfg.lidar.port == 4000
    assert cfg.collect.seed == 7
    assert cfg.vesc.port == "/tmp/automata-bench/vesc"  # the rest is the file's


def test_override_text_is_verbatim_for_string_keys() -> None:
    # "0012" would be a number as YAML; a port name stays what was typed.
    cfg = config.from_dict({}, overrides={"imu.port": "0012", "imu.mode": "ascii"})
    assert cfg.imu.port == "0012"
    assert cfg.imu.mode == "ascii"


def test_override_null_clears_an_optional_key(tmp_path: Path) -> None:
    cfg = config.load(config.shipped("bench"), overrides={"route.file": "null"})
    assert cfg.route.file is None


def test_override_list_value() -> None:
    cfg = config.from_dict({}, overrides={"localization.allow_sources": "[127.0.0.1, 10.0.0.2]"})
    assert cfg.localization.allow_sources == ("127.0.0.1", "10.0.0.2")


def test_override_relative_path_resolves_against_the_cwd(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = config.load(config.shipped("bench"), overrides={"record.directory": "rec"})
    assert cfg.record.directory == tmp_path / "rec"


def test_override_errors_name_the_key() -> None:
    with pytest.raises(ConfigError) as info:
        config.load(
            config.shipped("bench"),
            overrides={"imu.prot": "/dev/pts/5", "vesc.baud": "fast"},
        )
    problems = {p.key: p.message for p in info.value.problems}
    assert "did you mean 'port'?" in problems["imu.prot"]
    assert "set by an override" in problems["imu.prot"]
    assert "expected a whole number" in problems["vesc.baud"]


def test_override_must_name_a_key_not_a_section() -> None:
    p = _problem({}, overrides={"imu": "x"})
    assert p.key == "imu"
    assert "one key inside the section" in p.message


def test_override_of_an_unknown_section() -> None:
    p = _problem({}, overrides={"supervisr.require_deadman": "false"})
    assert p.key == "supervisr"
    assert "did you mean 'supervisor'?" in p.message


def test_override_key_must_be_dotted_path() -> None:
    p = _problem({}, overrides={"imu..port": "x"})
    assert p.key == "imu..port"


def test_overrides_do_not_change_the_raw_data() -> None:
    raw = {"imu": {"port": "/dev/a"}}
    config.from_dict(raw, overrides={"imu.port": "/dev/b"})
    assert raw == {"imu": {"port": "/dev/a"}}


def test_parse_override() -> None:
    assert config.parse_override("imu.port=/dev/pts/5") == ("imu.port", "/dev/pts/5")
    assert config.parse_override("a.b=x=y") == ("a.b", "x=y")
    assert config.parse_override("a.b=") == ("a.b", "")
    for bad in ["imu.port", "=x", "imu port=x", "imu.=x"]:
        with pytest.raises(argparse.ArgumentTypeError):
            config.parse_override(bad)


def test_override_argument_is_repeatable_and_later_wins() -> None:
    parser = argparse.ArgumentParser()
    config.add_override_argument(parser)
    args = parser.parse_args(["--set", "imu.port=/a", "--set", "imu.port=/b", "--set", "x.y=1"])
    assert config.overrides_from(args.overrides) == {"imu.port": "/b", "x.y": "1"}
    assert parser.parse_args([]).overrides == []
    with pytest.raises(SystemExit):
        parser.parse_args(["--set", "nonsense"])


# --- udp inputs: bind, allow-list, pose age (issue 11, holes 8 and 9) ------------------------


def _input_warnings(cfg: Config) -> tuple[config.Problem, ...]:
    """The warnings about inputs, without the one about the gamepad deadman's liveness."""
    return tuple(w for w in config.warnings(cfg) if w not in config.operator_link_warnings(cfg))


def test_udp_inputs_bind_loopback_by_default_and_age_poses_by_stamp() -> None:
    cfg = Config()
    assert cfg.lidar.bind_host == "127.0.0.1"
    assert cfg.lidar.allow_sources == ()
    assert cfg.localization.age_from == "auto"
    assert cfg.localization.ages_by_stamp
    # Only the gamepad deadman's warning (a js gamepad cannot prove it is alive).
    assert config.warnings(cfg) == config.operator_link_warnings(cfg)
    real = config.load(config.shipped("ut_automata"))
    assert config.warnings(real) == config.operator_link_warnings(real)
    assert config.warnings(config.load(config.shipped("bench"))) == ()


def test_lidar_host_may_stay_the_sensor_default_or_the_bind_with_udp() -> None:
    for lidar in ({"transport": "udp"}, {"transport": "udp", "host": "127.0.0.1"}):
        assert config.from_dict({"lidar": lidar}).lidar.transport == "udp"


def test_age_from_is_a_choice_naming_the_key() -> None:
    p = _problem({"localization": {"age_from": True}})
    assert p.key == "localization.age_from"
    assert "'auto', 'stamp', 'arrival'" in p.message


def test_udp_inputs_are_listed_for_the_warnings() -> None:
    tcp = config.from_dict({})
    assert [i.bind_key for i in config.udp_inputs(tcp)] == [
        "localization.bind_host",
        "heartbeat.bind_host",
    ]
    udp = config.from_dict({"lidar": {"transport": "udp", "bind_host": "0.0.0.0"}})
    assert config.udp_inputs(udp)[1] == config.UdpInput(
        "lidar.bind_host", "0.0.0.0", "lidar.allow_sources", ()
    )


@pytest.mark.parametrize(
    ("raw", "key", "words"),
    [
        ({"localization": {"bind_host": "0.0.0.0"}}, "localization.bind_host", "any host"),
        (
            {"localization": {"bind_host": "192.168.0.15", "allow_sources": ["192.168.0.20"]}},
            "localization.bind_host",
            "only localization.allow_sources (192.168.0.20)",
        ),
        (
            {"lidar": {"transport": "udp", "bind_host": "0.0.0.0"}},
            "lidar.bind_host",
            "lidar.allow_sources is empty",
        ),
        ({"localization": {"age_from": "arrival"}}, "localization.age_from", "still looks fresh"),
    ],
)
def test_warnings_name_the_key(raw: object, key: str, words: str) -> None:
    (warning,) = _input_warnings(config.from_dict(raw))
    assert warning.key == key
    assert words in warning.message


def test_a_keepalive_faster_than_the_control_loop_warns() -> None:
    assert not [w for w in config.warnings(config.from_dict({})) if w.key.startswith("vesc.")]
    fast = config.from_dict({"vesc": {"command_rate_hz": 50}, "controller": {"rate_hz": 40}})
    (warning,) = [w for w in config.warnings(fast) if w.key == "vesc.command_rate_hz"]
    assert "controller.rate_hz 40" in warning.message


def test_stamp_age_off_loopback_warns_about_the_senders_clock() -> None:
    cfg = config.from_dict({"localization": {"bind_host": "0.0.0.0", "age_from": "stamp"}})
    keys = [w.key for w in _input_warnings(cfg)]
    assert keys == ["localization.bind_host", "localization.age_from"]
    assert cfg.localization.ages_by_stamp


def test_a_lidar_bound_off_loopback_over_tcp_is_not_an_input() -> None:
    # bind_host only matters for transport udp: over tcp nothing listens.
    assert _input_warnings(config.from_dict({"lidar": {"bind_host": "0.0.0.0"}})) == ()


def test_off_loopback_warnings_take_any_input() -> None:
    # A new datagram input adds itself to udp_inputs(); the rule is the same for all.
    out = config.off_loopback_warnings(
        [
            config.UdpInput("operator.heartbeat_bind", "0.0.0.0", "operator.heartbeat_from"),
            config.UdpInput("x.bind_host", "::1", "x.allow_sources"),
        ]
    )
    assert [w.key for w in out] == ["operator.heartbeat_bind"]
    assert "operator.heartbeat_from is empty" in out[0].message


def test_an_off_board_heartbeat_with_its_senders_named_is_allowed() -> None:
    cfg = config.from_dict(
        {"heartbeat": {"bind_host": "0.0.0.0", "allow_sources": ["192.168.1.30"]}}
    )
    assert cfg.heartbeat.allow_sources == ("192.168.1.30",)
    for host in ("127.0.0.1", "127.0.0.2", "::1", "localhost"):
        assert config.from_dict({"heartbeat": {"bind_host": host}}).heartbeat.bind_host == host


def test_operator_link_keys_and_their_bounds() -> None:
    cfg = config.from_dict({})
    assert cfg.supervisor.joystick_max_age == 0.25
    assert cfg.supervisor.deadman_link == "joystick"
    assert cfg.heartbeat.port == 5006
    assert _problem({"supervisor": {"joystick_max_age": 0}}).key == "supervisor.joystick_max_age"
    assert _problem({"supervisor": {"deadman_link": "phone"}}).key == "supervisor.deadman_link"


def test_operator_link_warnings_name_the_deciding_key() -> None:
    real = config.load(config.shipped("ut_automata"))
    assert [p.key for p in config.operator_link_warnings(real)] == ["supervisor.deadman_link"]
    bench = config.load(config.shipped("bench"))  # no deadman required: nothing to prove
    assert config.operator_link_warnings(bench) == ()
    hb = config.from_dict({"supervisor": {"deadman_link": "heartbeat"}})
    assert config.operator_link_warnings(hb) == ()


def test_an_off_board_heartbeat_is_also_an_input_bound_off_loopback() -> None:
    cfg = config.from_dict(
        {
            "heartbeat": {"bind_host": "0.0.0.0", "allow_sources": ["192.168.1.30"]},
            "supervisor": {"deadman_link": "heartbeat"},
        }
    )
    (warning,) = config.warnings(cfg)
    assert warning.key == "heartbeat.bind_host"
    assert _problem({"heartbeat": {"allow_sources": ["laptop.local"]}}).key == (
        "heartbeat.allow_sources[0]"
    )


# --- the LiDAR's topologies (issue 16) ------------------------------------------------------


def test_one_key_per_lidar_topology() -> None:
    assert Config().lidar.topology == "runtime"  # the default: the runtime reads, shares nothing
    assert Config().lidar.republish_target is None
    shares = config.from_dict({"lidar": {"republish": "127.0.0.1:10941"}}).lidar
    assert (shares.topology, shares.republish_target) == ("runtime-shares", ("127.0.0.1", 10941))
    v6 = config.from_dict({"lidar": {"republish": "[::1]:10941"}}).lidar
    assert v6.republish_target == ("::1", 10941)
    assert config.from_dict({"lidar": {"transport": "udp"}}).lidar.topology == "ros"


@pytest.mark.parametrize(
    ("lidar", "words"),
    [
        ({"republish": "127.0.0.1"}, "not 'ip:port'"),
        ({"republish": "127.0.0.1:0"}, "port in 1..65535"),
        ({"republish": "127.0.0.1:70000"}, "port in 1..65535"),
        ({"republish": "localhost:10941"}, "not an IP address"),
        ({"republish": "127.0.0.1:10941", "transport": "udp"}, "ROS owns the sensor"),
    ],
)
def test_a_republish_target_that_cannot_be_used_names_the_key(
    lidar: dict[str, object], words: str
) -> None:
    p = _problem({"lidar": lidar})
    assert p.key == "lidar.republish"
    assert words in p.message


def test_republishing_off_loopback_warns() -> None:
    assert _input_warnings(config.from_dict({"lidar": {"republish": "127.0.0.1:9"}})) == ()
    (warning,) = _input_warnings(config.from_dict({"lidar": {"republish": "192.168.1.5:9"}}))
    assert warning.key == "lidar.republish"
    assert "not loopback" in warning.message
