import numpy as np
import pytest

from streamosr.errors import DataError
from streamosr_haptics.operators.recogniser.features_io import read_features, write_features
from tests.recognition import synthetic

HEAD = "object,repetition,stiffness,viscosity,restitution,friction,valid,reason\n"


def _write(tmp_path, text, name="f.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_round_trip(tmp_path):
    t = synthetic.table(3, 4)
    write_features(tmp_path / "x.csv", t)
    u = read_features(tmp_path / "x.csv")
    np.testing.assert_array_equal(u.X, t.X)
    assert u.labels.tolist() == t.labels.tolist()
    assert u.valid.all()


def test_invalid_and_nonfinite_rows_are_flagged_and_counted(tmp_path):
    p = _write(tmp_path, HEAD + "a,0,1,1,1,1,true,\na,1,inf,1,1,1,true,\nb,0,1,1,1,1,false,slide lost contact\n")
    t = read_features(p)
    assert t.valid.tolist() == [True, False, False]
    assert t.invalid_reasons() == {"stiffness is not finite": 1, "slide lost contact": 1}
    assert len(t.valid_rows()) == 1


def test_minimal_columns(tmp_path):
    t = read_features(_write(tmp_path, "stiffness,viscosity,restitution,friction,object\n1,2,3,4,a\n"))
    assert t.X.tolist() == [[1, 2, 3, 4]] and t.valid.all()


@pytest.mark.parametrize("text,match", [
    ("", r"f\.csv: empty file"),
    ("object,stiffness\n", r"f\.csv, row 1 \(header\): missing column\(s\) viscosity, restitution, friction"),
    (HEAD + "a,0,1,x,1,1,true,\n", r"f\.csv, row 2, column 'viscosity': expected a number; got 'x'"),
    (HEAD + "a,0,1,1,1,1,maybe,\n", r"row 2, column 'valid': expected true or false; got 'maybe'"),
    (HEAD + "a,-1,1,1,1,1,true,\n", r"row 2, column 'repetition': expected an integer >= 0; got '-1'"),
    (HEAD + "a,0,1,1,1\n", r"row 2: 5 fields; expected 8"),
    (HEAD + ",0,1,1,1,1,true,\n", r"row 2, column 'object': expected an object label"),
    (HEAD, r"no data rows"),
])
def test_errors_name_file_row_column(tmp_path, text, match):
    with pytest.raises(DataError, match=match):
        read_features(_write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match=r"nope\.csv: features file not found"):
        read_features(tmp_path / "nope.csv")
