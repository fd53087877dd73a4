"""The shared file-format check (vfi.calib_io.check_schema)."""

import pytest

from vfi.calib_io import CalibrationError, check_schema


class OtherError(ValueError):
    pass


GOOD = {"schema": "vfi.test_file", "version": 1, "G": [1.0, 2.0]}


def test_check_schema_accepts_a_good_file():
    assert check_schema(dict(GOOD), "cal.json", "vfi.test_file", 1, {"G": list}) == GOOD


@pytest.mark.parametrize("data, needle", [
    (dict(GOOD, schema="vfi.other_file"), "is not a vfi.test_file file (schema: 'vfi.other_file')"),
    ([1, 2], "is not a vfi.test_file file (schema: 'list')"),
    (dict(GOOD, version=2), "unsupported version 2"),
    ({k: v for k, v in GOOD.items() if k != "G"}, "missing field 'G'"),
    (dict(GOOD, G="12"), "G must be a list, got '12'"),
])
def test_check_schema_names_the_file_and_the_fault(data, needle):
    with pytest.raises(CalibrationError) as e:
        check_schema(data, "/tmp/cal.json", "vfi.test_file", 1, {"G": list})
    assert "'/tmp/cal.json'" in str(e.value) and needle in str(e.value)


def test_check_schema_raises_the_callers_error():
    with pytest.raises(OtherError, match=r"'d.pt': unsupported version None"):
        check_schema({"schema": "x"}, "d.pt", "x", 1, error=OtherError)
    with pytest.raises(OtherError, match=r"'d.pt' is not a x checkpoint"):
        check_schema({"schema": "y"}, "d.pt", "x", None, error=OtherError, what="a x checkpoint")
    assert check_schema({"schema": "x", "a": 0}, "d.pt", "x", None, ("a",), error=OtherError)["a"] == 0
