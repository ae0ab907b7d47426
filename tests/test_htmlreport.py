"""The HTML report: its content for each kind of log, its outputs, and a real browser's view."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fieldcal import htmlreport
from fieldcal.cli import run
from fieldcal.htmlreport import MARK

pytest.importorskip("matplotlib")

#: What a log of each kind is simulated with (short holds: the tests stay fast).
LOGS = {
    "accel": ["--no-gyro", "--hold", "3", "--rate", "50"],
    "accel_gyro": ["--hold", "3", "--rate", "50"],
    "mag": ["--mag", "--no-accel", "--no-gyro", "--tumble", "--rate", "50"],
    "points": ["--points", "300", "--no-gyro"],
}
#: The figures each kind's report must draw, and those it must not.
FIGURES = {
    "accel": ({"accel_norm_error", "accel_sphere", "accel_coverage", "accel_log"},
              {"gyro_residuals", "gyro_holds", "mag_norm"}),
    "accel_gyro": ({"accel_norm_error", "accel_sphere", "accel_coverage", "accel_log",
                    "gyro_residuals", "gyro_holds"}, {"mag_norm"}),
    "mag": ({"mag_norm", "mag_sphere", "mag_coverage"}, {"accel_norm_error", "mag_dip"}),
    "points": ({"accel_norm_error", "accel_sphere", "accel_coverage"},
               {"accel_log", "gyro_residuals", "gyro_holds"}),
}


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> dict[str, tuple[Path, Path, Path]]:
    """For each kind: the log, its calibration and its report (calibrate --report)."""
    folder = tmp_path_factory.mktemp("reports")
    done = {}
    for kind, options in LOGS.items():
        # Text from the data (here the log's name) must be escaped on the page.
        log, cal, page = (folder / f"{kind}<&'>.csv", folder / f"{kind}.cal.json",
                          folder / f"{kind}.html")
        assert run(["simulate", "-o", str(log), "--truth", str(folder / f"{kind}.truth.json"),
                    *options]) == 0
        # calibrate replaces an existing report with --overwrite, as every verb does.
        page.write_text(f"<!DOCTYPE html>\n<html><head>{MARK} 0.0'></head></html>",
                        encoding="utf-8")
        assert run(["calibrate", str(log), "-o", str(cal), "--report", str(page), "-q",
                    "--overwrite"]) == 0
        assert "Parameters" in page.read_text(encoding="utf-8")
        done[kind] = (log, cal, page)
    return done


def figure_ids(page: str) -> set[str]:
    return set(re.findall(r"<figure id='(\w+)'><svg", page))


@pytest.mark.parametrize("kind", list(LOGS))
def test_each_kind_of_log_gets_its_figures_and_sections(made, kind):
    page = made[kind][2].read_text(encoding="utf-8")
    wanted, unwanted = FIGURES[kind]
    assert wanted <= figure_ids(page) and not unwanted & figure_ids(page)
    assert page.count("<svg") == len(figure_ids(page))
    # The verdict comes first, before any figure; the parameters are there with their 1σ.
    assert page.index("class='verdict") < page.index("<figure")
    assert "Parameters (± 1σ)" in page and " ± " in page
    if kind.startswith("accel"):
        assert "alpha" in page and "°" in page and "Intervals rejected and dropped" in page
    if kind == "accel_gyro":
        assert "Gyroscope" in page and "misalignment xy" in page
    if kind == "mag":
        assert "field-norm spread" in page and "Accelerometer" not in page
    assert f"{kind}&lt;&amp;&#x27;&gt;.csv" in page and "<&'>" not in page


def test_the_page_is_self_contained_readable_on_a_phone_and_printable(made):
    page = made["accel_gyro"][2].read_text(encoding="utf-8")
    assert "Content-Security-Policy" in page and "default-src 'none'" in page
    assert "name='viewport'" in page and "@media print" in page and "@media (max-width" in page
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", page, re.I)
    assert "<script" not in page and "<link" not in page and "@import" not in page
    assert "http://" not in page.replace("http://www.w3.org/", "")


def test_report_without_the_log_shows_the_file_and_asks_for_the_log(made, tmp_path, capsys):
    _, cal, _ = made["accel_gyro"]
    page_path = tmp_path / "cal_only.html"
    assert run(["report", str(cal), "-o", str(page_path)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {page_path}"
    page = page_path.read_text(encoding="utf-8")
    assert "<svg" not in page and "fieldcal report CAL.json LOG" in page
    assert "Accelerometer: Good" in page and "Gyroscope: Good" in page
    assert "norm error [m/s²]" in page and "misalignment zy" in page


def test_report_with_the_log_draws_the_calibration_files_after_and_its_pngs(made, tmp_path,
                                                                            capsys):
    """The 'after' figures apply the file's parameters: another unit's calibration applied to
    this log draws other errors than the log's own (calibrate --report's page)."""
    log, cal, own = made["accel"]
    doc = json.loads(cal.read_text(encoding="utf-8"))
    doc["sensors"]["accel"]["correction"]["offset"][0] += 0.05  # another unit's bias
    other = tmp_path / "other.cal.json"
    other.write_text(json.dumps(doc), encoding="utf-8")
    page, folder = tmp_path / "other.html", tmp_path / "figs"
    folder.mkdir()
    assert run(["report", str(other), str(log), "-o", str(page), "--figures", str(folder),
                "-q"]) == 0
    mine, moved = own.read_text(encoding="utf-8"), page.read_text(encoding="utf-8")
    assert figure_ids(mine) == figure_ids(moved) == FIGURES["accel"][0]
    norm_errors = [re.search(r"<figure id='accel_norm_error'>.*?</figure>", text, re.S)[0]
                   for text in (mine, moved)]
    assert norm_errors[0] != norm_errors[1]
    pngs = sorted(p.name for p in folder.iterdir())
    assert pngs == sorted(f"{name}.png" for name in FIGURES["accel"][0])
    assert all((folder / name).read_bytes().startswith(b"\x89PNG") for name in pngs)
    # report is like export and apply: an existing file needs --overwrite, the report or any
    # figure (even its own, from the run before).
    new_page = tmp_path / "new.html"
    for argv in (["-o", str(page)], ["-o", str(new_page), "--figures", str(folder)]):
        before = {p.name: p.read_bytes() for p in folder.iterdir()}
        capsys.readouterr()
        assert run(["report", str(other), str(log), *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "already exists: choose another output path or pass " \
            "--overwrite." in err[0]
        assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
        assert not new_page.exists()
    assert run(["report", str(other), str(log), "-o", str(new_page), "--figures",
                str(folder), "--overwrite", "-q"]) == 0
    assert new_page.exists() and all((folder / name).stat().st_mtime_ns
                                     > page.stat().st_mtime_ns for name in pngs)
    assert run(["report", str(other), "-o", str(page), "--overwrite", "-q"]) == 0
    assert "<svg" not in page.read_text(encoding="utf-8")
    # Figures are drawn from the log: without it, --figures is refused, not ignored.
    capsys.readouterr()
    assert run(["report", str(other), "-o", str(tmp_path / "nolog.html"), "--figures",
                str(folder)]) == 2
    assert capsys.readouterr().err == ("error: --figures needs the LOG: the figures are drawn "
                                       "from it (fieldcal report CAL.json LOG -o REPORT.html "
                                       "--figures DIR).\n")
    assert not (tmp_path / "nolog.html").exists()
    # calibrate follows the same rule (issue 16): an existing page or figure, fieldcal's or
    # not, is replaced only with --overwrite (refused before any work).
    foreign = folder / "accel_log.png"
    foreign.write_bytes(b"\x89PNG not ours")
    mine_html = tmp_path / "mine.html"
    mine_html.write_text("<p>mine</p>", encoding="utf-8")
    first = next(folder / f"{name}.png" for name in htmlreport.FIGURES
                 if (folder / f"{name}.png").exists())
    for option, target, refused in (("--figures", folder, first),
                                    ("--report", mine_html, mine_html)):
        capsys.readouterr()
        assert run(["calibrate", str(log), "-o", str(tmp_path / "c.json"), option,
                    str(target), "-q"]) == 2
        assert capsys.readouterr().err == (f"error: {refused} already exists: choose another "
                                           "output path or pass --overwrite.\n")
        assert not (tmp_path / "c.json").exists()
    assert foreign.read_bytes() == b"\x89PNG not ours"
    assert mine_html.read_text(encoding="utf-8") == "<p>mine</p>"
    assert not list(tmp_path.glob(".*.tmp")) and not list(folder.glob(".*.tmp"))


@pytest.mark.parametrize("content", ["t,ax,ay,az\n0,0,0,9.8\n", '{"fieldcal": 1}', ""])
def test_a_file_that_is_not_a_calibration_is_one_line_and_exit_2(tmp_path, capsys, content):
    bad = tmp_path / "bad.cal.json"
    bad.write_text(content, encoding="utf-8")
    out = tmp_path / "r.html"
    assert run(["report", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and not out.exists()


def test_bad_report_arguments_are_one_line(made, tmp_path, capsys):
    log, cal, _ = made["accel"]
    cases = [["report", str(cal), "-o", str(tmp_path / "no" / "r.html")],
             ["report", str(cal), str(tmp_path / "missing.csv"), "-o", str(tmp_path / "r.html")],
             ["report", str(cal), str(log), "-o", str(log), "--overwrite"],
             ["calibrate", str(log), "-o", str(tmp_path / "c.json"), "--figures",
              str(tmp_path / "nofolder")]]
    for argv in cases:
        capsys.readouterr()
        assert run(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: "), (argv, err)


def test_calibrate_without_report_does_not_import_matplotlib(made):
    log = made["accel_gyro"][0]
    code = ("import sys; from fieldcal.cli import run; "
            f"status = run(['calibrate', {str(log)!r}, '-o', {str(log) + '.x.json'!r}, '-q']); "
            "print(status, 'matplotlib' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.split() == ["0", "False"]


# -- in a real browser ---------------------------------------------------------------------
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
#: Quiet, offline headless Chromium: no background requests of its own to confuse the net log.
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
         "--force-device-scale-factor=1", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run",
         "--disable-extensions", "--disable-default-apps", "--enable-logging=stderr", "--v=0"]
#: Appended to a copy of the page (a CSP that allows it): each figure's box, and broken images.
PROBE = """<script>
const boxes = [...document.querySelectorAll('figure')].map(f => {
  const r = f.querySelector('svg').getBoundingClientRect();
  return [f.id, r.left, r.top + scrollY, r.width, r.height].join(','); });
