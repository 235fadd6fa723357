"""A small Foxglove WebSocket protocol client for the tests (RFC 6455 framing over a plain socket).

Enough to do what Foxglove does first: handshake with the subprotocol, read serverInfo and the
advertised channels, subscribe, and receive messageData frames (opcode 0x01: subscription id u32,
log time u64, payload).
"""
from __future__ import annotations

import base64
import json
import os
import socket
import struct
import time


class FoxgloveClient:
    def __init__(self, host: str, port: int, timeout_s: float = 10.0):
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: foxglove.sdk.v1, foxglove.websocket.v1\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError(f"closed during the handshake: {head!r}")
            head += chunk
        head, _, self._buf = head.partition(b"\r\n\r\n")
        self.handshake = head.decode(errors="replace")
        if " 101 " not in self.handshake.split("\r\n")[0]:
            raise ConnectionError(self.handshake)
        self.channels: dict[int, dict] = {}
        self.server_info: dict | None = None
        self.messages: dict[int, list[tuple[int, bytes]]] = {}  # channel id -> [(log_time, payload)]
        self._subs: dict[int, int] = {}  # subscription id -> channel id

    def _recv_exact(self, n: int) -> bytes:
        while len(self._buf) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("closed")
            self._buf += chunk
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def _frame(self) -> tuple[int, bytes]:
        b0, b1 = self._recv_exact(2)
        op, n = b0 & 0x0F, b1 & 0x7F
        if n == 126:
            (n,) = struct.unpack(">H", self._recv_exact(2))
        elif n == 127:
            (n,) = struct.unpack(">Q", self._recv_exact(8))
        mask = self._recv_exact(4) if b1 & 0x80 else None
        data = self._recv_exact(n)
        if mask:
            data = bytes(c ^ mask[i % 4] for i, c in enumerate(data))
        return op, data

    def send_json(self, obj: dict) -> None:
        data = json.dumps(obj).encode()
        mask = os.urandom(4)
        n = len(data)
        head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n))
        self.sock.sendall(head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(data)))

    def pump(self, until, timeout_s: float = 10.0) -> bool:
        """Read frames until until(self) is true or the deadline passes."""
        end = time.monotonic() + timeout_s
        while not until(self):
            left = end - time.monotonic()
            if left <= 0:
                return False
            self.sock.settimeout(left)
            try:
                op, data = self._frame()
            except socket.timeout:
                return False
            if op == 0x1:
                msg = json.loads(data)
                if msg.get("op") == "serverInfo":
                    self.server_info = msg
                elif msg.get("op") == "advertise":
                    for ch in msg["channels"]:
                        self.channels[ch["id"]] = ch
                elif msg.get("op") == "unadvertise":
                    for cid in msg["channelIds"]:
                        self.channels.pop(cid, None)
            elif op == 0x2 and data and data[0] == 0x01:
                sub_id, log_time = struct.unpack("<IQ", data[1:13])
                cid = self._subs.get(sub_id)
                if cid is not None:
                    self.messages.setdefault(cid, []).append((log_time, data[13:]))
            elif op == 0x8:
                raise ConnectionError("server closed the connection")
        return True

    def topic(self, name: str) -> dict | None:
        return next((c for c in self.channels.values() if c["topic"] == name), None)

    def subscribe_all(self) -> None:
        subs = []
        for i, cid in enumerate(sorted(self.channels), start=len(self._subs) + 1):
            if cid in self._subs.values():
                continue
            self._subs[i] = cid
            subs.append({"id": i, "channelId": cid})
        if subs:
            self.send_json({"op": "subscribe", "subscriptions": subs})

    def received(self, name: str) -> list[tuple[int, bytes]]:
        ch = self.topic(name)
        return self.messages.get(ch["id"], []) if ch else []

    def close(self) -> None:
        try:
            self.sock.sendall(bytes([0x88, 0x80]) + os.urandom(4))  # a masked close frame, no payload
            self.sock.close()
        except OSError:
            pass
