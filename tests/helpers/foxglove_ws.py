"""A minimal Foxglove WebSocket client written to the published protocol (RFC 6455 framing over a
raw socket, subprotocol ``foxglove.sdk.v1``): handshake, the server's JSON ops (serverInfo,
advertise, unadvertise, status), ``subscribe`` and the binary message-data frames (opcode 0x01:
uint32 subscription id, uint64 log time [ns], payload).  Independent of foxglove-sdk and of the
product's code, so that a test of the live view checks the server from outside."""
from __future__ import annotations

import base64
import json
import os
import socket
import struct
import time
from dataclasses import dataclass, field
from typing import Any, Optional

SUBPROTOCOL = 'foxglove.sdk.v1'
OP_MESSAGE_DATA = 0x01


@dataclass
class Received:
    subscription: int
    log_time_ns: int
    payload: bytes


@dataclass
class FoxgloveClient:
    host: str
    port: int
    rcvbuf: Optional[int] = None          # SO_RCVBUF before connecting (a small one makes a slow client)
    sock: socket.socket = field(init=False)
    channels: dict[int, dict] = field(default_factory=dict)      # channel id -> advertised channel
    subscriptions: dict[int, int] = field(default_factory=dict)  # subscription id -> channel id
    server_info: Optional[dict] = None
    _buf: bytes = b''

    def connect(self, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            try:
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                if self.rcvbuf is not None:
                    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.rcvbuf)
                s.settimeout(timeout)
                s.connect((self.host, self.port))
                break
            except OSError:
                s.close()
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        self.sock = s
        key = base64.b64encode(os.urandom(16)).decode()
        s.sendall((f'GET / HTTP/1.1\r\nHost: {self.host}:{self.port}\r\nUpgrade: websocket\r\n'
                   f'Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n'
                   f'Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n').encode())
        while b'\r\n\r\n' not in self._buf:
            chunk = s.recv(4096)
            if not chunk:
                raise ConnectionError('server closed during the handshake')
            self._buf += chunk
        head, self._buf = self._buf.split(b'\r\n\r\n', 1)
        lines = head.decode().split('\r\n')
        assert lines[0].split()[1] == '101', lines[0]
        headers = {k.strip().lower(): v.strip() for k, v in (l.split(':', 1) for l in lines[1:])}
        assert headers.get('sec-websocket-protocol') == SUBPROTOCOL, headers

    # -- RFC 6455 frames ----------------------------------------------------------------------
    def _read(self, n: int) -> bytes:
        while len(self._buf) < n:
            chunk = self.sock.recv(max(65536, n - len(self._buf)))
            if not chunk:
                raise ConnectionError('server closed the connection')
            self._buf += chunk
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def _frame(self) -> tuple[int, bytes]:
        """One whole message (continuation frames joined): (opcode, payload)."""
        opcode, data = None, b''
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack('>H', self._read(2))[0]
            elif n == 127:
                n = struct.unpack('>Q', self._read(8))[0]
            mask = self._read(4) if b1 & 0x80 else None
            payload = self._read(n)
            if mask:
                payload = bytes(c ^ mask[i % 4] for i, c in enumerate(payload))
            op = b0 & 0x0F
            if op == 0x9:                      # ping -> pong
                self._send(0xA, payload)
                continue
            if op >= 0x8:
                if op == 0x8:
                    raise ConnectionError('server sent close')
                continue
            if op != 0:
                opcode = op
            data += payload
            if b0 & 0x80:
                return opcode, data

    def _send(self, opcode: int, payload: bytes) -> None:
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x80 | opcode])
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 1 << 16:
            head += bytes([0x80 | 126]) + struct.pack('>H', n)
        else:
            head += bytes([0x80 | 127]) + struct.pack('>Q', n)
        self.sock.sendall(head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(payload)))

    def send_json(self, obj: dict) -> None:
        self._send(0x1, json.dumps(obj).encode())

    # -- protocol -------------------------------------------------------------------------------
    def poll(self) -> Optional[Received]:
        """Read one message: JSON ops update the client's state (None returned), message data is
        returned."""
        opcode, data = self._frame()
        if opcode == 0x1:
            op = json.loads(data)
            if op['op'] == 'serverInfo':
                self.server_info = op
            elif op['op'] == 'advertise':
                for ch in op['channels']:
                    self.channels[ch['id']] = ch
            elif op['op'] == 'unadvertise':
                for cid in op['channelIds']:
                    self.channels.pop(cid, None)
            return None
        assert data[0] == OP_MESSAGE_DATA, data[:1]
        sub, t = struct.unpack_from('<IQ', data, 1)
        return Received(sub, t, data[13:])

    def channel(self, topic: str) -> Optional[dict]:
        return next((c for c in self.channels.values() if c['topic'] == topic), None)

    def wait_channels(self, topics: list[str], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while any(self.channel(t) is None for t in topics):
            if time.monotonic() > deadline:
                raise TimeoutError(f'not advertised: {[t for t in topics if self.channel(t) is None]}; '
                                   f'have {sorted(c["topic"] for c in self.channels.values())}')
            self.poll()

    def subscribe(self, topics: list[str]) -> dict[str, int]:
        subs = []
        for t in topics:
            sid = len(self.subscriptions) + 1
            self.subscriptions[sid] = self.channel(t)['id']
            subs.append({'id': sid, 'channelId': self.channel(t)['id']})
        self.send_json({'op': 'subscribe', 'subscriptions': subs})
        return {t: s['id'] for t, s in zip(topics, subs)}

    def topic_of(self, subscription: int) -> str:
        return self.channels[self.subscriptions[subscription]]['topic']

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


def schema_bytes(channel: dict) -> bytes:
    """The advertised schema as bytes (binary schema encodings are base64 in the JSON advertise)."""
    if channel.get('schemaEncoding') in ('protobuf', 'flatbuffer'):
        return base64.b64decode(channel['schema'])
    return channel['schema'].encode()




def ros2msg_typestore(name: str, text: str) -> Any:
    """A rosbags typestore holding only what a ``ros2msg`` schema advertises: the type's fields,
    then each dependency after a line of 80 '=' and ``MSG: pkg/Type``."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    def full(n: str) -> str:
        parts = n.strip().split('/')
        return n.strip() if len(parts) == 3 else f'{parts[0]}/msg/{parts[-1]}'

    ts, types = get_typestore(Stores.EMPTY), {}
    blocks = text.split('\n' + '=' * 80 + '\n')
    types.update(get_types_from_msg(blocks[0], full(name)))
    for block in blocks[1:]:
        head, _, body = block.partition('\n')
        assert head.startswith('MSG: '), head
        types.update(get_types_from_msg(body, full(head[5:])))
    ts.register(types)
    return ts
