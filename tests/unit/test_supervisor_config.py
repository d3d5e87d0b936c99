"""Configuration: defaults, and errors that name the file, the field and what was expected."""

from __future__ import annotations

import pytest

from supervisor.config import SCHEMA, ConfigError, load, validate


def test_empty_file_gives_every_default(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("")
    cfg = load(path)
    for section, keys in SCHEMA.items():
        for key, spec in keys.items():
            assert cfg.sections[section][key] == spec.default


def test_values_override_defaults_and_ints_become_floats(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("link:\n  url: tcp:127.0.0.1:5760\n  telemetry_rate_hz: 50\nflight:\n  end_action: land\n")
    cfg = load(path)
    assert cfg.link["url"] == "tcp:127.0.0.1:5760"
    assert cfg.link["telemetry_rate_hz"] == 50.0 and isinstance(cfg.link["telemetry_rate_hz"], float)
    assert cfg.flight["end_action"] == "land"
    assert cfg.flight["abort_mode"] == "brake"


@pytest.mark.parametrize("text, fragment", [
    ("linky: {}\n", "linky: unknown section"),
    ("link:\n  speed: 3\n", "link.speed: unknown key"),
    ("link:\n  sysid: 300\n", "link.sysid: expected an integer 1..255, got 300"),
    ("link:\n  sysid: true\n", "link.sysid: expected an integer 1..255, got True"),
    ("flight:\n  end_action: hover\n",
     "flight.end_action: expected 'hold', 'brake', 'loiter', 'land' or 'rtl', got 'hover'"),
    ("flight:\n  telemetry_timeout_s: -1\n", "flight.telemetry_timeout_s: expected a number > 0, got -1"),
    ("flight:\n  telemetry_timeout_s: .nan\n", "flight.telemetry_timeout_s: expected a number > 0"),
    ("policy:\n  scaling_factor: 2\n", "policy.scaling_factor: expected a number in (0, 1]"),
    ("flight: 3\n", "flight: expected a mapping of keys"),
    ("- 1\n- 2\n", "top level: expected a mapping"),
])  # fmt: skip
def test_errors_name_file_field_and_expectation(tmp_path, text, fragment):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load(path)
    assert str(err.value).startswith(str(path))
    assert fragment in str(err.value)


def test_yaml_syntax_error_names_the_line(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("link:\n  url: [unclosed\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: line \d+: not valid YAML"):
        load(path)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="no such configuration file"):
        load(tmp_path / "nope.yaml")


def test_example_config_is_valid():
    from pathlib import Path

    example = Path(__file__).resolve().parents[2] / "deploy" / "config.example.yaml"
    cfg = load(example)
    assert cfg.link["url"].startswith("/dev/") or ":" in cfg.link["url"]


def test_validate_accepts_none_sections():
    cfg = validate({"link": None}, "x")
    assert cfg.link["sysid"] == 1


def test_telemetry_deadline_must_span_a_few_samples_at_the_requested_rate():
    with pytest.raises(ConfigError, match=r"flight.telemetry_timeout_s 0.5 s spans only 1 samples at "
                                          r"link.telemetry_rate_hz 2: expected at least 3"):
        validate({"link": {"telemetry_rate_hz": 2.0}})
    assert validate({"link": {"telemetry_rate_hz": 2.0}, "flight": {"telemetry_timeout_s": 1.5}})


def test_keep_flights_is_a_non_negative_integer():
    assert validate({}).log["keep_flights"] == 100
    assert validate({"log": {"keep_flights": 0}}).log["keep_flights"] == 0
    with pytest.raises(ConfigError, match="log.keep_flights: expected an integer >= 0"):
        validate({"log": {"keep_flights": -1}})


def test_typed_sections_carry_every_key_with_its_type():
    """``cfg.settings`` (frozen dataclasses, what the flight core reads) holds exactly SCHEMA's keys, each value
    of its annotated type, and the value the YAML gave."""
    import dataclasses
    import typing

    from supervisor.config import SECTION_TYPES

    cfg = validate({"flight": {"leg_timeout_s": 30, "end_action": "land"}, "link": {"sysid": 7}})
    settings = cfg.settings
    assert settings.flight.leg_timeout_s == 30.0 and settings.flight.end_action == "land"
    assert settings.link.sysid == 7 and settings.policy.path is None
    for name, keys in SCHEMA.items():
        section = getattr(settings, name)
        assert type(section) is SECTION_TYPES[name]
        assert [f.name for f in dataclasses.fields(section)] == list(keys)
        hints = typing.get_type_hints(type(section))
        for key in keys:
            value = getattr(section, key)
            assert value == cfg.sections[name][key]
            allowed = typing.get_args(hints[key]) or (hints[key],)
            assert isinstance(value, allowed), f"{name}.{key}: {value!r} is not {hints[key]}"
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.flight.leg_timeout_s = 1.0  # type: ignore[misc]


def test_a_typed_section_unlike_the_schema_is_refused_at_import(monkeypatch):
    import supervisor.config as config

    extra = {**config.SCHEMA["control"], "extra_s": config.SCHEMA["log"]["level"]}
    monkeypatch.setitem(config.SCHEMA, "control", extra)
    with pytest.raises(RuntimeError, match=r"ControlSettings fields \['socket'\] differ from SCHEMA\['control'\]"):
        config._check_section_types()
