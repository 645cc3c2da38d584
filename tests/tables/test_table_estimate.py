"""CSV tables -> streamosr estimate: the rows a recording of the same session gives, labels, bad input."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest

from streamosr.cli import main
from streamosr.errors import UserError
from streamosr_haptics.workflows.commands.estimate import estimate
from tests.tables.simtables import profile_text, write_recording, write_tables

COLUMNS = ("object", "repetition", "stiffness", "viscosity", "restitution", "friction", "valid", "reason", "session")


def read_csv(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def sim(tmp_path_factory) -> dict[str, Path]:
    """Two objects, one exploration: a recording and the same signals as per-trial CSV files."""
    d = tmp_path_factory.mktemp("tables")
    out = {"mcap": write_recording(d / "session.mcap", 2, 1), "si": write_tables(d / "si", 2, 1),
           "units": write_tables(d / "units", 2, 1, units=True)}
    for name, units in (("si.toml", False), ("units.toml", True)):
        (d / name).write_text(profile_text(units=units))
        out[name] = d / name
    estimate([str(out["mcap"])], str(d / "mcap.csv"), quiet=True)
    out["rows"] = d / "mcap.csv"
    return out


def _common(rows: list[dict]) -> list[dict]:
    return [{k: r[k] for k in COLUMNS} for r in rows]


def test_tables_give_the_rows_of_the_recording(sim, tmp_path):
    want = _common(read_csv(sim["rows"]))
    assert len(want) == 2 and all(r["valid"] == "True" for r in want)
    estimate([str(sim["si"])], str(tmp_path / "si.csv"), quiet=True, profile=str(sim["si.toml"]))
    assert _common(read_csv(tmp_path / "si.csv")) == want  # the same float32 samples: the same digits
    # mN, mm and ms: converted to N, m and ns; equal to the last printed digit here (a unit's
    # conversion may round the last bit of a float32 sample)
    estimate([str(sim["units"])], str(tmp_path / "u.csv"), quiet=True, profile=str(sim["units.toml"]))
    got = _common(read_csv(tmp_path / "u.csv"))
    for g, w in zip(got, want, strict=True):
        assert {k: g[k] for k in ("object", "repetition", "valid", "session")} == \
            {k: w[k] for k in ("object", "repetition", "valid", "session")}
        for k in ("stiffness", "viscosity", "restitution", "friction"):
            assert float(g[k]) == pytest.approx(float(w[k]), rel=1e-7), k
    # a glob stands for its files
    estimate([str(sim["si"] / "*_*.csv")], str(tmp_path / "g.csv"), quiet=True, profile=str(sim["si.toml"]))
    assert _common(read_csv(tmp_path / "g.csv")) == want


def test_labels_from_a_labels_csv(sim, tmp_path):
    """Files named trial_N.csv, labelled by a CSV (file, object, primitive, repetition)."""
    folder = tmp_path / "numbered"
    folder.mkdir()
    lines = ["file,object,primitive,repetition"]
    for i, f in enumerate(sorted(sim["si"].glob("*.csv"))):
        obj, prim, rep = f.stem.rsplit("_", 2)
        shutil.copy(f, folder / f"trial_{i}.csv")
        lines.append(f"trial_{i}.csv,{obj},{prim},{rep}")
    (tmp_path / "labels.csv").write_text("\n".join(lines) + "\n")
    prof = tmp_path / "p.toml"
    text = sim["si.toml"].read_text()
    prof.write_text("\n".join(x for x in text.splitlines() if not x.startswith("pattern")) + '\nlabels = "labels.csv"\n')
    estimate([str(folder)], str(tmp_path / "f.csv"), quiet=True, profile=str(prof))
    assert _common(read_csv(tmp_path / "f.csv")) == _common(read_csv(sim["rows"]))
    # the same labels CSV given on the command line (--labels) to a profile that names none
    prof.write_text("\n".join(x for x in text.splitlines() if not x.startswith("pattern")) + "\n")
    assert main(["estimate", str(folder), "--profile", str(prof), "--labels", str(tmp_path / "labels.csv"),
                 "--out", str(tmp_path / "g.csv")]) == 0
    assert _common(read_csv(tmp_path / "g.csv")) == _common(read_csv(sim["rows"]))
    # without either, the profile is refused before any file is read
    with pytest.raises(UserError, match=r"give trials.pattern a \(\?P<primitive>...\) group, or trials.labels"):
        estimate([str(folder)], str(tmp_path / "h.csv"), quiet=True, profile=str(prof))
    with pytest.raises(UserError, match=r"--trials markers: tables have no trial events"):
        estimate([str(folder)], str(tmp_path / "h.csv"), quiet=True, profile=str(prof), trials="markers")


def test_the_source_resumes_after_the_batches_it_emitted(sim):
    from streamosr.io.table import TableSource

    files = sorted(str(f) for f in sim["si"].glob("*.csv"))
    settings = {"paths": files, "time_column": "t_ns", "time_unit": "ns", "columns": ["fz", "fx", "z", "x"],
                "batch": 1000, "chunk": 3}
    full = [m for c in TableSource(**settings).chunks() for m in c]
    src = TableSource(**settings)
    chunks = src.chunks()
    head = next(chunks) + next(chunks)
    state = src.snapshot()
    again = TableSource(**settings)
    again.restore(state)
    rest = [m for c in again.chunks() for m in c]
    assert [m.payload for m in head + rest] == [m.payload for m in full]
    assert [int(m.payload.log_time[0]) for m in full] == sorted(int(m.payload.log_time[0]) for m in full)


def test_trials_from_a_column(sim, tmp_path):
    """One file per object holding its three trials, a 'phase' column naming each row's primitive
    (empty between trials): the same rows."""
    folder = tmp_path / "sessions"
    folder.mkdir()
    by_obj: dict[str, list[str]] = {}
    for f in sorted(sim["si"].glob("*.csv"), key=lambda p: int(p.read_text().split("\n", 2)[1].split(",")[0])):
        obj, prim, _ = f.stem.rsplit("_", 2)
        body = f.read_text().splitlines()[1:]
        rows = by_obj.setdefault(obj, [])
        if rows:  # a row between trials (2 ms before the next one's first): no trial
            rows.append(f"{int(body[0].split(',', 1)[0]) - 2_000_000},0,0,0,0,")
        rows += [f"{r},{prim}" for r in body]
    for obj, rows in by_obj.items():
        (folder / f"{obj}.csv").write_text("t_ns,fz,fx,z,x,phase\n" + "\n".join(rows) + "\n")
    text = sim["si.toml"].read_text().replace('per = "file"', 'per = "column"\ncolumn = "phase"')
    prof = tmp_path / "p.toml"
    prof.write_text("\n".join(x for x in text.splitlines() if not x.startswith("pattern"))
                    + "\npattern = '^(?P<object>.+)\\.csv$'\n")
    estimate([str(folder)], str(tmp_path / "f.csv"), quiet=True, profile=str(prof))
    assert _common(read_csv(tmp_path / "f.csv")) == _common(read_csv(sim["rows"]))


def _copy(sim, tmp_path) -> Path:
    folder = tmp_path / "t"
    shutil.copytree(sim["si"], folder)
    return folder


def test_a_missing_column_names_the_file_and_column_and_the_other_files_are_read(sim, tmp_path, capsys):
    folder = _copy(sim, tmp_path)
    bad = folder / "sponge_slide_0.csv"
    text = bad.read_text().splitlines()
    bad.write_text("\n".join([text[0].replace(",fx,", ",f_x,")] + text[1:]) + "\n")
    out = tmp_path / "f.csv"
    assert main(["estimate", str(folder), "--profile", str(sim["si.toml"]), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("streamosr: error: ")
    assert f"{bad}: no column 'fx' (expected a header naming it; columns: t_ns, fz, f_x, z, x)" in err
    rows = sorted(read_csv(str(out) + ".partial"), key=lambda r: r["object"])
    want = _common(read_csv(sim["rows"]))
    assert _common(rows)[1] == want[1]  # the other object's exploration, as from the recording
    assert rows[0]["object"] == "sponge" and rows[0]["valid"] == "False" and rows[0]["reason"] == "slide: no trial"


def test_an_unparsable_value_names_the_line_and_column(sim, tmp_path, capsys):
    folder = _copy(sim, tmp_path)
    bad = folder / "wooden_block_indent_0.csv"
    text = bad.read_text().splitlines()
    f = text[10].split(",")
    f[2] = "n/a"
    text[10] = ",".join(f)
    bad.write_text("\n".join(text) + "\n")
    out = tmp_path / "f.csv"
    assert main(["estimate", str(folder), "--profile", str(sim["si.toml"]), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    assert f"{bad}, line 11, column 'fx': expected a number; got 'n/a'" in err
    rows = read_csv(str(out) + ".partial")
    assert _common(rows)[0] == _common(read_csv(sim["rows"]))[0]
    assert rows[1]["valid"] == "False" and "n/a" in rows[1]["reason"]


def test_a_bad_unit_is_a_profile_error(sim, tmp_path, capsys):
    prof = tmp_path / "p.toml"
    prof.write_text(sim["si.toml"].read_text().replace('column = "fz", unit = "N"', 'column = "fz", unit = "lbf"'))
    with pytest.raises(UserError, match=r"p.toml: table profile: force.normal.unit must be one of 'N', 'mN', "
                                        r"'kN'; got 'lbf'"):
        estimate([str(sim["si"])], str(tmp_path / "f.csv"), quiet=True, profile=str(prof))
    assert main(["estimate", str(sim["si"]), "--profile", str(prof), "--out", str(tmp_path / "f.csv")]) == 2
    prof.write_text(sim["si.toml"].read_text().replace('unit = "ns"', 'unit = "minutes"'))
    with pytest.raises(UserError, match=r"table.time.unit must be one of 's', 'ms', 'us', 'ns'; got 'minutes'"):
        estimate([str(sim["si"])], str(tmp_path / "f.csv"), quiet=True, profile=str(prof))


def test_a_file_name_the_pattern_does_not_match(sim, tmp_path, capsys):
    folder = _copy(sim, tmp_path)
    (folder / "sponge_tap_0.csv").rename(folder / "sponge-tap.csv")
    assert main(["estimate", str(folder), "--profile", str(sim["si.toml"]), "--out", str(tmp_path / "f.csv")]) == 2
    err = capsys.readouterr().err
    assert "sponge-tap.csv: the file name does not match name_pattern" in err


def test_inspect_lists_files_columns_and_which_are_used(sim, tmp_path, capsys):
    folder = _copy(sim, tmp_path)
    extra = folder / "sponge_tap_0.csv"
    text = extra.read_text().splitlines()
    extra.write_text("\n".join([text[0] + ",temp"] + [r + ",21.5" for r in text[1:]]) + "\n")
    assert main(["inspect", str(folder), "--profile", str(sim["si.toml"])]) == 0
    out = capsys.readouterr().out
    assert "6 table file(s); trials: file; force measured" in out
    assert "used columns: t_ns = time (ns), fz = force.normal, fx = force.tangential, z = position.normal, " \
           "x = position.tangential" in out
    assert f"{extra}: t_ns [time (ns)], fz [force.normal], fx [force.tangential], z [position.normal], " \
           "x [position.tangential], temp" in out
