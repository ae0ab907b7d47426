"""Every numeric option of every command is range-checked (issue 17, item 14)."""

import dataclasses
import re
from pathlib import Path

import click
import pytest

from fieldcal.cli import cli, run
from fieldcal.cli_options import CORE_CHECKED, Floats, Range


def numeric_options() -> list[tuple[str, click.Option]]:
    """(command, option) for every option of every command that takes numbers."""
    found = []
    for name, command in cli.commands.items():
        for param in command.params:
            if isinstance(param, click.Option) and not param.is_flag and isinstance(
                    param.type, click.types.FloatParamType | click.types.IntParamType | Floats):
                found.append((name, param))
    return found


def test_every_numeric_option_has_both_bounds_or_a_core_check():
    unchecked = []
    for command, param in numeric_options():
        kind = param.type
        if param.name in CORE_CHECKED or isinstance(kind, Floats):
            continue  # run below / finite by construction (tested next)
        bounded = (isinstance(kind, click.IntRange | Range)
                   and kind.min is not None and kind.max is not None)
        if not bounded:
            unchecked.append(f"{command} {param.opts[0]}")
    assert not unchecked, f"numeric options without a range: {unchecked}"
    # Every name the core checks is an option (no stale entries), and nothing else is exempt.
    names = {param.name for _, param in numeric_options()}
    assert names >= CORE_CHECKED


# The options the core checks are tried in test_the_core_checked_options_refuse_them.
@pytest.mark.parametrize(("command", "param"),
                         [(c, p) for c, p in numeric_options() if p.name not in CORE_CHECKED],
                         ids=lambda p: p if isinstance(p, str) else p.opts[0])
def test_every_ranged_option_refuses_nan_inf_and_huge(command, param):
    kind = param.type
    values = ["nan", "inf", "-inf", "1e308", "-1e308"]
    if isinstance(kind, Floats):
        values = [",".join([v, *["0"] * (kind.count - 1)]) for v in values]
    elif isinstance(kind, click.IntRange):
        values = ["-1" if kind.min == 0 else str(kind.min - 1), str(kind.max + 1), "1e3"]
    for value in values:
        if isinstance(kind, Range) and (kind.min <= float(value) <= kind.max):
            # Declared infinite ends: --range inf is no saturation; --rate's low end is the
            # readers' (test_a_rate_beyond_any_imu_is_refused_in_one_line).
            assert param.name in INFINITE_ENDS, f"{command} {param.opts[0]} takes {value}"
            continue
        with pytest.raises(click.BadParameter):
            kind.convert(value, param, None)


#: Options whose Range has an infinite end, on purpose.
INFINITE_ENDS = {"rate_hz", "accel_range"}


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("options")
    path = folder / "log.csv"
    assert run(["simulate", "-o", str(path), "--truth", str(folder / "t.json"), "--hold", "3",
                "--mag", "--rate", "50"]) == 0
    return path


