"""Publish one robot's messages over zenoh: reliable, blocking, sequence-numbered (the attachment of
:mod:`streamosr.io.zenoh.keys`), through zenoh's ``AdvancedPublisher``: a cache of the last
``cache_s`` seconds of each key (a restarted worker's subscriber gets them back as history, a
subscriber that missed some gets them back by recovery) and zenoh's sample-miss detection
(sequenced samples and heartbeats) for what is beyond the cache.

The cache is sized in samples per key: ``ceil(cache_s * puts_per_s)``, where ``puts_per_s`` is
the rate of puts of the fastest key (a 1 kHz sensor in batches of 10 samples per put: 100 puts/s,
so the default 20 s keeps 2000 puts, 20 000 sensor samples, per key).

>>> cache_samples(20.0, 1000 / 10)
2000
>>> cache_samples(10.0, 1000)  # one sensor sample per put at 1 kHz
10000
"""

from __future__ import annotations

import math
import secrets
from typing import Any

from streamosr.errors import ConfigError
from streamosr.io.zenoh.keys import (
    KEY_ROOT,
    RESERVED_KINDS,
    check_robot_id,
    encode_attachment,
    input_key,
    now_ns,
    robot_token_key,
)

__all__ = ["CACHE_S", "HEARTBEAT_S", "RobotPublisher", "cache_samples", "undeclare_all"]

#: default cache window of a robot's publisher, seconds of data
CACHE_S = 20.0
#: period of the publisher's sample-miss heartbeat (its last sequence number), seconds
HEARTBEAT_S = 0.5


def cache_samples(cache_s: float, puts_per_s: float) -> int:
    """Puts kept per key for a cache window of ``cache_s`` seconds at ``puts_per_s`` puts per second."""
    if not cache_s > 0 or not puts_per_s > 0:
        raise ConfigError("cache_s", "a cache window and a put rate > 0", (cache_s, puts_per_s))
    return max(1, math.ceil(cache_s * puts_per_s))


def undeclare_all(entities: Any) -> None:
    """Undeclare zenoh publishers/tokens at close; a session already gone is not an error."""
    for e in list(entities):
        try:
            e.undeclare()
        except Exception:
            pass


class _KindPublisher:
    """One key's publishers: the ``AdvancedPublisher`` that puts (cache, miss detection,
    publisher detection) and a plain publisher declared on the same key for its
    ``matching_status`` (zenoh-python's ``AdvancedPublisher`` has none)."""

    __slots__ = ("adv", "plain", "put")

    def __init__(self, adv: Any, plain: Any):
        self.adv = adv
        self.plain = plain
        self.put = adv.put

    @property
    def matching_status(self) -> Any:
        return self.plain.matching_status

    def undeclare(self) -> None:
        undeclare_all([self.adv, self.plain])


class RobotPublisher:
    """Publish one robot's messages: reliable, blocking, sequence-numbered, cached.

    ``put(kind, data, log_time, schema=..., encoding="cdr")`` publishes ``data``
    on ``<root>/<robot>/<kind>``. The publisher's liveliness token
    ``<root>/<robot>/robot`` lives as long as it does. Each key is a zenoh
    ``AdvancedPublisher`` keeping the last ``cache_s`` seconds of puts
    (:func:`cache_samples`) for subscribers that join late or missed some.

    Parameters
    ----------
    session
        An open zenoh session.
    robot
        The robot id (one key chunk).
    cache_s
        Seconds of data each key's cache keeps (at ``puts_per_s``); a worker
        restarted within this window (counted from its last snapshot) loses nothing.
    puts_per_s
        Puts per second of the fastest key (1 kHz in batches of 10 samples: 100).
    """

    def __init__(self, session: Any, robot: str, *, root: str = KEY_ROOT, epoch: int | None = None,
                 cache_s: float = CACHE_S, puts_per_s: float = 100.0, heartbeat_s: float = HEARTBEAT_S):
        import zenoh

        self._z = zenoh
        self.session = session
        self.robot = check_robot_id(robot)
        self.root = root
        self.epoch = secrets.randbits(63) if epoch is None else int(epoch)
        self.cache_s = float(cache_s)
        self.cache_samples = cache_samples(cache_s, puts_per_s)
        self.heartbeat_s = float(heartbeat_s)
        self._pubs: dict[str, _KindPublisher] = {}
        self._seq: dict[str, int] = {}
        self._order = 0  # robot-wide publication order (attachment v2)
        self._encodings: dict[tuple[str, str], Any] = {}
        self.sent = 0
        self._token = session.liveliness().declare_token(robot_token_key(self.robot, root))

    def _publisher(self, kind: str) -> _KindPublisher:
        pub = self._pubs.get(kind)
        if pub is None:
            z = self._z
            from zenoh import ext

            if kind in RESERVED_KINDS or "/" in kind or not kind:
                raise ConfigError("kind", f"one key chunk other than {', '.join(RESERVED_KINDS)}", kind)
            key = input_key(self.robot, kind, self.root)
            adv = ext.declare_advanced_publisher(
                self.session, key,
                congestion_control=z.CongestionControl.BLOCK,
                reliability=z.Reliability.RELIABLE,
                cache=ext.CacheConfig(max_samples=self.cache_samples),
                sample_miss_detection=ext.MissDetectionConfig(heartbeat=self.heartbeat_s),
                publisher_detection=True,
            )
            pub = _KindPublisher(adv, self.session.declare_publisher(key))
            self._pubs[kind] = pub
            self._seq.setdefault(kind, 0)
        return pub

    def put(self, kind: str, data: bytes, log_time: int, *, schema: str = "", encoding: str = "cdr",
            seq: int | None = None) -> int:
        """Publish ``data`` on ``kind``; returns the sequence number it got.

        ``seq`` forces a sequence number (tests use it to simulate loss).
        """
        pub = self._publisher(kind)
        n = self._seq[kind] if seq is None else int(seq)
        self._seq[kind] = n + 1
        key = (encoding, schema)
        enc = self._encodings.get(key)
        if enc is None:
            base = self._z.Encoding.APPLICATION_JSON if encoding == "json" else (
                self._z.Encoding.APPLICATION_CDR if encoding == "cdr" else self._z.Encoding(encoding))
            enc = base.with_schema(schema) if schema else base
            self._encodings[key] = enc
        order = self._order
        self._order = order + 1
        pub.put(data, encoding=enc, attachment=encode_attachment(self.epoch, n, int(log_time), now_ns(), order))
        self.sent += 1
        return n

    def close(self) -> None:
        """Undeclare the publishers and the liveliness token (the session stays open)."""
        undeclare_all(self._pubs.values())
        self._pubs.clear()
        try:
            self._token.undeclare()
        except Exception:
            pass

