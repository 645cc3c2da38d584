"""The state file: version 2 (JSON + the arrays' bytes) round-trips exactly; version 1 (npz) is still read."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from streamosr.errors import DataError
from streamosr.state import dumps_state, load_state, loads_state, save_state


def _state() -> dict:
    rng = np.random.default_rng(3)
    return {"f": rng.normal(size=(7, 3)), "i": np.arange(5, dtype="<i8"), "b": np.array([True, False]),
            "u": np.array(["x", "yz"]), "empty": np.zeros((0, 4)), "scalar": np.array(2.5, dtype="<f4"),
            "fortran": np.asfortranarray(rng.normal(size=(3, 2))), "nan": np.array([np.nan, 1.0]),
            "tree": [1, {"s": "t", "none": None, "a": np.int16([1, -2])}]}


def test_version_2_round_trips_dtypes_shapes_and_values(tmp_path):
    want = _state()
    save_state(tmp_path / "s.npz", want)
    got = load_state(tmp_path / "s.npz")
    for k in ("f", "i", "b", "u", "empty", "scalar", "fortran", "nan"):
        assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape, k
        np.testing.assert_array_equal(got[k], want[k])
        assert got[k].flags.writeable, k
    got["f"][0, 0] = 99.0  # arrays are the caller's own: writing one changes no other
    assert got["i"].tolist() == [0, 1, 2, 3, 4]
    assert got["tree"][1]["a"].tolist() == [1, -2] and got["tree"][1]["none"] is None


def test_version_1_npz_files_are_still_read():
    doc = json.dumps({"version": 1, "tree": {"a": {"__ndarray__": "a0"}, "n": 2}})
    buf = io.BytesIO()
    np.savez_compressed(buf, __json__=np.frombuffer(doc.encode(), dtype=np.uint8), a0=np.arange(3))
    out = loads_state(buf.getvalue())
    assert out["a"].tolist() == [0, 1, 2] and out["n"] == 2


def test_a_cut_file_is_a_data_error():
    data = dumps_state({"a": np.arange(100)})
    with pytest.raises(DataError, match="not a streamosr state file"):
        loads_state(data[:-8], name="cut")


def test_a_file_of_another_kind_is_named_by_its_first_bytes_not_numpy_s_pickle_hint():
    with pytest.raises(DataError, match=r"^t\.csv: not a streamosr state file \(expected one beginning "
                                        r"b'STREAMOSR-STATE 2\\n' or an \.npz archive; it starts with 'a,b' \(text\)\)$") as e:
        loads_state(b"a,b\n1,2\n", name="t.csv")
    assert "pickle" not in str(e.value)
    with pytest.raises(DataError, match=r"it starts with bytes 89 4d .* \(binary\), an MCAP file\)$"):
        loads_state(b"\x89MCAP0\r\n\x01\x17\x00\x00\x00", name="r.mcap.partial")