def refused(capsys, argv, match: str) -> str:
    capsys.readouterr()
    status = run([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert status == 2 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert "internal error" not in err and re.search(match, lines[0]), lines[0]
    return lines[0]


CORE_FLAGS = {"window_s": "--window", "min_pose_s": "--min-pose", "accel_noise": "--accel-noise",
              "gravity": "--gravity", "latitude": "--latitude", "altitude": "--altitude",
              "longitude": "--longitude", "field": "--field", "rate_table": "--rate-table"}


@pytest.mark.parametrize("name", sorted(CORE_CHECKED))
@pytest.mark.parametrize("value", ["nan", "inf", "1e308", "-1e308"])
def test_the_core_checked_options_refuse_them(log, tmp_path, capsys, name, value):
    flag = CORE_FLAGS[name]
    place = ["--latitude", "45"] if name in ("altitude", "longitude") else []
    refused(capsys, ["calibrate", log, "-o", tmp_path / "o.json", *place, f"{flag}={value}"],
            re.escape(flag) + "|[Gg]ravity|[Ll]atitude|[Ll]ongitude|[Aa]ltitude|field")
    assert not (tmp_path / "o.json").exists()


@pytest.mark.parametrize("command", ["calibrate", "inspect", "apply"])
def test_a_rate_beyond_any_imu_is_refused_in_one_line(log, tmp_path, capsys, command):
    untimed = tmp_path / "untimed.csv"
    untimed.write_text("".join(line.split(",", 1)[1] + "\n"
                               for line in log.read_text().splitlines()[:2000]))
    argv = {"calibrate": ["calibrate", untimed, "-o", tmp_path / "o.json"],
            "inspect": ["inspect", untimed],
            "apply": ["apply", tmp_path / "c.json", untimed, "-o", tmp_path / "o.csv"]}[command]
    line = refused(capsys, [*argv, "--rate", "1e308"], r"--rate")
    assert "1e+308 is not in the range x<=1e+06" in line
    if command != "apply":  # apply reads the calibration first
        for low in ("-1e308", "-inf", "0"):
            refused(capsys, [*argv, "--rate", low], r"sample rate must be positive.*--rate")
    refused(capsys, [*argv, "--rate", "nan"], r"'--rate': expected a number, got 'nan'")


@pytest.mark.parametrize("args", [["--hold", "inf"], ["--rate", "inf"], ["--rate", "1e308"],
                                  ["--noise", "1e308"], ["--noise", "inf"], ["--quantum", "inf"],
                                  ["--tilt", "nan"], ["--seed", "-1"], ["--cap", "nan"],
                                  ["--mag-field", "nan"], ["--gyro-noise", "inf"]])
def test_simulate_refuses_values_that_would_write_nan_or_overflow(tmp_path, capsys, args):
    out = tmp_path / "s.csv"
    refused(capsys, ["simulate", "-o", out, "--truth", tmp_path / "t.json", *args],
            re.escape(args[0]))
    assert not out.exists() and not (tmp_path / "t.json").exists()


@pytest.mark.parametrize("value", ["1e308", "1e-308", "1e5", "1e-4"])
def test_a_field_outside_1_nt_to_10_mt_is_refused(log, tmp_path, capsys, value):
    line = refused(capsys, ["calibrate", log, "-o", tmp_path / "o.json", "--field", value],
                   r"from 0\.001 \(1 nT\) to 10000 \(10 mT\)")
    assert "warning" not in line


@pytest.mark.parametrize("value", ["1e308", "-1e308", "1e-308", "2e4"])
def test_a_rate_table_beyond_any_table_is_refused(log, tmp_path, capsys, value):
    refused(capsys, ["calibrate", log, "-o", tmp_path / "o.json", "--rate-table", value],
            r"--rate-table must be the table's non-zero rate in °/s, 0\.001 to 10000")


def test_an_accel_noise_far_above_the_holds_scatter_is_refused(log, tmp_path, capsys):
    # 1e6 m/s² per sample floored every pose's noise: bias 1σ of 7e4 m/s², "verdict good".
    line = refused(capsys, ["calibrate", log, "-o", tmp_path / "o.json", "--accel-noise", "1e6"],
                   r"--accel-noise 1e\+06 is .*x the scatter the holds show")
    assert "raw units per sample" in line
    # The noise the holds show (0.01 m/s²) is accepted.
    assert run(["calibrate", str(log), "-o", str(tmp_path / "o.json"), "--accel-noise", "0.01",
                "-q"]) == 0


def test_the_verdict_is_bad_when_a_parameter_is_not_determined(log, tmp_path):
    from fieldcal.calibration import Calibration
    from fieldcal.calibration.verdicts import verdict

    cal = tmp_path / "c.json"
    assert run(["calibrate", str(log), "-o", str(cal), "-q"]) == 0
    accel = Calibration.load(cal).accel
    assert verdict(accel).level == "good"
    # A bias 1σ of 2 m/s² (a fifth of gravity): no calibration, whatever else looks good.
    vague = accel.covariance.copy()
    vague[0, 0] = 4.0
    judged = verdict(dataclasses.replace(accel, covariance=vague))
    assert judged.level == "bad" and "The 1σ of bx is over a tenth" in judged.words
