import copy
import json
import math
import re
from pathlib import Path

import fastjsonschema
import numpy as np
import pytest

from fieldcal.calibration import Calibration, calfile
from fieldcal.errors import FormatError


@pytest.fixture(scope="module")
def document(tmp_path_factory):
    from fieldcal.cli import run
    folder = tmp_path_factory.mktemp("cal")
    log, truth, cal = folder / "log.csv", folder / "truth.json", folder / "log.cal.json"
    assert run(["simulate", "-o", str(log), "--truth", str(truth), "--hold", "4"]) == 0
    assert run(["calibrate", str(log), "-o", str(cal), "-q"]) == 0
    return json.loads(cal.read_text(encoding="utf-8"))


def _breakages(doc):
    """Documents that break the schema in different places."""
    cases = []
    for path, value in [(("fieldcal",), 2), (("software",), "other 1.0"), (("created",), "today"),
                        (("sensors", "accel", "correction", "matrix"), [[1, 0, 0]]),
                        (("sensors", "accel", "reference_norm"), 3.0),
                        (("sensors", "accel", "units", "calibrated"), "g"),
                        (("sensors", "accel", "quality", "coverage", "verdict"), "fine"),
                        (("sensors", "accel", "model", "bias"), [0, 0, "x"])]:
        broken = copy.deepcopy(doc)
        target = broken
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
        cases.append(broken)
    missing = copy.deepcopy(doc)
    del missing["sensors"]["accel"]["uncertainty"]
    cases.append(missing)
    extra = copy.deepcopy(doc)
    extra["sensors"]["compass"] = {}
    cases.append(extra)
    return cases


def test_a_written_calibration_validates(document):
    calfile.validate(document)


def test_the_generated_validator_agrees_with_the_schema(document):
    # scripts/gen-schema-validator must be re-run whenever the schema changes.
    reference = fastjsonschema.compile(calfile.schema())
    reference(document)
    for broken in _breakages(document):
        with pytest.raises(fastjsonschema.JsonSchemaException):
            reference(broken)
        with pytest.raises(FormatError, match="not a valid fieldcal calibration"):
            calfile.validate(broken)


def test_round_trip_gives_the_same_correction(document, tmp_path):
    path = tmp_path / "c.json"
    path.write_text(calfile.dumps(document), encoding="utf-8")
    result = Calibration.load(path).accel
    m = np.array(document["sensors"]["accel"]["correction"]["matrix"])
    b = np.array(document["sensors"]["accel"]["correction"]["offset"])
    assert np.abs(result.matrix - m).max() < 1e-12 and np.abs(result.offset - b).max() < 1e-12


def test_objects_round_trip_through_the_file_exactly(document, tmp_path):
    cal = Calibration.from_dict(document)
    path = tmp_path / "again.cal.json"
    cal.save(path)
    assert json.loads(path.read_text(encoding="utf-8")) == document
    again = Calibration.load(path)
    assert again.accel.quality == cal.accel.quality
    np.testing.assert_array_equal(again.accel.covariance, cal.accel.covariance)


