"""The cache folder: one per user, never the current folder, said when used."""

from __future__ import annotations

from pathlib import Path

from streamosr.cache import cache_dir, note


def test_not_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("STREAMOSR_CACHE", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "streamosr"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")  # the XDG rule: a relative value is ignored
    assert cache_dir() == Path(tmp_path / "home" / ".cache" / "streamosr")
    monkeypatch.setenv("STREAMOSR_CACHE", str(tmp_path / "mine"))
    assert cache_dir() == tmp_path / "mine"


def test_the_user_is_told(capsys):
    note("using the simulated session cached in ~/x.mcap")
    assert capsys.readouterr().err == ("streamosr: using the simulated session cached in ~/x.mcap (the cache: "
                                       "$STREAMOSR_CACHE, else $XDG_CACHE_HOME/streamosr)\n")
