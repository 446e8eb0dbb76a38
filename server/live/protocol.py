"""The subset of the ``foxglove.websocket.v1`` protocol the live bridge speaks (pure functions).

Server to client: ``serverInfo`` and ``advertise`` (JSON text) on connect, ``status`` (JSON
text) for a request it refuses, ``messageData`` (binary) for each message on a subscribed
channel. Client to server: ``subscribe`` and ``unsubscribe``. Everything else a client may
send (client publishing, parameters, services) is answered with a ``status`` warning, as the
protocol asks of a server without that capability.

The binary ``messageData`` frame: opcode ``0x01`` (uint8), the client's subscription id
(uint32, little-endian), the log time in ns (uint64, little-endian), then the payload (here
JSON, the channel's ``encoding``). Reference: github.com/foxglove/ws-protocol, docs/spec.md.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from typing import Any

#: The subprotocol names accepted, preferred first. ``foxglove.sdk.v1`` is what the Foxglove SDK's
#: own server (foxglove-sdk 0.30) negotiates; its advertise/subscribe/messageData are the same.
SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")
#: ``status`` levels of the protocol
INFO, WARNING, ERROR = 0, 1, 2
#: Largest id the protocol's uint32 fields hold
MAX_ID = 2**32 - 1


@dataclass(frozen=True)
class Channel:
    """One advertised channel: ``id`` (the server's), ``topic``, JSON ``schema`` (jsonschema)."""

    id: int
    topic: str
    schema_name: str
    schema: str
    encoding: str = "json"
    schema_encoding: str = "jsonschema"

    def advertisement(self) -> dict[str, Any]:
        return {"id": self.id, "topic": self.topic, "encoding": self.encoding, "schemaName": self.schema_name,
                "schema": self.schema, "schemaEncoding": self.schema_encoding}


def server_info(*, name: str, session_id: str, metadata: dict[str, str]) -> str:
    """The first message after the handshake: no optional capabilities (read-only telemetry)."""
    return json.dumps({"op": "serverInfo", "name": name, "capabilities": [], "supportedEncodings": [],
                       "metadata": metadata, "sessionId": session_id})


def advertise(channels: list[Channel]) -> str:
    return json.dumps({"op": "advertise", "channels": [c.advertisement() for c in channels]})


def status(level: int, message: str) -> str:
    return json.dumps({"op": "status", "level": level, "message": message})


def message_data(subscription_id: int, log_time_ns: int, payload: bytes) -> bytes:
    """A binary ``messageData`` frame (``log_time_ns`` clipped at 0: uint64)."""
    return _HEADER.pack(MESSAGE_DATA, subscription_id, max(0, log_time_ns)) + payload


def parse_message_data(frame: bytes) -> tuple[int, int, bytes]:
    """``(subscription_id, log_time_ns, payload)`` of a ``messageData`` frame (for clients and tests)."""
    if len(frame) < _HEADER.size or frame[0] != MESSAGE_DATA:
        raise ValueError(f"not a messageData frame: {frame[:13]!r}")
    _, sub_id, ns = _HEADER.unpack_from(frame)
    return sub_id, ns, bytes(frame[_HEADER.size:])


@dataclass(frozen=True)
class Subscribe:
    subscriptions: tuple[tuple[int, int], ...]  # (subscription id, channel id)


@dataclass(frozen=True)
class Unsubscribe:
    subscription_ids: tuple[int, ...]


def _ids(items: Any, what: str) -> list[int]:
    if not isinstance(items, list):
        raise ValueError(f"{what} must be a list")
    for item in items:
        if isinstance(item, bool) or not isinstance(item, int) or not 0 <= item <= MAX_ID:
            raise ValueError(f"{what}: every id must be an integer in [0, {MAX_ID}], got {item!r}")
    return items


def parse_client_message(text: str) -> Subscribe | Unsubscribe:
    """A client's JSON message; ValueError naming what is wrong (or unsupported) otherwise."""
    try:
        msg = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not JSON: {exc}") from None
    op = msg.get("op") if isinstance(msg, dict) else None
    if op == "subscribe":
        subs = msg.get("subscriptions")
        if not isinstance(subs, list) or not all(isinstance(s, dict) for s in subs):
            raise ValueError("subscribe: subscriptions must be a list of {id, channelId}")
        sub_ids = _ids([s.get("id") for s in subs], "subscribe: id")
        chan_ids = _ids([s.get("channelId") for s in subs], "subscribe: channelId")
        return Subscribe(tuple(zip(sub_ids, chan_ids, strict=True)))
    if op == "unsubscribe":
        return Unsubscribe(tuple(_ids(msg.get("subscriptionIds"), "unsubscribe: subscriptionIds")))
    raise ValueError(f"operation {str(op)[:40]!r} is not supported by this server: it only publishes "
                     "(subscribe and unsubscribe)")
