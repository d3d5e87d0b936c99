"""A misspelled key or value in a mission or a configuration is answered with the likely word (mission.suggest),
in the same one-line message that names the file and field."""

from __future__ import annotations

import pytest

from mission.formats import loads_mission
from mission.model import MissionError
from mission.suggest import did_you_mean
from supervisor.config import ConfigError, validate


def test_the_closest_choice_is_offered_and_only_a_close_one() -> None:
    assert did_you_mean("verison", ["version", "items", "name"]) == " (did you mean 'version'?)"
    assert did_you_mean("WAYPOINT", ["waypoint", "land"]) == " (did you mean 'waypoint'?)"
    assert did_you_mean("colour", ["version", "items", "name"]) == ""
    assert did_you_mean(3, ["version"]) == ""  # a number is not a misspelled word


MISSION_CASES = [
    ("misspelled version key", "verison: 1\nitems: [{type: rtl}]\n",
     "b.yaml:1:1: missing required field 'version' ('verison' is no field: did you mean 'version'?)"),
    ("misspelled item type", "version: 1\nitems:\n  - {type: waypiont, north_m: 1, east_m: 0}\n",
     "got text 'waypiont' (did you mean 'waypoint'?)"),
    ("misspelled item key", "version: 1\nitems:\n  - {type: waypoint, nroth_m: 1, east_m: 0}\n",
     "items[0].nroth_m: unknown field (did you mean 'north_m'?)"),
    ("misspelled settings key", "version: 1\nsettings: {sped_mps: 2}\nitems: [{type: rtl}]\n",
     "settings.sped_mps: unknown field (did you mean 'speed_mps'?)"),
]


@pytest.mark.parametrize(("name", "text", "message"), MISSION_CASES, ids=[c[0] for c in MISSION_CASES])
def test_a_mission_typo_gets_a_suggestion(name: str, text: str, message: str) -> None:
    with pytest.raises(MissionError) as info:
        loads_mission(text.encode(), "b.yaml")
    assert message in str(info.value) and "\n" not in str(info.value)


def test_an_unrelated_missing_field_gets_no_guess() -> None:
    with pytest.raises(MissionError) as info:
        loads_mission(b"items: [{type: rtl}]\n", "b.yaml")
    assert str(info.value).endswith("missing required field 'version'")


CONFIG_CASES = [
    ({"flihgt": {}}, "c.yaml: flihgt: unknown section (did you mean 'flight'?) (expected one of control, flight, "),
    ({"flight": {"abort_mod": "brake"}}, "c.yaml: flight.abort_mod: unknown key (did you mean 'abort_mode'?) "
                                         "(expected one of abort_mode, acceptance_radius_m, "),
    ({"flight": {"end_action": "loiterr"}}, "c.yaml: flight.end_action: expected 'hold', 'brake', 'loiter', 'land' "
                                            "or 'rtl', got 'loiterr' (did you mean 'loiter'?)"),
    ({"policy": {"gain_mismatch": "refuze"}}, "got 'refuze' (did you mean 'refuse'?)"),
]


@pytest.mark.parametrize(("data", "message"), CONFIG_CASES, ids=[next(iter(c[0])) + str(i)
                                                                 for i, c in enumerate(CONFIG_CASES)])
def test_a_config_typo_gets_a_suggestion_in_plain_words(data: dict, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        validate(data, "c.yaml")
    assert message in str(info.value)
    assert "[" not in str(info.value), "choices listed in words, not as a Python list"


def test_the_top_level_lists_sections_in_words() -> None:
    with pytest.raises(ConfigError, match=r"expected a mapping of sections \(control, flight, link, log, policy\)"):
        validate([1], "c.yaml")
