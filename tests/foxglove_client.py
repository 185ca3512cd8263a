"""A Foxglove WebSocket client for tests (the `websockets` package, no Foxglove code).

Speaks the protocol the Foxglove SDK serves (subprotocol `foxglove.sdk.v1`; the older
`foxglove.websocket.v1` spelling is offered too): JSON control messages (serverInfo,
advertise, subscribe, getParameters/setParameters, parameterValues, status) and binary frames
(0x01 message data: subscription id u32, log time u64 [ns], payload; 0x02 time: u64 [ns]).

Protobuf payloads (foxglove.SceneUpdate, ...) are decoded with a small wire-format reader
driven by the FileDescriptorSet the server advertises as the channel schema, so field names
come from the server's own schema, not from this file.
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import time

SUBPROTOCOLS = ('foxglove.sdk.v1', 'foxglove.websocket.v1')

# --- protobuf wire format ----------------------------------------------------------------


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    shift = result = 0
    while True:
        byte = data[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7


def wire_fields(data: bytes) -> list[tuple[int, int, object]]:
    """[(field number, wire type, raw value)] of one protobuf message."""
    out, pos = [], 0
    while pos < len(data):
        key, pos = _varint(data, pos)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = _varint(data, pos)
        elif wire == 1:
            value, pos = data[pos : pos + 8], pos + 8
        elif wire == 2:
            length, pos = _varint(data, pos)
            value, pos = data[pos : pos + length], pos + length
        elif wire == 5:
            value, pos = data[pos : pos + 4], pos + 4
        else:
            raise ValueError(f'unsupported protobuf wire type {wire}')
        out.append((number, wire, value))
    return out


# FieldDescriptorProto.type values used by the Foxglove schemas.
_DOUBLE, _FLOAT, _INT64, _UINT64, _INT32, _BOOL, _STRING, _MESSAGE, _BYTES = (
    1, 2, 3, 4, 5, 8, 9, 11, 12,
)  # fmt: skip
_UINT32, _ENUM, _FIXED32, _FIXED64 = 13, 14, 7, 6


class ProtoSchema:
    """Message types of a FileDescriptorSet: {full name: {number: (name, type, type name,
    repeated)}}."""

    def __init__(self, descriptor_set: bytes):
        self.types: dict[str, dict[int, tuple]] = {}
        for number, _, file_bytes in wire_fields(descriptor_set):
            if number != 1:
                continue
            package = ''
            messages = []
            for fnum, _, value in wire_fields(file_bytes):
                if fnum == 2:
                    package = value.decode()
                elif fnum == 4:
                    messages.append(value)
            for message in messages:
                self._add(package, message)

    def _add(self, scope: str, message: bytes):
        name, fields, nested = '', {}, []
        for number, _, value in wire_fields(message):
            if number == 1:
                name = value.decode()
            elif number == 2:
                f = dict((n, v) for n, _, v in wire_fields(value) if n in (1, 3, 4, 5, 6))
                fields[f[3]] = (
                    f[1].decode(),
                    f.get(5, 0),
                    f.get(6, b'').decode().lstrip('.'),
                    f.get(4) == 3,
                )
            elif number == 3:
                nested.append(value)
        full = f'{scope}.{name}' if scope else name
        self.types[full] = fields
        for n in nested:
            self._add(full, n)

    def decode(self, type_name: str, data: bytes) -> dict:
        """A message as a dict (repeated fields as lists, unset scalars absent)."""
        fields = self.types[type_name]
        out: dict = {}
        for number, wire, raw in wire_fields(data):
            if number not in fields:
                continue
            name, ftype, tname, repeated = fields[number]
            values = [raw]
            if wire == 2 and ftype in (_DOUBLE, _FLOAT, _INT32, _INT64, _UINT32, _UINT64, _BOOL,
                                       _ENUM, _FIXED32, _FIXED64):  # fmt: skip
                values = _packed(raw, ftype)
            decoded = [self._scalar(v, ftype, tname) for v in values]
            if repeated:
                out.setdefault(name, []).extend(decoded)
            else:
                out[name] = decoded[-1]
        return out

    def _scalar(self, raw, ftype, tname):
        if ftype == _DOUBLE:
            return raw if isinstance(raw, float) else struct.unpack('<d', raw)[0]
        if ftype == _FLOAT:
            return raw if isinstance(raw, float) else struct.unpack('<f', raw)[0]
        if ftype == _STRING:
            return raw.decode()
        if ftype == _BYTES:
            return bytes(raw)
        if ftype == _MESSAGE:
            return self.decode(tname, raw)
        if ftype == _BOOL:
            return bool(raw)
        if ftype == _FIXED32 and isinstance(raw, bytes):
            return struct.unpack('<I', raw)[0]
        if ftype == _FIXED64 and isinstance(raw, bytes):
            return struct.unpack('<Q', raw)[0]
        return raw


def _packed(raw: bytes, ftype: int) -> list:
    if ftype == _DOUBLE:
        return list(struct.unpack(f'<{len(raw) // 8}d', raw))
    if ftype == _FLOAT:
        return list(struct.unpack(f'<{len(raw) // 4}f', raw))
    values, pos = [], 0
    while pos < len(raw):
        value, pos = _varint(raw, pos)
        values.append(value)
    return values


# --- the client ----------------------------------------------------------------------------


class FoxgloveClient:
    """One connection; `await client.connect(url)`, then the helpers below."""

    def __init__(self):
        self.ws = None
        self.server_info = None
        self.channels: dict[int, dict] = {}  # channel id -> advertised channel
        self.subscriptions: dict[int, int] = {}  # subscription id -> channel id
        self.messages: dict[str, list[tuple[int, bytes]]] = {}  # topic -> [(log ns, data)]
        self.times: list[int] = []
        self.parameters: dict[str, object] = {}
        self.statuses: list[dict] = []
        self.subprotocol = None

    async def connect(self, url: str, timeout: float = 30.0):
        import websockets

        end = time.monotonic() + timeout
        while True:
            try:
                self.ws = await websockets.connect(
                    url, subprotocols=list(SUBPROTOCOLS), max_size=None
                )
                break
            except OSError:
                if time.monotonic() > end:
                    raise
                await asyncio.sleep(0.2)
        self.subprotocol = self.ws.subprotocol
        return self

    async def close(self):
        if self.ws is not None:
            await self.ws.close()

    async def send(self, message: dict):
        await self.ws.send(json.dumps(message))

    async def receive_for(self, seconds: float, until=None):
        """Handle incoming messages for `seconds` (or until until() is true)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if until is not None and until():
                return True
            try:
                raw = await asyncio.wait_for(self.ws.recv(), max(0.01, end - time.monotonic()))
            except TimeoutError:
                break
            self._handle(raw)
        return until() if until is not None else True

    def _handle(self, raw):
        if isinstance(raw, bytes):
            opcode = raw[0]
            if opcode == 0x01:
                sub_id, log_time = struct.unpack_from('<IQ', raw, 1)
                channel = self.channels.get(self.subscriptions.get(sub_id))
                if channel is not None:
                    self.messages.setdefault(channel['topic'], []).append((log_time, raw[13:]))
            elif opcode == 0x02:
                self.times.append(struct.unpack_from('<Q', raw, 1)[0])
            return
        message = json.loads(raw)
        op = message.get('op')
        if op == 'serverInfo':
            self.server_info = message
        elif op == 'advertise':
            for channel in message['channels']:
                self.channels[channel['id']] = channel
        elif op == 'unadvertise':
            for cid in message['channelIds']:
                self.channels.pop(cid, None)
        elif op == 'parameterValues':
            for p in message['parameters']:
                self.parameters[p['name']] = p.get('value')
        elif op == 'status':
            self.statuses.append(message)

    def channel(self, topic: str) -> dict | None:
        return next((c for c in self.channels.values() if c['topic'] == topic), None)

    async def subscribe(self, *topics: str):
        subs = []
        for topic in topics:
            channel = self.channel(topic)
            if channel is None:
                raise KeyError(f'{topic} not advertised (have {self.topics()})')
            sub_id = len(self.subscriptions) + 1
            self.subscriptions[sub_id] = channel['id']
            subs.append({'id': sub_id, 'channelId': channel['id']})
        await self.send({'op': 'subscribe', 'subscriptions': subs})

    def topics(self) -> list[str]:
        return sorted(c['topic'] for c in self.channels.values())

    async def subscribe_all_once_flowing(
        self, topic: str, advertised_within: float, first_within: float
    ) -> int:
        """Wait for ``topic`` to be advertised, subscribe to every channel, wait for the
        first ``topic`` message (the run has started) [s]; returns how many have come."""
        await self.receive_for(advertised_within, until=lambda: self.channel(topic))
        await self.subscribe(*self.topics())
        await self.receive_for(first_within, until=lambda: self.messages.get(topic))
        return len(self.messages[topic])

    def schema(self, topic: str) -> ProtoSchema:
        channel = self.channel(topic)
        assert channel['encoding'] == 'protobuf', channel
        return ProtoSchema(base64.b64decode(channel['schema']))

    def decoded(self, topic: str) -> list[tuple[int, object]]:
        """[(log time ns, message)] of a topic: protobuf as dicts, JSON parsed."""
        channel = self.channel(topic)
        items = self.messages.get(topic, [])
        if channel['encoding'] == 'json':
            return [(t, json.loads(d)) for t, d in items]
        schema = self.schema(topic)
        return [(t, schema.decode(channel['schemaName'], d)) for t, d in items]

    async def get_parameters(self, names, request_id='get'):
        await self.send({'op': 'getParameters', 'parameterNames': list(names), 'id': request_id})

    async def set_parameters(self, values: dict, request_id='set'):
        await self.send(
            {
                'op': 'setParameters',
                'parameters': [{'name': k, 'value': v} for k, v in values.items()],
                'id': request_id,
            }
        )
