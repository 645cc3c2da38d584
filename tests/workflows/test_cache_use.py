"""The simulated session is kept in the user's cache folder and reused, saying so."""

from __future__ import annotations

from streamosr_haptics.workflows.commands import demo


def test_a_cached_session_is_reused_and_named(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("STREAMOSR_CACHE", str(tmp_path / "c"))
    monkeypatch.chdir(tmp_path)
    cache = demo.default_cache_dir()
    assert cache == tmp_path / "c"
    cache.mkdir()
    path = cache / f"session-2x1-seed0-{demo._simulator_hash()}.mcap"
    path.write_bytes(b"stand-in")  # as if simulated before
    assert demo.simulated_session(cache, objects=2, trials=1) == path
    assert f"using the simulated session cached in {path}" in capsys.readouterr().err
    assert not (tmp_path / "cache").exists()  # nothing in the current folder
