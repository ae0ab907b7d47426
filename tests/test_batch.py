"""Many units at once: fieldcal calibrate LOG... / --manifest, --jobs, --dask."""

import csv
import json
from pathlib import Path

import pytest

from fieldcal import batch
from fieldcal.cli import run


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("units")
    paths = []
    for seed in (1, 2, 3):
        path = folder / f"unit{seed}.csv"
        assert run(["simulate", "-o", str(path), "--truth", str(folder / f"t{seed}.json"),
                    "--hold", "3", "--no-gyro", "--seed", str(seed)]) == 0
        paths.append(path)
    return paths


def _table(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8") as stream:
        return list(csv.DictReader(stream))


def _snapshot(*paths: Path) -> dict[Path, bytes]:
    return {path: path.read_bytes() for path in paths}


def test_one_corrupt_log_among_many_fails_alone(logs, tmp_path, capsys):
    corrupt = tmp_path / "corrupt.csv"
    corrupt.write_text("t,ax,ay,az\n0,1,2,3\n0.01,1,2\n", encoding="utf-8")
    before = _snapshot(*logs, corrupt)
    out = tmp_path / "cal"  # created by the batch
    status = run(["calibrate", *map(str, logs), str(corrupt), "-o", str(out), "--jobs", "2"])
    printed = capsys.readouterr().out
    assert status == 4  # some units failed; not 1 (a bug), 2 or 3 (a single run's)
    rows = _table(out / "summary.csv")
    assert [r["unit"] for r in rows] == ["unit1", "unit2", "unit3", "corrupt"]
    assert [r["status"] for r in rows] == ["ok", "ok", "ok", "unusable"]
    assert "line 3" in rows[3]["message"] and "3 of 4 units calibrated, 1 failed" in printed
    for row in rows[:3]:
        doc = json.loads(Path(row["output"]).read_text(encoding="utf-8"))
        assert doc["sensors"]["accel"]["quality"]["cross_validated"]["rms"] == pytest.approx(
            float(row["accel_cv_rms"]), rel=1e-5)
        assert row["verdict"] == "good"
        # Scale factors, 1 = ideal, as the single run prints them (the log is in m/s²).
        assert all(abs(float(v) - 1) < 0.05 for v in row["accel_scale"].split())
    assert not (out / "corrupt.cal.json").exists() and rows[3]["output"] == ""
    assert _snapshot(*logs, corrupt) == before


def test_a_manifest_names_the_units(logs, tmp_path):
    manifest = tmp_path / "line.csv"
    manifest.write_text("unit,log\nSN-001,{}\nSN-002,{}\n\n".format(*logs[:2]),
                        encoding="utf-8")
    assert run(["calibrate", "--manifest", str(manifest), "-o", str(tmp_path), "-q"]) == 0
    assert [r["unit"] for r in _table(tmp_path / "summary.csv")] == ["SN-001", "SN-002"]
    assert (tmp_path / "SN-001.cal.json").is_file() and (tmp_path / "SN-002.cal.json").is_file()


@pytest.mark.parametrize("text, match", [
    ("log,unit\na,b\n", "header 'unit,log'"),
    ("unit,log\nA,x.csv\nA,y.csv\n", "names the unit 'A' a second time"),
    ("unit,log\n../up,x.csv\n", "usable as a file name"),
    ("unit,log\n", "lists no units"),
    ("unit,log\nA,x\x00.csv\n", "NUL character"),
])
def test_bad_manifests_are_refused_in_one_line(tmp_path, capsys, text, match):
    manifest = tmp_path / "m.csv"
    manifest.write_text(text, encoding="utf-8")
    assert run(["calibrate", "--manifest", str(manifest), "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0]


def test_a_manifest_that_is_not_text_is_one_line(tmp_path, capsys):
    manifest = tmp_path / "m.csv"
    manifest.write_bytes(b"unit,log\n\xff\xfe,x.csv\n")
    assert run(["calibrate", "--manifest", str(manifest), "-o", str(tmp_path)]) == 2
    assert "is not a UTF-8 CSV manifest" in capsys.readouterr().err


def test_two_logs_of_one_name_and_an_existing_summary_are_refused(logs, tmp_path, capsys):
    other = tmp_path / "b"
    other.mkdir()
    twin = other / logs[0].name
    twin.write_bytes(logs[0].read_bytes())
    assert run(["calibrate", str(logs[0]), str(twin), "-o", str(tmp_path)]) == 2
    assert "would both write unit1.cal.json" in capsys.readouterr().err
    notes = tmp_path / "summary.csv"
    notes.write_text("my own notes\n", encoding="utf-8")
    # An existing file, a summary or not, is replaced only with --overwrite (issue 16).
    assert run(["calibrate", *map(str, logs[:2]), "-o", str(tmp_path)]) == 2
    assert "summary.csv already exists: choose another output path or pass --overwrite." in (
        capsys.readouterr().err)
    assert notes.read_text(encoding="utf-8") == "my own notes\n"
    afile = tmp_path / "afile"
    afile.write_text("x\n", encoding="utf-8")
    assert run(["calibrate", *map(str, logs[:2]), "-o", str(afile)]) == 2
    assert "is a file (choose a folder)" in capsys.readouterr().err


def test_a_refused_unit_reads_as_refused(tmp_path):
    faces = tmp_path / "faces.csv"
    assert run(["simulate", "-o", str(faces), "--truth", str(tmp_path / "f.json"), "--poses",
                "faces", "--hold", "3", "--no-gyro"]) == 0
    # Faces only with the full model asked for (the default would fit bias and scale).
    summary = batch.calibrate_unit(batch.Unit("faces", faces, tmp_path / "faces.cal.json"),
                                   {"kind": "full"}, names={"force": "--force"})
    assert summary.status == "refused" and summary.failed
    assert "coverage is insufficient" in summary.message
    assert not (tmp_path / "faces.cal.json").exists()


def test_the_same_function_runs_on_a_local_dask_cluster(logs, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        units = batch.units_from_logs(logs[:2], tmp_path)
        summaries = batch.calibrate_dask(units, {}, address=cluster.scheduler_address)
    assert [s.status for s in summaries] == ["ok", "ok"]
    local = batch.calibrate_local(batch.units_from_logs(logs[:2], tmp_path), {}, jobs=1,
                            overwrite=True)
    assert [s.accel_bias for s in summaries] == [s.accel_bias for s in local]


def test_an_unreachable_dask_scheduler_is_one_line(logs, tmp_path, capsys):
    pytest.importorskip("distributed")
    status = run(["calibrate", str(logs[0]), "--dask", "tcp://127.0.0.1:9", "-o",
                  str(tmp_path)])
    assert status == 2 and "Could not reach the Dask scheduler" in capsys.readouterr().err


def test_a_units_triad_left_out_is_a_warning_that_quiet_keeps(tmp_path, capsys):
    """As for one log: the gyro of imucal's six faces cannot be calibrated, and a batch with -q
    (nothing on stdout) still says so on stderr, one line per unit."""
    six = Path(__file__).resolve().parent / "data" / "imucal_ferraris" / "annotated_session.csv"
    logs = [tmp_path / "a.csv", tmp_path / "b.csv"]
    for log in logs:
        log.write_bytes(six.read_bytes())
    capsys.readouterr()
    assert run(["calibrate", *map(str, logs), "--rate", "204.8", "-o", str(tmp_path / "cal"),
                "--jobs", "1", "-q"]) == 0
    out, err = capsys.readouterr()
    rows = _table(tmp_path / "cal" / "summary.csv")
    assert out == "" and [r["sensors"] for r in rows] == ["accel", "accel"]
    assert err.splitlines() == [f"warning: {r['unit']}: {r['message']}" for r in rows]
    assert rows[0]["message"].startswith("the gyro was not calibrated: ")
