"""Endpoints: one spelling for every live command, and the well-known endpoint taken or joined."""

from __future__ import annotations

import argparse
import socket

import pytest

from streamosr.errors import UserError
from streamosr.io.zenoh.config import (
    AUTO,
    ENDPOINT_ENV,
    add_zenoh_options,
    open_session,
    parse_endpoints,
    session_kwargs,
)


def _args(*argv: str, listen=(AUTO,)) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_zenoh_options(p, listen=list(listen))
    return p.parse_args(list(argv))


@pytest.fixture
def listener():
    """A plain TCP listener on a loopback ephemeral port (as a router would hold the well-known one)."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        yield f"tcp/127.0.0.1:{s.getsockname()[1]}"
    finally:
        s.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("value, want", [
    ("none", []), ("NONE", []), ("tcp/127.0.0.1:7447", ["tcp/127.0.0.1:7447"]),
    ("127.0.0.1:7447", ["tcp/127.0.0.1:7447"]), ("localhost:1,tls/h:2", ["tcp/localhost:1", "tls/h:2"]),
])
def test_one_spelling(value, want):
    assert parse_endpoints([value], "--listen") == want


@pytest.mark.parametrize("value", ["7447", "bogus", "tcp/", ":7447"])
def test_a_bad_endpoint_names_the_option(value):
    with pytest.raises(UserError, match=rf"^--connect '{value}': expected an endpoint such as"):
        parse_endpoints([value], "--connect")


def test_the_well_known_endpoint_is_joined_when_taken(monkeypatch, listener):
    monkeypatch.setenv(ENDPOINT_ENV, listener)
    args = _args()
    kw = session_kwargs(args)
    assert kw["connect"] == [listener] and kw["listen"] == ["tcp/127.0.0.1:0"] and args.zenoh_auto == "connected"
    kw = session_kwargs(_args("--mode", "client"))
    assert kw["connect"] == [listener] and kw["listen"] == []


def test_the_well_known_endpoint_is_taken_when_free(monkeypatch):
    free = f"tcp/127.0.0.1:{_free_port()}"
    monkeypatch.setenv(ENDPOINT_ENV, free)
    args = _args()
    kw = session_kwargs(args)
    assert kw["listen"] == [free] and kw["connect"] is None and args.zenoh_auto == "listening"


def test_given_endpoints_are_kept(monkeypatch, listener):
    monkeypatch.setenv(ENDPOINT_ENV, listener)
    kw = session_kwargs(_args("--connect", "127.0.0.1:9", "--listen", "none"))
    assert kw["connect"] == ["tcp/127.0.0.1:9"] and kw["listen"] == []
    kw = session_kwargs(_args("--connect", "127.0.0.1:9"))  # not the well-known one: an ephemeral listener
    assert kw["listen"] == ["tcp/127.0.0.1:0"]
    router = session_kwargs(_args(listen=["tcp/127.0.0.1:7447"]))  # a fixed default follows the variable
    assert router["listen"] == [listener]


def test_an_endpoint_in_use_is_one_line_without_zenoh_internals(listener):
    with pytest.raises(UserError) as err:
        open_session(listen=[listener])
    text = str(err.value)
    assert text == (f"cannot listen on {listener}: the address is in use (by a router, another streamosr command "
                    f"or another program); connect to it instead: --connect {listener} --listen none")


def test_the_variable_is_checked(monkeypatch):
    monkeypatch.setenv(ENDPOINT_ENV, "nonsense")
    with pytest.raises(UserError, match=f"^{ENDPOINT_ENV} 'nonsense': expected an endpoint"):
        session_kwargs(_args())