def test_a_saved_calibration_applies_like_its_matrix(document):
    result = Calibration.from_dict(document).accel
    raw = np.random.default_rng(0).normal(size=(4, 5, 3))
    expected = np.einsum("ij,abj->abi", result.matrix, raw - result.offset)
    np.testing.assert_allclose(result.apply(raw), expected, rtol=1e-12)
    np.testing.assert_allclose(result.apply(raw[0, 0]), expected[0, 0], rtol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        result.apply(np.zeros((3, 2)))


def test_newer_format_is_refused_with_advice(document, tmp_path):
    newer = dict(document, fieldcal=2)
    path = tmp_path / "new.json"
    path.write_text(json.dumps(newer), encoding="utf-8")
    with pytest.raises(FormatError, match="newer than this fieldcal"):
        calfile.read(path)


# --------------------------------------------------------------------------- bad files (issue 17)
# Each generator makes the text of a hostile or damaged calibration file from the document a
# real calibration wrote; every reader (apply, export, report) must refuse it with exit 2 and
# one error line naming the reason, never exit 1 or a traceback.


def _with(doc, path, value):
    """A deep copy of ``doc`` with the key ``path`` (a tuple of keys) set to ``value``."""
    changed = copy.deepcopy(doc)
    target = changed
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return changed


def _text(doc) -> str:
    return json.dumps(doc, indent=1)


def _token(doc, path, token: str) -> str:
    """The JSON text of ``doc`` with the number at ``path`` replaced by ``token`` verbatim
    (NaN, Infinity, 1e400, a 5,000-digit integer: what json.dumps would not write)."""
    marker = 918273645.5
    return _text(_with(doc, path, marker)).replace(repr(marker), token, 1)


GYRO = {"units": {"raw": "deg/s", "calibrated": "rad/s"},
        "correction": {"matrix": (np.eye(3) * math.pi / 180).tolist(), "offset": [0.1, 0, 0]}}


def _with_gyro(doc, matrix=None, offset=None, **extra):
    gyro = copy.deepcopy(GYRO)
    if matrix is not None:
        gyro["correction"]["matrix"] = np.asarray(matrix, dtype=float).tolist()
    if offset is not None:
        gyro["correction"]["offset"] = list(offset)
    gyro.update(extra)
    return _with(doc, ("sensors", "gyro"), gyro)


OFFSET = ("sensors", "accel", "correction", "offset", 1)
DIAGONAL = ("sensors", "accel", "correction", "matrix", 2, 2)

#: name -> (generator of the file's text from a real document, what the error line says)
BAD_FILES = {
    "NaN offset": (lambda doc: _token(doc, OFFSET, "NaN"), "NaN is not a number JSON allows"),
    "Infinity in the matrix": (lambda doc: _token(doc, DIAGONAL, "Infinity"),
                               "Infinity is not a number JSON allows"),
    "-Infinity offset": (lambda doc: _token(doc, OFFSET, "-Infinity"),
                         "-Infinity is not a number JSON allows"),
    "1e400 overflows to inf": (lambda doc: _token(doc, DIAGONAL, "1e400"),
                               "the number 1e400 is beyond a float's range"),
    "reference_norm NaN": (lambda doc: _token(doc, ("sensors", "accel", "reference_norm"),
                                              "NaN"), "NaN is not a number JSON allows"),
    "5,000-digit integer": (lambda doc: _token(doc, OFFSET, "7" * 5000),
                            "an integer of 5000 digits is beyond a float's range"),
    "100,000-deep nesting": (lambda doc: _text(doc)[:-2] + ', "deep": ' + "[" * 100_000
                             + "]" * 100_000 + "}\n", "it is nested too deeply"),
    "ragged gyro covariance": (
        lambda doc: _text(_with_gyro(doc, uncertainty={
            "correction_covariance": [[0.0] * 9] * 8 + [[0.0] * 4]})),
        "correction_covariance[8] must contain at least 9 items"),
    "text in the gyro covariance": (
        lambda doc: _text(_with_gyro(doc, uncertainty={
            "correction_covariance": [["x"] * 9] * 9})),
        "correction_covariance[0][0] must be number"),
    "ragged accel covariance": (
        lambda doc: _text(_with(doc, ("sensors", "accel", "uncertainty", "covariance"),
                                [[0.0] * 9] * 4 + [[0.0]])),
        "covariance must be valid exactly by one definition"),
    "text in the gyro scale": (
        lambda doc: _text(_with_gyro(doc, model={"scale": ["a", "b", "c"]})),
        "scale[0] must be number"),
    "gyro misalignment without its terms": (
        lambda doc: _text(_with_gyro(doc, model={"misalignment": {"xy": 0.0}})),
        "misalignment must contain ['xz', 'yx', 'yz', 'zx', 'zy'] properties"),
    "subnormal gyro diagonal": (
        lambda doc: _text(_with_gyro(doc, matrix=np.diag([0.017, 0.017, 1e-310]))),
        "the gyro correction matrix is singular (condition number 1.7e+308"),
    "zero gyro diagonal": (
        lambda doc: _text(_with_gyro(doc, matrix=np.diag([0.017, 0.017, 0.0]))),
        "the gyro correction matrix is singular (condition number inf"),
    "singular mag matrix": (
        lambda doc: _text(_with(doc, ("sensors", "mag"), _mag([[1, 2, 3], [2, 4, 6], [0, 0, 1]]))),
        "the mag correction matrix is singular"),
    "subnormal gyro scale": (
        lambda doc: _text(_with_gyro(doc, matrix=np.eye(3) * 1e-310)),
        "the gyro correction matrix is too small (smallest singular value 1e-310"),
    "huge gyro matrix": (lambda doc: _text(_with_gyro(doc, matrix=np.eye(3) * 1e200)),
                         "the gyro correction matrix is too large (norm 1e+200"),
    "huge gyro offset": (lambda doc: _text(_with_gyro(doc, offset=[1e200, 0, 0])),
                         "the gyro offset [1e+200, 0.0, 0.0] is beyond ±1e+100 raw units"),
    "negative accel diagonal": (
        lambda doc: _text(_with(doc, DIAGONAL, -doc["sensors"]["accel"]["correction"]
                                ["matrix"][2][2])),
        "The correction matrix has a non-positive diagonal. It is not an accelerometer "
        "calibration in fieldcal's convention"),
    "accel matrix without the zero pattern": (
        lambda doc: _text(_with(doc, ("sensors", "accel", "correction", "matrix", 0, 1), 0.05)),
        "The correction matrix lacks the zero pattern"),
    "a 5,000-character source": (lambda doc: _text(dict(doc, source="s" * 5000)),
                                 "data.source must be shorter than or equal to 4096 characters"),
    "60 kB of advice": (
        lambda doc: _text(_with(doc, ("sensors", "accel", "quality", "coverage", "advice"),
                                ["x" * 60_000])),
        "advice[0] must be shorter than or equal to 1000 characters"),
    "a lone surrogate": (lambda doc: _text(dict(doc, source="\ud800")),
                         "data.source holds a lone surrogate, not text"),
    "a lone surrogate in a key": (
        lambda doc: _text(_with(doc, ("sensors", "accel", "quality", "\udc00x"), 1)),
        "data.sensors.accel.quality holds a lone surrogate, not text"),
    "not UTF-8": (lambda doc: _text(doc).replace('"fieldcal 0', '"fieldcal \udcff0'),
                  "is not a UTF-8 JSON calibration file"),
}


def _mag(matrix):
    return {"units": {"raw": "uT", "calibrated": "uT"}, "reference_norm": 48.0,
            "correction": {"matrix": np.asarray(matrix, dtype=float).tolist(),
                           "offset": [0.0, 0.0, 0.0]},
            "uncertainty": {"offset": [0.0] * 3, "matrix": [[0.0] * 3] * 3},
            "quality": {"spread": {"fitted": 0.01}, "coverage": {"share": 0.9,
                                                                   "verdict": "good"},
                        "samples": 100}}


@pytest.fixture(scope="module")
def log_file(tmp_path_factory):
    from fieldcal.cli import run
    folder = tmp_path_factory.mktemp("log")
    log = folder / "log.csv"
    assert run(["simulate", "-o", str(log), "--truth", str(folder / "t.json"), "--hold", "2",
                "--rate", "20"]) == 0
    return log


def _write(path, text: str) -> None:
    path.write_bytes(text.encode("utf-8", "surrogateescape"))


def _one_error(capsys) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err[:500]
    assert "Traceback" not in err and "internal error" not in err
    return lines[0]


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_every_reader_refuses_a_bad_calibration_file_with_its_reason(document, log_file,
                                                                     tmp_path, capsys, name):
    from fieldcal.cli import run
    make, reason = BAD_FILES[name]
    path = tmp_path / "bad.cal.json"
    _write(path, make(document))
    commands = {"apply": ["apply", str(path), str(log_file), "-o", str(tmp_path / "out.csv")],
                "report": ["report", str(path), "-o", str(tmp_path / "r.html")],
                **{f"export {fmt}": ["export", str(path), "--format", fmt,
                                     "-o", str(tmp_path / f"out.{fmt}")]
                   for fmt in ("px4", "ardupilot", "imu_tk", "c-header", "json")}}
    for command, argv in commands.items():
        capsys.readouterr()
        assert run(argv) == 2, command
        line = _one_error(capsys)
        assert line.startswith(f"error: {path}"), (command, line)
        assert reason in line, (command, line)
        assert len(line) < 400, (command, line[:500])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.cal.json"]


def test_a_file_over_the_size_limit_is_refused_before_it_is_parsed(tmp_path, capsys):
    from fieldcal.cli import run
    path = tmp_path / "huge.cal.json"
    with path.open("wb") as stream:
        stream.write(b'{"fieldcal": 1, "source": "')
        stream.truncate(calfile.MAX_BYTES + 1)  # a sparse file: no 16 MiB written to disk
    for argv in (["report", str(path), "-o", str(tmp_path / "r.html")],
                 ["export", str(path), "--format", "json"]):
        assert run(argv) == 2
        assert _one_error(capsys) == (
            f"error: {path} is larger than 16 MiB, the largest calibration file fieldcal "
            "reads (a calibration is a few kB): it is not a fieldcal calibration.")
    assert not (tmp_path / "r.html").exists()
    path.write_bytes(b" " * calfile.MAX_BYTES)  # at the limit: read, then refused as not JSON
    with pytest.raises(FormatError, match="is not JSON"):
        calfile.read(path)


def test_a_file_of_too_many_values_is_refused_before_it_is_parsed(document, tmp_path,
                                                                  capsys):
    from fieldcal.cli import run
    path = tmp_path / "lists.cal.json"
    count = calfile.MAX_VALUES // 2 + 1  # "[]," is two values
    text = _text(document)[:-2] + ', "extra": [' + "[]," * count + "[]]}"
    _write(path, text)
    assert path.stat().st_size < calfile.MAX_BYTES
    values = text.count(",") + text.count("[") + text.count("{")  # as documented
    assert run(["report", str(path), "-o", str(tmp_path / "r.html")]) == 2
    assert _one_error(capsys) == (
        f"error: {path} holds about {values:,} JSON values, more than the 1,000,000 "
        "fieldcal reads (a calibration holds a few thousand): it is not a fieldcal "
        "calibration.")
    assert not (tmp_path / "r.html").exists()
    half = tmp_path / "half.cal.json"  # under the limit: an unknown key is ignored
    _write(half, _text(document)[:-2] + ', "extra": [' + "[]," * (count // 2) + "[]]}")
    assert set(calfile.read(half)) >= {"extra", "sensors"}


def test_the_python_api_refuses_non_finite_numbers_json_cannot_hold(document):
    for path, value in [(OFFSET, math.nan), (DIAGONAL, math.inf),
                        (("sensors", "accel", "reference_norm"), math.nan),
                        (("sensors", "accel", "intervals", 0, 1), -math.inf),
                        (OFFSET, 10 ** 400)]:
        with pytest.raises(FormatError, match=r"must be finite") as caught:
            Calibration.from_dict(_with(document, path, value))
        assert "data.sensors.accel." in str(caught.value)


def test_a_valid_file_still_reads_after_the_checks(document, tmp_path):
    path = tmp_path / "ok.cal.json"
    _write(path, _text(_with_gyro(document)))
    cal = Calibration.load(path)
    assert set(cal.sensors) == {"accel", "gyro"}
    assert cal.gyro.matrix == pytest.approx(np.eye(3) * math.pi / 180)


def test_the_report_lists_at_most_100_dropped_spans(document, tmp_path):
    from fieldcal import htmlreport
    from fieldcal.cli import run
    spans = [{"interval": [float(i), i + 0.5], "reason": f"reason {i}"} for i in range(150)]
    path = tmp_path / "many.cal.json"
    _write(path, _text(_with(document, ("sensors", "accel", "quality", "dropped"), spans)))
    assert run(["report", str(path), "-o", str(tmp_path / "r.html"), "-q"]) == 0
    page = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert page.count("<li>dropped ") == htmlreport.MAX_LISTED == 100
    assert "reason 99<" in page and "reason 100<" not in page
    assert "… and 50 more dropped spans (the calibration file lists them all)" in page


# -- the results: validated when made, read-only --------------------------------------------------
def _gyro_fields(**changed):
    from fieldcal.calibration import RotationQuality

    fields = dict(correction=np.eye(3), offset=np.zeros(3), units="rad/s", scale=np.ones(3),
                  scale_sigma=np.zeros(3), misalignment=np.zeros(6),
                  misalignment_sigma=np.zeros(6), bias_sigma=np.zeros(3),
                  correction_covariance=np.zeros((9, 9)),
                  rotation=RotationQuality(fitted=None, cross_validated=None, motions=0))
    return {**fields, **changed}


def _mag_fields(**changed):
    from fieldcal.calibration import MagCoverage, MagQuality

    quality = MagQuality(spread=0.01, cross_validated=None, before=None, samples=10,
                         coverage=MagCoverage(share=0.8, verdict="good"), method="lg")
    fields = dict(correction=np.eye(3), offset=np.zeros(3), units="uT", calibrated_units="uT",
                  reference_norm=50.0, reference="given", aligned=False,
                  offset_sigma=np.zeros(3), correction_sigma=np.zeros((3, 3)), quality=quality)
    return {**fields, **changed}


@pytest.mark.parametrize("field, value, match", [
    ("correction", np.eye(2), r"GyroResult.correction: expected shape \(3, 3\), got \(2, 2\)"),
    ("offset", [0.0, math.nan, 0.0], "GyroResult.offset: expected finite numbers"),
    ("misalignment", np.zeros(3), r"GyroResult.misalignment: expected shape \(6,\)"),
    ("kind", "affine", "GyroResult.kind: expected one of full, rotation-scale, scale"),
])
def test_a_gyro_result_of_wrong_shapes_or_names_is_refused(field, value, match):
    from fieldcal.calibration import GyroResult

    with pytest.raises(ValueError, match=match):
        GyroResult(**_gyro_fields(**{field: value}))


@pytest.mark.parametrize("field, value, match", [
    ("correction", np.eye(2), r"MagResult.correction: expected shape \(3, 3\), got \(2, 2\)"),
    ("correction_sigma", np.zeros(3), r"MagResult.correction_sigma: expected shape \(3, 3\)"),
    ("reference_norm", math.inf, "MagResult.reference_norm: expected a positive finite"),
    ("intervals_unit", "ms", "MagResult.intervals_unit: expected one of s, samples"),
])
def test_a_mag_result_of_wrong_shapes_or_units_is_refused(field, value, match):
    from fieldcal.calibration import MagResult

    with pytest.raises(ValueError, match=match):
        MagResult(**_mag_fields(**{field: value}))


def test_an_accel_result_of_a_wrong_covariance_or_norm_is_refused():
    from fieldcal.calibration import AccelResult
    from fieldcal.model import identity

    with pytest.raises(ValueError, match=r"AccelResult.covariance: expected shape \(9, 9\)"):
        AccelResult(model=identity(), covariance=np.zeros((6, 6)))
    with pytest.raises(ValueError, match="AccelResult.reference_norm"):
        AccelResult(model=identity(), reference_norm=-9.8)


def test_results_hold_read_only_copies_of_their_arrays(document):
    from fieldcal.calibration import GyroResult, MagResult

    mine = np.eye(3)
    gyro = GyroResult(**_gyro_fields(correction=mine))
    mag = MagResult(**_mag_fields(correction=mine))
    mine[0, 0] = 2.0  # the caller's array stays the caller's
    accel = Calibration.from_dict(document).accel
    for result in (gyro, mag):
        assert result.matrix[0, 0] == 1.0
        for name in ("correction", "offset"):
            with pytest.raises(ValueError, match="read-only"):
                getattr(result, name)[0] = 1.0
    for array in (accel.covariance, accel.offset, accel.calibrated_offset,
                  accel.calibrated_offset_sigma, gyro.scale_sigma, mag.correction_sigma):
        assert not array.flags.writeable


def test_the_calibrated_offset_and_its_sigma_agree_with_central_differences(document):
    """M·b's 1σ, propagated exactly from the covariance, is the one the report used to take
    by central differences."""
    from fieldcal.model import BIAS, corrections

    accel = Calibration.from_dict(document).accel
    theta = accel.model.as_vector()

    def offsets(thetas):
        return np.einsum("kij,kj->ki", corrections(thetas), thetas[:, BIAS])

    steps = 1e-6 * np.maximum(np.abs(theta), 1e-3)
    shifted = np.eye(len(theta)) * steps
    jacobian = ((offsets(theta + shifted) - offsets(theta - shifted)) / (2 * steps[:, None])).T
    sigma = np.sqrt(np.einsum("ij,jk,ik->i", jacobian, accel.covariance, jacobian))
    assert np.allclose(accel.calibrated_offset, accel.matrix @ accel.offset, rtol=1e-14)
    assert np.allclose(accel.calibrated_offset_sigma, sigma, rtol=1e-8, atol=0.0)


# -- the page agrees with the schema ------------------------------------------------------------
DOC_PAGE = Path(__file__).resolve().parents[1] / "docs" / "calibration-file.md"
#: Each table of the page's "Every key" section: its heading, and where its keys sit.
DOC_SECTIONS = {"Top level": "", "`input`": "input.", "`sensors.accel`": "sensors.accel.",
                "`sensors.gyro`": "sensors.gyro.", "`sensors.mag`": "sensors.mag."}


def _documented_keys() -> set[str]:
    """Every key the page's tables name, dotted from the document's root; a row naming
    several (`uncertainty.bias`, `.scale`) gives the later ones the first one's parent."""
    keys, prefix = set(), None
    for line in DOC_PAGE.read_text(encoding="utf-8").splitlines():
        if line.startswith("### "):
            prefix = DOC_SECTIONS.get(line[4:].strip())
        elif prefix is not None and line.startswith("| `"):
            names = re.findall(r"`([^`]+)`", line.split("|")[1])
            first = names[0]
            keys.add(prefix + first)
            for name in names[1:]:
                parent = first.rsplit(".", 1)[0] if name.startswith(".") else ""
                keys.add(prefix + (parent + name if parent else name.lstrip(".")))
    return keys


def _schema_objects(node, schema):
    """The object schemas ``node`` may be ($ref followed, each branch of oneOf/anyOf)."""
    if "$ref" in node:
        return _schema_objects(schema["definitions"][node["$ref"].split("/")[-1]], schema)
    branches = node.get("oneOf", []) + node.get("anyOf", []) + node.get("allOf", [])
    found = [node] if "properties" in node else []
    return found + [o for branch in branches for o in _schema_objects(branch, schema)]


def _undocumented(node, path, schema, documented) -> list[str]:
    """Keys under ``path`` neither documented nor under a documented key whose own keys the
    page leaves to its row (a key with rows for some of its keys needs rows for all)."""
    missing = []
    for obj in _schema_objects(node, schema):
        for name, child in obj["properties"].items():
            key = path + name
            if any(d.startswith(key + ".") for d in documented):
                missing += _undocumented(child, key + ".", schema, documented)
            elif key not in documented:
                missing.append(key)
    return missing


def _schema_keys(node, path, schema) -> set[str]:
    keys = set()
    for obj in _schema_objects(node, schema):
        for name, child in obj["properties"].items():
            keys |= {path + name} | _schema_keys(child, path + name + ".", schema)
    return keys


def test_the_page_documents_every_key_of_the_schema_and_no_other():
    schema = calfile.schema()
    documented = _documented_keys()
    assert len(documented) > 90
    assert sorted(set(_undocumented(schema, "", schema, documented))) == []
    assert sorted(documented - _schema_keys(schema, "", schema)) == []


def test_the_gyro_kinds_a_result_holds_are_the_gyro_models_and_the_schemas():
    from fieldcal.calibration.results import GYRO_KINDS, INTERVAL_UNITS
    from fieldcal.gyro import GYRO_MODELS

    gyro = calfile.schema()["definitions"]["gyro"]["properties"]
    assert GYRO_KINDS == GYRO_MODELS == tuple(gyro["model"]["properties"]["kind"]["enum"])
    assert list(INTERVAL_UNITS) == calfile.schema()["definitions"]["mag"]["properties"][
        "intervals_unit"]["enum"]


def test_a_calibration_holds_each_triad_s_own_result_type(document):
    cal = Calibration.from_dict(document)
    with pytest.raises(ValueError, match="Expected a GyroResult for 'gyro', got AccelResult"):
        Calibration(sensors={"gyro": cal.accel})
    sensors = {"accel": cal.accel}
    made = Calibration(sensors=sensors)
    sensors.clear()  # the caller's mapping stays the caller's
    assert list(made.sensors) == ["accel"]
