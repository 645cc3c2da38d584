"""Record-level helpers for reading MCAP: chunk decompression and parsing.

The raw record a source emits (:class:`~streamosr.records.RawRecord`, with its
:class:`~streamosr.records.ChannelInfo`) is the engine's, shared by every reader.

The MCAP source reads the outer record stream with mcap's own
:class:`mcap.stream_reader.StreamReader` (``emit_chunks=True``) and splits each
chunk with :func:`split_chunk`, a zero-copy parser of the three record types a
chunk may hold (Schema, Channel, Message). It returns the same records as
``mcap.stream_reader.breakup_chunk`` (a test checks this on every chunked file
of the MCAP conformance suite) but hands message data out as ``memoryview``
slices of the decompressed chunk instead of copying each message through a
``BytesIO``, and checks every length against the bytes that are really there.

>>> import struct
>>> body = struct.pack("<HIQQ", 1, 7, 100, 100) + b"abc"
>>> rec = struct.pack("<BQ", 0x05, len(body)) + body
>>> kind, msg = next(split_chunk(rec))
>>> kind, msg[0], msg[2], bytes(msg[4])
('message', 1, 100, b'abc')
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Schema
from mcap.stream_reader import StreamReader

__all__ = ["READ_ERRORS", "ChunkError", "SkippingReader", "decompress_chunk", "split_chunk"]

#: what mcap (and the decompressors) raise on damaged input
READ_ERRORS: tuple[type[BaseException], ...] = (
    McapError,
    struct.error,
    ValueError,  # includes CRCValidationError and UnicodeDecodeError
    OverflowError,
    UnicodeDecodeError,
    EOFError,
    MemoryError,
    KeyError,
    IndexError,
)

#: message index, chunk index, attachment index, metadata index, summary offset
_SKIP_OPS = frozenset({0x07, 0x08, 0x0A, 0x0D, 0x0E})
_OP_SCHEMA = 0x03
_OP_CHANNEL = 0x04
_OP_MESSAGE = 0x05
_HDR = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")


class ChunkError(ValueError):
    """A chunk cannot be used (bad compression, CRC or record framing)."""


def decompress_chunk(chunk: Chunk, *, validate_crc: bool = True) -> bytes:
    """The uncompressed records of ``chunk``; :class:`ChunkError` says what is wrong."""
    comp = chunk.compression
    try:
        if comp == "zstd":
            import zstandard

            data = zstandard.ZstdDecompressor().decompress(
                chunk.data, max_output_size=chunk.uncompressed_size
            )
        elif comp == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(chunk.data)
        elif comp == "":
            data = chunk.data
        else:
            raise ChunkError(f"unsupported chunk compression {comp!r}")
    except ChunkError:
        raise
    except Exception as exc:  # zstandard.ZstdError, lz4's RuntimeError, ...
        raise ChunkError(f"{comp} decompression failed ({type(exc).__name__}: {exc})") from None
    if len(data) != chunk.uncompressed_size:
        raise ChunkError(
            f"chunk holds {len(data)} bytes after decompression, header says {chunk.uncompressed_size}"
        )
    if validate_crc and chunk.uncompressed_crc != 0:
        crc = zlib.crc32(data)
        if crc != chunk.uncompressed_crc:
            raise ChunkError(
                f"chunk CRC mismatch (expected {chunk.uncompressed_crc:#010x}, computed {crc:#010x})"
            )
    return data


def _string(mv: memoryview, off: int, end: int) -> tuple[str, int]:
    if off + 4 > end:
        raise ChunkError(f"string length at chunk offset {off} runs past the record end")
    (n,) = _U32.unpack_from(mv, off)
    off += 4
    if off + n > end:
        raise ChunkError(f"string of {n} bytes at chunk offset {off} runs past the record end")
    return str(mv[off : off + n], "utf-8"), off + n


def split_chunk(data: bytes | memoryview) -> Iterator[tuple[str, Any]]:
    """Yield ``(kind, record)`` for each record of uncompressed chunk ``data``.

    ``kind`` is ``"schema"`` (an :class:`mcap.records.Schema`), ``"channel"``
    (an :class:`mcap.records.Channel`) or ``"message"``, whose record is the
    tuple ``(channel_id, sequence, log_time, publish_time, data)`` with
    ``data`` a ``memoryview``. Other opcodes are skipped, as the MCAP
    specification asks. Raises :class:`ChunkError` (framing) or
    ``UnicodeDecodeError`` (a name that is not UTF-8).
    """
    mv = memoryview(data)
    size = len(mv)
    off = 0
    while off < size:
        if off + 9 > size:
            raise ChunkError(f"record header at chunk offset {off} is cut off ({size - off} bytes left)")
        op, length = _HDR.unpack_from(mv, off)
        off += 9
        end = off + length
        if end > size:
            raise ChunkError(
                f"record (opcode {op:#04x}) at chunk offset {off - 9} claims {length} bytes; "
                f"{size - off} left in the chunk"
            )
        if op == _OP_MESSAGE:
            if length < 22:
                raise ChunkError(f"message record at chunk offset {off - 9} is {length} bytes (< 22)")
            cid, seq, log_time, pub = _MSG.unpack_from(mv, off)
            yield "message", (cid, seq, log_time, pub, mv[off + 22 : end])
        elif op == _OP_CHANNEL:
            if off + 4 > end:
                raise ChunkError(f"channel record at chunk offset {off - 9} is cut off")
            cid, sid = struct.unpack_from("<HH", mv, off)
            topic, p = _string(mv, off + 4, end)
            enc, p = _string(mv, p, end)
            if p + 4 > end:
                raise ChunkError(f"channel record at chunk offset {off - 9} is cut off")
            (mlen,) = _U32.unpack_from(mv, p)
            p += 4
            mend = p + mlen
            if mend > end:
                raise ChunkError(f"channel metadata at chunk offset {p} runs past the record end")
            meta: dict[str, str] = {}
            while p < mend:
                k, p = _string(mv, p, mend)
                v, p = _string(mv, p, mend)
                meta[k] = v
            yield "channel", Channel(id=cid, schema_id=sid, topic=topic, message_encoding=enc, metadata=meta)
        elif op == _OP_SCHEMA:
            if off + 2 > end:
                raise ChunkError(f"schema record at chunk offset {off - 9} is cut off")
            (sid,) = _U16.unpack_from(mv, off)
            name, p = _string(mv, off + 2, end)
            enc, p = _string(mv, p, end)
            if p + 4 > end:
                raise ChunkError(f"schema record at chunk offset {off - 9} is cut off")
            (dlen,) = _U32.unpack_from(mv, p)
            p += 4
            if p + dlen > end:
                raise ChunkError(f"schema data at chunk offset {p} runs past the record end")
            yield "schema", Schema(id=sid, name=name, encoding=enc, data=bytes(mv[p : p + dlen]))
        off = end


class SkippingReader(StreamReader):
    """mcap's StreamReader, skipping the index and summary records a replay never uses.

    Parsing every MessageIndex entry field by field took about a third of the
    replay time of a large recording; the skipped bytes still pass through the
    data-section CRC. Everything else is mcap's own reading code.
    """

    def _read_record(self, opcode: int, length: int) -> Any:
        if opcode in _SKIP_OPS:
            self._stream.read(length)
            return None
        return super()._read_record(opcode, length)
