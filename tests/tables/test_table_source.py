"""table-source: the same batches whatever the file's line ends, quoting or blank lines; errors name the place."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from streamosr.errors import DataError
from streamosr.io.table import TableSource, _to_ns

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "tables" / "cup_tap_0.csv"
SETTINGS = {"time_column": "time_ms", "time_unit": "ms", "columns": ["fz_mN", "fx_mN", "z_mm", "x_mm"], "batch": 300}


def _batches(path, **kw):
    return [m.payload for c in TableSource(paths=[str(path)], **{**SETTINGS, **kw}).chunks() for m in c]


def _same(a, b) -> bool:
    """The same samples (a blank line moves the batch boundaries: ``batch`` counts lines)."""
    def cat(bs, k):
        return np.concatenate([x.log_time if k is None else x.cols[k] for x in bs])
    return all(np.array_equal(cat(a, k), cat(b, k)) for k in (None, *SETTINGS["columns"]))


def test_line_ends_quotes_and_blank_lines_give_the_same_batches(tmp_path):
    text = EXAMPLE.read_text()
    lines = text.splitlines()
    ref = _batches(EXAMPLE)
    assert sum(len(b) for b in ref) == len(lines) - 1 and ref[-1].last and not ref[0].last
    (tmp_path / "crlf.csv").write_bytes(text.replace("\n", "\r\n").encode())
    (tmp_path / "quoted.csv").write_text("\n".join([lines[0]] + [f'"{x.split(",", 1)[0]}",{x.split(",", 1)[1]}'
                                                                 for x in lines[1:]]) + "\n")
    (tmp_path / "blank.csv").write_text("\n".join(lines[:50] + [""] + lines[50:]) + "\n")
    for name in ("crlf.csv", "quoted.csv", "blank.csv"):
        assert _same(_batches(tmp_path / name), ref), name


def test_times_in_seconds_are_converted_exactly():
    got = _to_ns(np.array(["1700000000.000000001", "-0.5", "12", "1.5e-3"]), "s")
    assert got.tolist() == [1_700_000_000_000_000_001, -500_000_000, 12_000_000_000, 1_500_000]


def test_a_ragged_row_and_time_going_back_name_the_line(tmp_path):
    lines = EXAMPLE.read_text().splitlines()
    (tmp_path / "ragged.csv").write_text("\n".join(lines[:20] + [lines[20] + ",7"] + lines[21:]) + "\n")
    (tmp_path / "back.csv").write_text("\n".join(lines[:400] + [lines[2]] + lines[400:]) + "\n")
    src = TableSource(paths=[str(tmp_path / "ragged.csv"), str(tmp_path / "back.csv")], **SETTINGS)
    with pytest.raises(DataError) as err:
        got = [m.payload for c in src.chunks() for m in c]
    msg = str(err.value)
    assert f"{tmp_path / 'ragged.csv'}, line 21: expected 5 fields (time_ms, fz_mN, fx_mN, z_mm, x_mm); got 6" in msg
    assert (f"{tmp_path / 'back.csv'}, line 401, column 'time_ms': expected times that do not go backwards; "
            "got a time before the previous row's") in msg
    got = [m.payload for m in TableSource(paths=[str(tmp_path / "back.csv")], **SETTINGS).chunks().__next__()]
    assert sum(len(b) for b in got) == 399 and got[-1].error.startswith(str(tmp_path / "back.csv"))
