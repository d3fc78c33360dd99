"""Length-prefixed frames (u32 little-endian length, then the payload).

Standard library only, so that ``__main__`` can still answer a request with an
``"import"`` error when msgpack or numpy is missing.
"""

from __future__ import annotations

import struct
from typing import BinaryIO

_HEADER = struct.Struct("<I")


def _read_exact(stream: BinaryIO, n: int) -> bytes:
    """Read exactly ``n`` bytes, looping on short reads; fewer only at EOF."""
    parts = []
    remaining = n
    while remaining:
        chunk = stream.read(remaining)
        if not chunk:
            break
        parts.append(chunk)
        remaining -= len(chunk)
    return b"".join(parts)


def read_frame(stream: BinaryIO) -> bytes | None:
    """Read one frame's payload; ``None`` on a clean EOF before a header.

    Raises:
        EOFError: the stream ended inside a frame.
    """
    header = _read_exact(stream, _HEADER.size)
    if not header:
        return None
    if len(header) < _HEADER.size:
        raise EOFError(f"stdin ended inside a frame header ({len(header)} of 4 bytes)")
    (length,) = _HEADER.unpack(header)
    payload = _read_exact(stream, length)
    if len(payload) < length:
        raise EOFError(f"stdin ended inside a frame ({len(payload)} of {length} bytes)")
    return payload


def write_frame(stream: BinaryIO, payload: bytes) -> None:
    """Write one frame and flush it."""
    stream.write(_HEADER.pack(len(payload)))
    stream.write(payload)
    stream.flush()


def _msgpack_str(text: str) -> bytes:
    """Encode ``text`` as a msgpack str (fixstr, str8, str16 or str32)."""
    data = text.encode("utf-8")
    n = len(data)
    if n < 32:
        return bytes([0xA0 | n]) + data
    if n < 0x100:
        return b"\xd9" + struct.pack(">B", n) + data
    if n < 0x10000:
        return b"\xda" + struct.pack(">H", n) + data
    return b"\xdb" + struct.pack(">I", n) + data


def import_error_payload(message: str) -> bytes:
    """The msgpack map ``{"ok": false, "kind": "import", "error": message}``.

    Built by hand so that it can be sent even when msgpack is not installed.
    """
    return (
        b"\x83"
        + _msgpack_str("ok")
        + b"\xc2"
        + _msgpack_str("kind")
        + _msgpack_str("import")
        + _msgpack_str("error")
        + _msgpack_str(message)
    )