const broken = [...document.images].filter(i => !(i.complete && i.naturalWidth > 0)).length;
const pre = document.createElement('pre'); pre.id = 'probe';
pre.textContent = JSON.stringify({boxes, broken, height: document.documentElement.scrollHeight});
document.body.appendChild(pre);
</script>"""
WIDTH = 1000


def chromium(folder: Path, page: Path, *action: str) -> subprocess.CompletedProcess:
    assert CHROMIUM is not None
    return subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={folder / 'profile'}",
                           *action, page.resolve().as_uri()],
                          capture_output=True, text=True, timeout=60)


def page_requests(net_log: Path) -> list[str]:
    """URLs the page asked for (requests of the browser's own have no origin)."""
    log = json.loads(net_log.read_text(encoding="utf-8"))
    start = log["constants"]["logEventTypes"]["URL_REQUEST_START_JOB"]
    return [e["params"]["url"] for e in log["events"]
            if e["type"] == start and e["params"].get("initiator") != "not an origin"
            and not e["params"].get("url", "data:").startswith(("data:", "file:"))]


def console_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if ":CONSOLE" in line]


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed: scripts/test installs "
                    "it with apt-get when run as root (apt-get install chromium)")
def test_a_real_browser_draws_every_figure_without_errors_or_requests(made, tmp_path):
    started = time.monotonic()
    page = made["accel_gyro"][2]
    text = page.read_text(encoding="utf-8")
    probed = tmp_path / "probed.html"
    probed.write_text(text.replace("default-src 'none';", "default-src 'none'; "
                                   "script-src 'unsafe-inline';")
                      .replace("</body>", PROBE + "</body>"), encoding="utf-8")
    dom = chromium(tmp_path, probed, "--dump-dom")
    found = json.loads(re.search(r"<pre id=\"probe\">(.*?)</pre>", dom.stdout).group(1)
                       .replace("&quot;", '"'))
    assert found["broken"] == 0
    boxes = [(name, *map(float, rest)) for name, *rest in
             (box.split(",") for box in found["boxes"])]
    assert {b[0] for b in boxes} == FIGURES["accel_gyro"][0]
    # The page itself, as it is: the screenshot, its console and its network requests.
    shot, net = tmp_path / "shot.png", tmp_path / "net.json"
    done = chromium(tmp_path, page, f"--window-size={WIDTH},{found['height']}",
                    f"--screenshot={shot}", f"--log-net-log={net}")
    assert console_lines(done.stderr) == []
    assert page_requests(net) == []
    from matplotlib.image import imread

    pixels = imread(shot)[..., :3].mean(axis=2)
    for name, left, top, width, height in boxes:
        assert width > 300 and height > 100, name
        crop = pixels[int(top):int(top + height), int(left):int(left + width)]
        assert crop.std() > 0.05 and (crop < 0.9).mean() > 0.01, name  # drawn, not blank
    # The checks can fail: a page that fetches something and logs an error is caught.
    bad = tmp_path / "bad.html"
    bad.write_text("<!DOCTYPE html><p>x</p><img src='http://127.0.0.1:9/a.png'>"
                   "<script>console.error('boom')</script>", encoding="utf-8")
    caught = chromium(tmp_path, bad, f"--log-net-log={net}", "--dump-dom")
    assert console_lines(caught.stderr) and page_requests(net) == ["http://127.0.0.1:9/a.png"]
    assert time.monotonic() - started < 20
    assert np.isfinite(pixels).all()


