import copy
import json

import fastjsonschema
import numpy as np
import pytest

from fieldcal.calibration import Calibration
from fieldcal.errors import FormatError
from fieldcal.io import calfile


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
