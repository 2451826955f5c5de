"""The policy server's message format: JSON header + raw arrays, length-prefixed. Never pickle.

    frame  = b"U2R1" | u32 length (big-endian) | u32 header length | header | body
    header = UTF-8 JSON object: {"type": ..., other fields..., "arrays": [{"name", "dtype", "shape"}, ...]}
    body   = the arrays' bytes, C order, little-endian, concatenated in header order

`length` counts everything after itself. dtypes: uint8, bool, int64, float32, float64. A frame
over the receiver's limit is refused before it is read. Limits that hold whatever that limit is:
a header of at most 64 KiB, nested at most 8 deep, integers of at most 18 digits, no NaN or
Infinity in it, at most 16 arrays of at most 8 dimensions; sizes are computed without overflow.
"""

from __future__ import annotations

import json
import math
import socket
import struct

import numpy as np

MAGIC = b"U2R1"
DTYPES = {"uint8": np.uint8, "bool": np.bool_, "int64": np.int64, "float32": np.float32, "float64": np.float64}
DEFAULT_MAX_BYTES = 32 * 2**20
MAX_HEADER_BYTES = 64 * 2**10
MAX_DEPTH = 8
MAX_INT_DIGITS = 18
MAX_ARRAYS = 16
MAX_DIMS = 8


class MessageError(ValueError):
    """A frame that does not follow the format; `fatal` when the stream cannot be resynchronised."""

    def __init__(self, message: str, fatal: bool = False):
        super().__init__(message)
        self.fatal = fatal


def encode(kind: str, arrays: dict[str, np.ndarray] | None = None, **fields) -> bytes:
    specs, blobs = [], []
    for name, value in (arrays or {}).items():
        a = np.ascontiguousarray(value)
        dtype = a.dtype.name
        if dtype not in DTYPES:
            raise TypeError(f"array {name!r}: dtype {dtype} is not in the wire format ({', '.join(DTYPES)})")
        specs.append({"name": name, "dtype": dtype, "shape": list(a.shape)})
        blobs.append(a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes())
    header = json.dumps({"type": kind, **fields, "arrays": specs}).encode()
    payload = struct.pack(">I", len(header)) + header + b"".join(blobs)
    return MAGIC + struct.pack(">I", len(payload)) + payload


def _small_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise MessageError(f"an integer of {len(text)} digits in the header (at most {MAX_INT_DIGITS})")
    return int(text)


def _no_constant(name: str):
    raise MessageError(f"{name} in the header: JSON numbers must be finite")


def _depth(value, level: int = 1) -> int:
    if level > MAX_DEPTH:
        return level
    children = value.values() if isinstance(value, dict) else value if isinstance(value, list) else ()
    return max((_depth(c, level + 1) for c in children), default=level)


def _parse_header(raw: bytes) -> dict:
    try:
        header = json.loads(raw.decode("utf-8"), parse_int=_small_int, parse_constant=_no_constant)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise MessageError(f"header is not UTF-8 JSON: {e}") from None
    except RecursionError:
        raise MessageError(f"header nested deeper than {MAX_DEPTH} levels") from None
    if not isinstance(header, dict) or not isinstance(header.get("type"), str):
        raise MessageError("header must be a JSON object with a string 'type'")
    if _depth(header) > MAX_DEPTH:
        raise MessageError(f"header nested deeper than {MAX_DEPTH} levels")
    return header


def _array_spec(spec) -> tuple[str, type, tuple[int, ...]]:
    try:
        name, dtype, shape = spec["name"], DTYPES[spec["dtype"]], spec["shape"]
    except (KeyError, TypeError):
        raise MessageError(f"array spec {str(spec)[:200]}: needs name, dtype (one of {', '.join(DTYPES)}) and shape") from None
    if not isinstance(name, str) or not isinstance(shape, list) or len(shape) > MAX_DIMS \
            or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in shape):
        raise MessageError(f"array {str(name)[:100]!r}: the shape must be a list of at most {MAX_DIMS} sizes ≥ 0")
    return name, dtype, tuple(shape)


def decode(payload: bytes) -> tuple[dict, dict[str, np.ndarray]]:
    """(header, arrays) of a frame's payload; MessageError (not fatal) on anything malformed."""
    if len(payload) < 4:
        raise MessageError("frame shorter than its header length field")
    (n,) = struct.unpack(">I", payload[:4])
    if n > MAX_HEADER_BYTES:
        raise MessageError(f"header of {n} bytes (at most {MAX_HEADER_BYTES})")
    if n > len(payload) - 4:
        raise MessageError(f"header length {n} runs past the frame ({len(payload) - 4} bytes)")
    header = _parse_header(payload[4:4 + n])
    specs = header.get("arrays", [])
    if not isinstance(specs, list):
        raise MessageError("'arrays' must be a list")
    if len(specs) > MAX_ARRAYS:
        raise MessageError(f"{len(specs)} arrays in one message (at most {MAX_ARRAYS})")
    arrays, offset, body = {}, 0, memoryview(payload)[4 + n:]
    for spec in specs:
        name, dtype, shape = _array_spec(spec)
        size = math.prod(shape) * np.dtype(dtype).itemsize  # Python integers: no wrap-around
        if offset + size > len(body):
            raise MessageError(f"array {name!r} ({size} bytes) runs past the frame")
        arrays[name] = np.frombuffer(body[offset:offset + size], dtype=np.dtype(dtype).newbyteorder("<")
                                     ).reshape(shape).astype(dtype)
        offset += size
    if offset != len(body):
        raise MessageError(f"{len(body) - offset} bytes after the last array")
    return header, arrays


def _read_exactly(sock: socket.socket, n: int) -> bytes | None:
    chunks, got = [], 0
    while got < n:
        part = sock.recv(min(n - got, 1 << 20))
        if not part:
            return None
        chunks.append(part)
        got += len(part)
    return b"".join(chunks)


def receive(sock: socket.socket, max_bytes: int = DEFAULT_MAX_BYTES) -> tuple[dict, dict[str, np.ndarray]] | None:
    """The next message, None when the peer closed; MessageError(fatal=True) when the stream is lost."""
    head = _read_exactly(sock, 8)
    if head is None:
        return None
    if head[:4] != MAGIC:
        raise MessageError(f"not a umi2robot frame (starts with {head[:4]!r}, expected {MAGIC!r})", fatal=True)
    (length,) = struct.unpack(">I", head[4:])
    if length > max_bytes:
        raise MessageError(f"message of {length} bytes exceeds the limit of {max_bytes}", fatal=True)
    payload = _read_exactly(sock, length)
    if payload is None:
        raise MessageError("connection closed in the middle of a message", fatal=True)
    return decode(payload)