def test_the_verdict_follows_the_figures_of_the_file(made):
    import dataclasses

    from fieldcal.calibration import Calibration, ErrorSummary
    from fieldcal.calibration.verdicts import verdict

    accel = Calibration.load(made["accel"][1]).accel
    quality, cov = accel.quality, accel.quality.coverage
    assert verdict(accel).level == "good"

    def judged(**changes: object) -> tuple[str, str]:
        found = verdict(dataclasses.replace(accel, quality=quality._replace(**changes)))
        return found.level, found.words

    assert judged(coverage=cov._replace(verdict="insufficient"))[0] == "bad"
    assert judged(coverage=cov._replace(verdict="marginal"))[0] == "caution"
    level, words = judged(residual=ErrorSummary(0.3, 1.0), cross_validated=ErrorSummary(0.3, 1))
    assert level == "caution" and "motion or vibration" in words
    # Held out 3x worse than fitted with 14 poses of 9 parameters is what noise gives (2.8x);
    # 5x is not.
    fitted = quality.residual
    assert judged(cross_validated=ErrorSummary(2.8 * fitted.rms, 1.0))[0] == "good"
    assert judged(cross_validated=ErrorSummary(5 * fitted.rms, 1.0))[0] == "caution"


def test_without_matplotlib_a_report_of_the_log_is_one_line_naming_the_extra(made, tmp_path,
                                                                              capsys,
                                                                              monkeypatch):
    log, cal, _ = made["accel"]
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import fails
    capsys.readouterr()
    assert run(["report", str(cal), str(log), "-o", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'fieldcal[report]'" in err[0]
    assert run(["report", str(cal), "-o", str(tmp_path / "r.html"), "-q"]) == 0  # no figures


def test_a_log_with_none_of_the_calibrations_sensors_is_one_line_and_exit_2(made, tmp_path,
                                                                             capsys):
    (accel_log, accel_cal, _), (mag_log, mag_cal, _) = made["accel"], made["mag"]
    for cal, log, sensors in ((accel_cal, mag_log, "accel"), (mag_cal, accel_log, "mag")):
        page = tmp_path / "r.html"
        capsys.readouterr()
        assert run(["report", str(cal), str(log), "-o", str(page)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"error: {log} has none of {cal.name}'s sensors ({sensors}): give the "
                       "log it was made from, or another log of the same sensors."]
        assert not page.exists()


def test_only_the_calibrations_sensors_are_shown_and_those_the_log_lacks_are_named(
        made, tmp_path, capsys):
    both = tmp_path / "both<&>.csv"
    assert run(["simulate", "-o", str(both), "--truth", str(tmp_path / "t.json"), "--mag",
                "--no-gyro", "--hold", "3", "--rate", "50"]) == 0
    mag_cal, both_cal = tmp_path / "mag.cal.json", tmp_path / "both.cal.json"
    assert run(["calibrate", str(both), "-o", str(mag_cal), "--sensors", "mag", "-q"]) == 0
    assert run(["calibrate", str(both), "-o", str(both_cal), "-q"]) == 0
    # The magnetometer's calibration with a log of both: no accelerometer on the page.
    page = tmp_path / "mag.html"
    assert run(["report", str(mag_cal), str(both), "-o", str(page), "-q"]) == 0
    text = page.read_text(encoding="utf-8")
    assert "Accelerometer" not in text and "accel units" not in text and "poses" not in text
    assert "Magnetometer: " in text and figure_ids(text) == {"mag_norm", "mag_sphere",
                                                              "mag_coverage"}
    # Both triads' calibration with an accelerometer-only log: the magnetometer's section is
    # the file's, and the page says why.
    page = tmp_path / "both.html"
    assert run(["report", str(both_cal), str(made["accel"][0]), "-o", str(page), "-q"]) == 0
    text = page.read_text(encoding="utf-8")
    assert "Magnetometer: " in text and "field-norm spread" in text
    assert not figure_ids(text) & {"mag_norm", "mag_sphere", "mag_coverage", "mag_dip"}
    assert (f"{made['accel'][0].name.replace('&', '&amp;').replace('<', '&lt;')}"
            .replace("'", "&#x27;").replace(">", "&gt;") + " has no magnetometer columns: "
            "its section shows the calibration file only, without figures") in text


def test_fitting_no_triad_is_an_input_error(made):
    from fieldcal import api
    from fieldcal.errors import InputError

    analysis = api.analyse(made["mag"][0])
    with pytest.raises(InputError, match="has none of the triads to calibrate"):
        api.fit(analysis._replace(sensors=()))


def test_a_rate_table_gyro_is_judged_by_its_rate_norm_fit(tmp_path):
    import dataclasses

    from test_gyro_cli import rate_table_log

    from fieldcal.calibration import Calibration, ErrorSummary
    from fieldcal.calibration.verdicts import verdict

    log, page = tmp_path / "rt.csv", tmp_path / "rt.html"
    rate_table_log(log, rate_deg_s=20.0, gyro_noise_rad_s=2e-4, seed=1)
    assert run(["calibrate", str(log), "--rate-table", "20", "--latitude", "45", "--gravity",
                "9.80665", "-o", str(tmp_path / "rt.cal.json"), "--report", str(page),
                "-q"]) == 0
    text = page.read_text(encoding="utf-8")
    gyro = Calibration.load(tmp_path / "rt.cal.json").sensors["gyro"]
    table = gyro.rate_table
    assert "motions" not in text and "rotation residual" not in text and "n/a" not in text
    assert ("Gyroscope: Good</h2><p>The table&#x27;s rate norm fits the attitudes as well as "
            f"their noise allows: rate-norm error RMS {table.norm_error.rms:.3g} rad/s fitted"
            ) in text
    assert (f"{table.norm_error_cross_validated.rms:.3g} rad/s with each attitude left out, "
            f"over 14 attitudes at 20 °/s; noise-to-rate {table.noise_to_rate:.2g}") in text
    assert "rate-norm error per attitude [rad/s]" in text and "On a rate table turning" in text
    assert f"{100 * table.predicted_scale_sigma[0]:.2g} %" in text
    assert "Per attitude on the rate table" in text and "gyro_residuals" in figure_ids(text)

    def judged(**changes: object) -> tuple[str, str]:
        found = verdict(dataclasses.replace(gyro, rate_table=table._replace(**changes)))
        return found.level, found.words

    assert judged()[0] == "good"
    assert judged(noise_to_rate=0.2)[0] == "bad"
    assert judged(predicted_scale_sigma=np.array([0.001, np.inf, 0.001]))[0] == "bad"
    assert judged(noise_to_rate=0.03)[0] == "caution"
    # 14 attitudes of 9 parameters: noise alone makes the held-out errors 2.8x the fitted.
    fitted = table.norm_error.rms
    assert judged(norm_error_cross_validated=ErrorSummary(2.8 * fitted, 1.0))[0] == "good"
    level, words = judged(norm_error_cross_validated=ErrorSummary(6 * fitted, 1.0))
    assert level == "caution" and "Attitudes left out fit 6x worse" in words


def verdict_box(page: str, sensor: str) -> str:
    return re.search(rf"<div class='verdict \w+'><h2>{sensor}: .*?</div>", page, re.S)[0]


def test_the_accelerometers_verdict_names_what_the_file_knows(made, tmp_path):
    """The file does not say whether it was fitted to held poses or to a point set's rows:
    the verdict says observations, whatever the log shown."""
    from fieldcal.calibration import Calibration

    points_cal, posed_log = made["points"][1], made["accel"][0]
    rows = Calibration.load(points_cal).accel.quality.coverage.poses
    for argv, count in (([str(points_cal), str(posed_log)], rows), ([str(made["accel"][1])], 14)):
        page = tmp_path / "v.html"
        assert run(["report", *argv, "-o", str(page), "--overwrite", "-q"]) == 0
        box = verdict_box(page.read_text(encoding="utf-8"), "Accelerometer")
        assert f"({count} observations, cond(H)" in box and "the observations it did not see" \
            in box
        assert "poses" not in box and "rows" not in box
        differs = "is not the calibration file&#x27;s"
        assert (differs in page.read_text(encoding="utf-8")) == (len(argv) == 2)


def test_the_pages_terminal_summary_is_what_calibrate_prints(made, tmp_path, capsys,
                                                              monkeypatch):
    import html

    # A preamble line (a reader's note) and a magnetometer that cannot be calibrated (a note).
    lines = made["accel_gyro"][0].read_text(encoding="utf-8").splitlines()
    noise = np.random.default_rng(0).normal(20.0, 0.1, (len(lines) - 1, 3))
    log = tmp_path / "notes.csv"
    log.write_text("\n".join(["logger v1 started", lines[0] + ",mx,my,mz"]
                             + [f"{line},{m[0]:.4f},{m[1]:.4f},{m[2]:.4f}"
                                for line, m in zip(lines[1:], noise, strict=True)]) + "\n",
                   encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert run(["calibrate", log.name, "--report", "notes.html"]) == 0
    printed = [line for line in capsys.readouterr().out.splitlines()
               if not line.startswith("wrote ")]
    page = (tmp_path / "notes.html").read_text(encoding="utf-8")
    shown = html.unescape(re.search(r"calibrate prints it\)</summary><pre>(.*?)</pre>", page,
                                    re.S)[1]).splitlines()
    assert shown == printed
    assert printed[0].endswith(" calibrate notes.csv") and printed[1].startswith("read      ")
    assert any(line.startswith("note      the mag was not calibrated") for line in printed)


def test_figures_are_written_as_bytes_atomically(tmp_path):
    from fieldcal.errors import InputError
    from fieldcal.io.files import write_atomic

    target, data = tmp_path / "f.png", b"\x89PNG\r\n\x1a\n\x00\xff" * 1000
    write_atomic(target, data, replace=False)
    assert target.read_bytes() == data
    with pytest.raises(InputError, match="already exists"):
        write_atomic(target, b"other", replace=False)
    write_atomic(target, "text, as UTF-8: °")
    assert target.read_bytes() == "text, as UTF-8: °".encode()
    assert [p.name for p in tmp_path.iterdir()] == ["f.png"]


def test_warnings_of_the_fit_are_shown_once_and_kept_for_the_page(made, tmp_path, capsys,
                                                                   monkeypatch):
    import warnings

    from fieldcal import api
    from fieldcal.errors import FieldcalWarning, FitError

    log = made["accel"][0]
    fit = api.fit

    def warned(analysis, *, force=False):
        warnings.warn(FieldcalWarning("first"), stacklevel=1)
        done = fit(analysis, force=force)
        warnings.warn(FieldcalWarning("second"), stacklevel=1)
        return done

    monkeypatch.setattr(api, "fit", warned)
    page = tmp_path / "w.html"
    capsys.readouterr()
    assert run(["calibrate", str(log), "-o", str(tmp_path / "w.json"), "--report", str(page),
                "-q"]) == 0
    assert capsys.readouterr().err == "warning: first\nwarning: second\n"
    assert "<li>first</li><li>second</li>" in page.read_text(encoding="utf-8")

    def refused(analysis, *, force=False):
        warnings.warn(FieldcalWarning("before the refusal"), stacklevel=1)
        raise FitError("refused.")

    monkeypatch.setattr(api, "fit", refused)
    assert run(["calibrate", str(log), "-o", str(tmp_path / "r.json"), "-q"]) == 3
    assert capsys.readouterr().err == "warning: before the refusal\nerror: refused.\n"


@pytest.mark.parametrize("kind", ["accel_gyro", "points"])
def test_every_id_on_the_page_is_unique_and_every_reference_resolves(made, kind):
    page = made[kind][2].read_text(encoding="utf-8")
    ids = re.findall(r"""\bid=["']([^"']+)["']""", page)
    assert len(ids) > 100 and len(ids) == len(set(ids))
    references = set(re.findall(r"""(?:url\(#|href=["']#)([^"')]+)""", page))
    assert references and references <= set(ids)


DATA = Path(__file__).parent / "data"
FERRARIS = ["--columns", "ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,gy=gyr_y,gz=gyr_z", "--rate",
            "102.4", "--accel-units", "m/s^2", "--gyro-units", "deg/s"]


def after_header(page: str) -> str:
    """The page but its header (which names the calibration file and the log shown)."""
    return page[page.index("</header>"):]


def test_report_of_a_calibration_and_its_log_is_calibrates_page(tmp_path):
    """imucal's session calibrated with --model bias-scale: fieldcal report CAL LOG (without
    --model: the file says bias-scale) refits as calibrate did, so it shows the same verdicts,
    the same 13 poses and the same gyro residuals: the same page."""
    log = DATA / "imucal_ferraris" / "example_ferraris_session.csv"
    cal, made, shown = tmp_path / "f.cal.json", tmp_path / "made.html", tmp_path / "shown.html"
    assert run(["calibrate", str(log), *FERRARIS, "--model", "bias-scale", "-o", str(cal),
                "--report", str(made), "-q"]) == 0
    assert run(["report", str(cal), str(log), *FERRARIS, "-o", str(shown), "-q"]) == 0
    page = shown.read_text(encoding="utf-8")
    assert "13 static poses used" in page and "fitted RMS 0.45, max 0.981" in page
    assert verdict_box(page, "Accelerometer").startswith("<div class='verdict good'>")
    # The gyro's model is the file's, not chosen again: only its reason differs.
    chosen = re.compile(r"(  model     rotation-scale \(6 terms\)), [^\n]*")
    assert chosen.sub(r"\1", after_header(page)) == chosen.sub(
        r"\1", after_header(made.read_text(encoding="utf-8")))
    assert "rotation-scale (6 terms), as asked" in page
    assert "Model rotation-scale: calibrated = M (raw − b)" in page  # the page names it


def test_the_gyro_bars_are_the_residuals_the_fit_holds_and_another_files_is_noted(made):
    """The 'fitted' bars are the residuals per motion the result of the log's fit holds
    (GyroResult.motion_residual_deg), which are the file's M and b on the motions of the log it
    was made from; a file of other parameters is said in the notes."""
    import dataclasses

    from fieldcal import api, figures
    from fieldcal.calibration import Calibration
    from fieldcal.gyro import rotation_residual_deg

    log, cal_path, _ = made["accel_gyro"]
    done = api.fit(api.analyse(log))
    cal = Calibration.load(cal_path)
    own = cal.gyro
    axes = figures.gyro_residuals(done.gyro, done.calibration.gyro).axes[0]
    bars = np.array([p.get_height() for p in axes.patches][:len(done.gyro.motions)])
    assert np.sqrt(np.mean(bars ** 2)) == pytest.approx(own.rotation.fitted.rms, rel=1e-6)
    through_file = rotation_residual_deg(done.gyro.motions, own.offset, own.correction)
    assert np.allclose(bars, through_file, rtol=1e-6, atol=1e-9)
    assert htmlreport._refit_differs(cal, done) == []
    tilted = Calibration(sensors={**cal.sensors, "gyro": dataclasses.replace(
        own, correction=own.correction * 1.05)})
    assert any("gyro fit of this log has another M or b" in note
               for note in htmlreport._refit_differs(tilted, done))


def test_the_holds_figure_draws_the_holds_residuals_the_fit_holds(made):
    """The log's fit's own figures (GyroResult.hold_residuals), nothing recomputed: one series
    and the noise band per axis when G was not chosen."""
    from fieldcal import api, figures

    log, _, page = made["accel_gyro"]
    done = api.fit(api.analyse(log))
    result = done.calibration.gyro
    residuals = result.hold_residuals
    assert residuals is not None and len(residuals.before_deg_s) >= 6
    assert result.g_sensitivity is None
    for axis, ax in enumerate(figures.gyro_holds(result).axes):
        (points,) = ax.get_lines()[:1]
        assert np.array_equal(points.get_ydata(), residuals.before_deg_s[:, axis])
        assert "G not chosen" in points.get_label()
        band = ax.collections[0].get_paths()[0].vertices[:, 1]
        assert np.isclose(band.max(), residuals.noise_deg_s[:, axis].max())
    text = page.read_text(encoding="utf-8")
    assert "Each static hold&#x27;s gyro mean less what the fit of this log predicts" in text
    assert "G was not chosen: the model is the one without it" in text
    assert "The holds&#x27; means scatter about the model with a Birge ratio of" in text


def test_a_chosen_g_is_drawn_before_and_after_and_tabled_on_the_page(tmp_path):
    """A result with G: the holds' means through the fit without G and with G f taken off,
    the G table in °/s per g and the model's formula with G."""
    import math

    from fieldcal import figures
    from fieldcal.calibration import (
        Calibration,
        GyroGSensitivity,
        GyroResult,
        HoldResiduals,
        HoldsQuality,
        RotationQuality,
    )

    rng = np.random.default_rng(5)
    before, noise = rng.normal(0, 0.02, (12, 3)), np.full((12, 3), 0.002)
    after = rng.normal(0, 0.002, (12, 3))
    g = np.full((3, 3), math.radians(0.05) / 9.80665)
    result = GyroResult(
        correction=np.eye(3), offset=np.zeros(3), units="rad/s", scale=np.ones(3),
        scale_sigma=np.zeros(3), misalignment=np.zeros(6), misalignment_sigma=np.zeros(6),
        bias_sigma=np.zeros(3), correction_covariance=np.zeros((9, 9)),
        rotation=RotationQuality(fitted=None, cross_validated=None, motions=11),
        g_sensitivity=GyroGSensitivity(matrix=g, sigma=g / 10),
        holds=HoldsQuality(birge_ratio=1.04, dof=24, bias_scaled=False),
        hold_residuals=HoldResiduals(before_deg_s=before, after_deg_s=after,
                                     noise_deg_s=noise))
    for axis, ax in enumerate(figures.gyro_holds(result).axes):
        grey, green = ax.get_lines()[:2]
        assert np.array_equal(grey.get_ydata(), before[:, axis])
        assert np.array_equal(green.get_ydata(), after[:, axis])
        assert green.get_label() == "after: with G f taken off"
    page = htmlreport.build(Calibration(sensors={"gyro": result}), cal_name="g.cal.json").html
    assert "g-sensitivity G (± 1σ, °/s per g)" in page and "+0.05 ± 0.005" in page
    assert "calibrated = M (raw − b) − G f, f the calibrated accelerometer" in page
    assert "Birge ratio of 1 (24 degrees of freedom)." in page
    assert "scaled up by it" not in page


def test_one_verdict_on_the_page_in_the_summary_and_in_batchs_table(tmp_path, capsys):
    """CK-Explorer's tumbled point set, whose calibration barely lowers the norm error (0.395
    to 0.392 m/s²): usable with care on the page, in calibrate's summary and in batch's
    verdict column alike, for the same reason."""
    import csv
    import html

    log = DATA / "ck_accmag" / "acc_mag_log.csv"
    page = tmp_path / "ck.html"
    capsys.readouterr()
    assert run(["calibrate", str(log), "-o", str(tmp_path / "ck.cal.json"), "--report",
                str(page)]) == 0
    printed: list[str] = []
    for line in capsys.readouterr().out.splitlines():
        if line.startswith("verdict   "):
            printed.append(line)
        elif printed and line.startswith(" " * 12):  # a long verdict goes on, indented
            printed[-1] += " " + line.strip()
    assert printed[0].startswith("verdict   accel usable with care: The norm error stays "
                                 "large after calibration (4 % of gravity, RMS)")
    assert printed[1:] == ["verdict   mag good"]
    box = verdict_box(page.read_text(encoding="utf-8"), "Accelerometer")
    assert "<h2>Accelerometer: Usable with care</h2>" in box
    assert html.escape(printed[0].split(": ", 1)[1], quote=True) in box
    units = tmp_path / "units"
    units.mkdir()
    manifest = tmp_path / "units.csv"
    manifest.write_text(f"unit,log\nck,{log}\n", encoding="utf-8")
    assert run(["calibrate", "--manifest", str(manifest), "-o", str(units), "--jobs", "1",
                "-q"]) == 0
    with (units / "summary.csv").open(encoding="utf-8") as table:
        assert [row["verdict"] for row in csv.DictReader(table)] == ["usable with care"]


def test_a_point_sets_page_words_its_rows_and_noise_as_the_summary_does(made, tmp_path):
    """No 'Birge ratio nan' and no held poses on a point set's page: the summary's fitted
    rows, k-fold blocks and noise from the residuals; the file alone says observations."""
    log, cal, page = made["points"]
    text = page.read_text(encoding="utf-8")
    assert "nan" not in text.replace("nan-", "").lower().split("<svg")[0]
    assert "<td>after (fitted rows)</td>" in text
    assert re.search(r"<td>cross-validated, k-fold \(\d+ contiguous blocks\)</td>", text)
    assert re.search(r"Noise [\d.e-]+ m/s\^2 per axis per sample, from the residuals", text)
    assert "fitted poses" not in text and "leave one out" not in text
    alone = tmp_path / "alone.html"
    assert run(["report", str(cal), "-o", str(alone), "-q"]) == 0
    text = alone.read_text(encoding="utf-8")
    assert "Birge" not in text and "scaled to the residuals" in text
    assert "<td>after (fitted observations)</td>" in text


def test_the_parameters_name_the_offset_m_b_and_the_gyros_raw_unit_as_the_summary(
        made, tmp_path, capsys):
    """The accel's second bias column is M·b (the offset in the calibrated frame), with its
    1σ; the gyro's bias is in 'raw deg/s' on the page and in the summary alike."""
    import html

    from fieldcal.calibration import Calibration

    log, cal_path, page_path = made["accel_gyro"]
    page = html.unescape(page_path.read_text(encoding="utf-8"))
    accel = Calibration.load(cal_path).accel
    offset = accel.model.correction @ accel.model.bias
    assert "<th>offset M·b (calibrated frame)</th>" in page and "<th>in m/s²</th>" not in page
    assert f"<td>bias x</td><td>{accel.model.bias[0]:+.5g} ± " in page
    assert re.search(rf"<td>{re.escape(f'{offset[0]:+.5g}')} ± [\d.e-]+ m/s²</td>", page)
    gyro = Calibration.load(cal_path).gyro
    assert f"<td>bias x</td><td>{gyro.offset[0]:+.5g} ± {gyro.bias_sigma[0]:.2g}</td>" \
           f"<td>raw {gyro.units}</td>" in page
    assert f"<td>raw {gyro.units} per rad/s</td>" in page
    capsys.readouterr()
    assert run(["calibrate", str(log), "-o", str(tmp_path / "g.cal.json")]) == 0
    summary = capsys.readouterr().out
    assert re.search(rf"  bias      x .*  \[raw {re.escape(gyro.units)}\]\n", summary)
    assert f"[raw {gyro.units} per rad/s]" in summary


def test_a_long_series_is_sampled_and_its_caption_says_how(made, tmp_path, monkeypatch):
    """Past the figures' limits every k-th point is drawn, and the caption counts them."""
    from fieldcal import figures

    log, cal, _ = made["points"]
    monkeypatch.setattr(figures, "MAX_LINE_POINTS", 100)
    monkeypatch.setattr(figures, "MAX_POINTS", 50)
    page = tmp_path / "sampled.html"
    assert run(["report", str(cal), str(log), "-o", str(page), "-q"]) == 0
    text = page.read_text(encoding="utf-8")
    shown = dict(re.findall(r"<figure id='(\w+)'>.*?<figcaption>[^<]*Showing ([\d,]+ of "
                            r"[\d,]+ samples \(every \d+\w\w\))\.</figcaption>", text, re.S))
    rows = int(re.search(r"Showing \d+ of (\d+) samples", text)[1])
    assert 250 < rows <= 300  # the point set's 300 rows, those the fit rejected aside
    step = -(-rows // 100)
    assert shown["accel_norm_error"] == f"{len(range(0, rows, step))} of {rows} samples " \
                                        f"(every {step}{'rd' if step == 3 else 'th'})"
    assert shown.keys() == {"accel_norm_error", "accel_sphere", "accel_coverage"}
    assert "Showing" not in made["accel"][2].read_text(encoding="utf-8")
