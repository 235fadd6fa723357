"""A login in front of a Foxglove WebSocket server: a client without the token gets nothing (issue 19).

The foxglove-sdk server has no authentication of its own, so it listens on a loopback port nobody
else is told, and this gate listens where Foxglove connects. For each connection the gate reads the
HTTP upgrade request and looks for the token, in the URL (`ws://rover:8765/?token=T`, which the
Foxglove app's "Open connection" dialog takes as it is) or in an `Authorization: Bearer T` header.
Wrong or missing: `401 Unauthorized` and the connection closes before a byte of the server's is
sent (counted). Right: the request goes on to the server unchanged and the bytes flow both ways,
untouched. With a certificate and key (`rowpilot secrets --certs`) the gate speaks TLS (wss://), so
the token does not cross the Wi-Fi in clear text.
"""
from __future__ import annotations

import hmac
import socket
import ssl
import threading
import urllib.parse

MAX_HEAD = 16384


def token_of(head: bytes) -> str | None:
    """The token in an HTTP request head: `?token=` in the request line, or `Authorization: Bearer`."""
    lines = head.decode("latin-1").split("\r\n")
    parts = lines[0].split(" ")
    if len(parts) >= 2:
        query = urllib.parse.urlsplit(parts[1]).query
        found = urllib.parse.parse_qs(query).get("token")
        if found:
            return found[0]
    for line in lines[1:]:
        name, _, value = line.partition(":")
        if name.strip().lower() == "authorization":
            scheme, _, cred = value.strip().partition(" ")
            if scheme.lower() == "bearer" and cred:
                return cred.strip()
    return None


class Gate:
    """Listens on (host, port); lets through to (127.0.0.1, upstream_port) the clients with `token`."""

    def __init__(self, host: str, port: int, upstream_port: int, token: str | None,
                 tls_cert: str | None = None, tls_key: str | None = None, log=None):
        self.upstream_port, self.token, self.log = upstream_port, token, log
        self.refused = 0
        self.admitted = 0
        self._ctx = None
        if tls_cert and tls_key:
            self._ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
            self._ctx.load_cert_chain(tls_cert, tls_key)
        self._sock = socket.create_server((host, port), reuse_port=False)
        self.port = self._sock.getsockname()[1]
        self._closed = False
        threading.Thread(target=self._accept, name="live-gate", daemon=True).start()

    def _accept(self) -> None:
        while not self._closed:
            try:
                conn, _ = self._sock.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        try:
            conn.settimeout(5.0)
            if self._ctx is not None:
                conn = self._ctx.wrap_socket(conn, server_side=True)
            head = b""
            while b"\r\n\r\n" not in head and len(head) < MAX_HEAD:
                chunk = conn.recv(4096)
                if not chunk:
                    conn.close()
                    return
                head += chunk
            got = token_of(head.partition(b"\r\n\r\n")[0])
            if self.token is not None and (got is None or not hmac.compare_digest(got, self.token)):
                self.refused += 1
                if self.log is not None:
                    self.log.warning("live: refused a Foxglove client without the token (%d so far)", self.refused)
                conn.sendall(b"HTTP/1.1 401 Unauthorized\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")
                conn.close()
                return
            up = socket.create_connection(("127.0.0.1", self.upstream_port), timeout=5.0)
            up.sendall(head)
            conn.settimeout(None)
            up.settimeout(None)
            self.admitted += 1
        except (OSError, ssl.SSLError):
            conn.close()
            return
        threading.Thread(target=_pump, args=(up, conn), daemon=True).start()
        _pump(conn, up)

    def close(self) -> None:
        self._closed = True
        self._sock.close()


def _pump(src: socket.socket, dst: socket.socket) -> None:
    try:
        while True:
            data = src.recv(65536)
            if not data:
                break
            dst.sendall(data)
    except OSError:
        pass
    finally:
        for s in (src, dst):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()
