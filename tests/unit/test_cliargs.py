"""The shared CLI argument types (mission.cliargs): one wording of a bad number for every command."""

from __future__ import annotations

import argparse

import pytest

from mission import cliargs


@pytest.mark.parametrize(("parse", "text", "error"), [
    (cliargs.positive, "x", "expected a number, got 'x'"),
    (cliargs.positive, "0", "expected a number > 0, got '0'"),
    (cliargs.positive, "nan", "expected a number > 0, got 'nan'"),
    (cliargs.non_negative, "-1", "expected a number >= 0, got '-1'"),
    (cliargs.number(ge=1, le=5), "6", "expected a number >= 1 and <= 5, got '6'"),
    (cliargs.whole_number(ge=0, why="a seed"), "-1", "expected a whole number >= 0, got '-1' (a seed)"),
    (cliargs.whole_number(ge=0), "1.5", "expected a whole number >= 0, got '1.5'"),
    (cliargs.mavlink_id, "256", "expected an id 1..255, got '256' (MAVLink ids are one byte)"),
    (cliargs.lat_lon_alt, "1,2", "expected LAT_DEG,LON_DEG,ALT_AMSL_M, got '1,2'"),
    (cliargs.lat_lon_alt, "91,0,0", "latitude within +-90"),
])
def test_bad_values_are_worded_one_way(parse, text, error):
    with pytest.raises(argparse.ArgumentTypeError, match=None) as info:
        parse(text)
    assert error in str(info.value)


def test_good_values_parse():
    assert cliargs.positive("2.5") == 2.5 and cliargs.non_negative("0") == 0.0
    assert cliargs.whole_number(ge=0)("7") == 7 and cliargs.mavlink_id("255") == 255
    assert cliargs.lat_lon_alt("-35.36,149.16,584") == (-35.36, 149.16, 584.0)
    assert cliargs.join_negative_coordinates(["--home", "-35,149,5", "--x", "-1"], "--home") == [
        "--home=-35,149,5", "--x", "-1"]


def test_one_wind_spelling_for_every_command():
    """sim-bridge --wind and supervisor evaluate --wind read F@DEG through the same parser."""
    assert cliargs.parse_force_from_heading("5@450") == (5.0, 90.0)
    for bad in ("5", "-1@90", "nan@0", "5@x"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected F@DEG"):
            cliargs.wind(bad)
    import sim_bridge.cli
    import supervisor.learning.cli.evaluate as evaluate_cli

    assert not hasattr(sim_bridge.cli, "_wind")
    assert evaluate_cli.parse_wind("2@-90") == (2.0, 270.0)
