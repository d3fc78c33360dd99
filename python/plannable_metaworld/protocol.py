"""Message codec: msgpack maps, the array encoding, and request-field checks."""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

PROTOCOL_VERSION = 1

DTYPES = {"f4": np.dtype("<f4"), "f8": np.dtype("<f8"), "u1": np.dtype("u1")}
"""The protocol's dtype codes and the little-endian numpy dtypes they stand for."""


class RequestError(Exception):
    """The request was malformed or out of order (a reply of kind ``"request"``)."""


def pack(message: dict[str, Any]) -> bytes:
    """Encode a reply as msgpack (bytes become bin, str become str)."""
    return msgpack.packb(message, use_bin_type=True)


def unpack_request(payload: bytes) -> dict[str, Any]:
    """Decode a request payload into a map that has a string ``op``."""
    try:
        request = msgpack.unpackb(payload, raw=False)
    except Exception as e:
        raise RequestError(f"the frame is not valid msgpack ({e})") from None
    if not isinstance(request, dict) or not isinstance(request.get("op"), str):
        raise RequestError("a request must be a msgpack map with a string field `op`")
    return request


def encode_array(array: np.ndarray, code: str) -> dict[str, Any]:
    """Encode ``array`` as ``{"dtype", "shape", "data"}`` with dtype ``code``."""
    array = np.ascontiguousarray(array, dtype=DTYPES[code])
    return {"dtype": code, "shape": list(array.shape), "data": array.tobytes()}


def _describe_shape(shape: tuple[int | None, ...]) -> str:
    return "[" + ", ".join("any" if d is None else str(d) for d in shape) + "]"


def array_field(
    request: dict[str, Any], name: str, code: str, shape: tuple[int | None, ...]
) -> np.ndarray:
    """Decode the array field ``name``, checking its dtype and shape.

    Args:
        request: the decoded request.
        name: the field.
        code: the required dtype code.
        shape: the required shape; ``None`` marks a dimension of any size >= 1.

    Returns:
        A read-only numpy array viewing the received bytes.
    """
    expected = f"an array of dtype {code} and shape {_describe_shape(shape)}"
    what = f"`{request['op']}`: field `{name}`"
    if name not in request:
        raise RequestError(f"`{request['op']}` needs field `{name}` ({expected})")
    value = request[name]
    if not isinstance(value, dict) or not {"dtype", "shape", "data"} <= value.keys():
        raise RequestError(f"{what} must be {expected} (a map with dtype, shape, data)")
    dtype, dims, data = value["dtype"], value["shape"], value["data"]
    if dtype != code:
        raise RequestError(f"{what} must be {expected}, got dtype {dtype!r}")
    if (
        not isinstance(dims, list)
        or len(dims) != len(shape)
        or not all(isinstance(d, int) and not isinstance(d, bool) for d in dims)
        or any(d < 1 if want is None else d != want for d, want in zip(dims, shape))
    ):
        raise RequestError(f"{what} must be {expected}, got shape {dims!r}")
    itemsize = DTYPES[code].itemsize
    if not isinstance(data, bytes) or len(data) != int(np.prod(dims)) * itemsize:
        size = len(data) if isinstance(data, bytes) else type(data).__name__
        raise RequestError(
            f"{what}: data must be {int(np.prod(dims)) * itemsize} bytes of bin, got {size}"
        )
    return np.frombuffer(data, dtype=DTYPES[code]).reshape(dims)


def field(request: dict[str, Any], name: str, kind: type, expected: str) -> Any:
    """Return ``request[name]`` if present and of Python type ``kind``.

    ``expected`` describes the value for the error message ("an int", ...). A
    bool is never accepted where an int is expected.
    """
    op = request["op"]
    if name not in request:
        raise RequestError(f"`{op}` needs field `{name}` ({expected})")
    value = request[name]
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise RequestError(f"`{op}`: field `{name}` must be {expected}, got {value!r:.60}")
    return value


def int_field(request: dict[str, Any], name: str, low: int, high: int | None = None) -> int:
    """An int field with ``low <= value`` (and ``value < high`` when given)."""
    span = f"an int >= {low}" if high is None else f"an int in [{low}, {high})"
    value = field(request, name, int, span)
    if value < low or (high is not None and value >= high):
        raise RequestError(f"`{request['op']}`: field `{name}` must be {span}, got {value}")
    return value


def choice_field(request: dict[str, Any], name: str, choices: tuple[str, ...]) -> str:
    """A string field that must be one of ``choices``."""
    expected = "one of " + ", ".join(f'"{c}"' for c in choices)
    value = field(request, name, str, expected)
    if value not in choices:
        raise RequestError(f"`{request['op']}`: field `{name}` must be {expected}, got {value!r}")
    return value
