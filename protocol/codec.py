"""MessagePack codec: the only module that touches bytes on the wire.

``encode`` and ``decode`` mirror each other.  ``decode`` validates types,
ranges and the schema version; whatever is wrong with a payload, it raises
``CodecError`` and nothing else.
"""

from __future__ import annotations

from functools import cache
from typing import Any, TypeVar

import msgspec

from protocol.messages import AnyMessage, Message

M = TypeVar("M", bound=Message)

_encoder = msgspec.msgpack.Encoder()


class CodecError(ValueError):
    """A payload that is not a valid message of the expected type."""


def encode(message: Message) -> bytes:
    """Encode a message to MessagePack bytes."""
    return _encoder.encode(message)


@cache
def _decoder(kind: Any) -> msgspec.msgpack.Decoder[Any]:
    return msgspec.msgpack.Decoder(kind)


def decode(payload: bytes, kind: type[M]) -> M:
    """Decode ``payload`` as a ``kind``; raise CodecError if it is not one."""
    try:
        result: M = _decoder(kind).decode(payload)
    except (msgspec.DecodeError, TypeError, ValueError, OverflowError) as error:
        raise CodecError(f"malformed {kind.__name__} payload: {error}") from None
    return result


def decode_any(payload: bytes) -> AnyMessage:
    """Decode a payload of any message type (the tag tells which)."""
    try:
        result: AnyMessage = _decoder(AnyMessage).decode(payload)
    except (msgspec.DecodeError, TypeError, ValueError, OverflowError) as error:
        raise CodecError(f"malformed payload: {error}") from None
    return result


def to_builtins(message: Message) -> dict[str, Any]:
    """A message as plain JSON-compatible data (what the recorder writes)."""
    data: dict[str, Any] = msgspec.to_builtins(message)
    return data
