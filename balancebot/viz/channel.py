"""The pipe to meshcat's server: a started or reached server, and pipelined commands.

meshcat's server runs in a subprocess (started here, or reached at ``zmq_url``) and keeps the
scene whether or not a browser is attached. Commands are pipelined on a local socket (sent
without waiting for the replies, ≈ 15 µs each; meshcat's own client waits ≈ 0.2 ms per
command); a server that leaves them unanswered for ``timeout_s`` is a :class:`ViewerError`.
"""

from __future__ import annotations

import contextlib
import io
import struct
import time
from typing import Any

import numpy as np

from balancebot.core.errors import BalancebotError


class ViewerError(BalancebotError):
    """The meshcat viewer cannot start or reach its server."""


# msgpack of meshcat's set_transform: a map of type, path and the matrix as 16 float64 (0xCB
# each), column-major.
_MATRIX = struct.Struct(">" + "Bd" * 16)
_FLOAT64 = 0xCB


def _msgpack_str(text: str) -> bytes:
    data = text.encode()
    n = len(data)
    if n < 32:
        return bytes([0xA0 | n]) + data
    return (bytes([0xD9, n]) if n < 256 else b"\xda" + n.to_bytes(2, "big")) + data


def set_transform_head(path: str) -> bytes:
    """The bytes of a ``set_transform`` command of ``path`` before its 16 matrix cells."""
    head = b"\x83" + _msgpack_str("type") + _msgpack_str("set_transform") + _msgpack_str("path")
    return head + _msgpack_str(path) + _msgpack_str("matrix") + b"\xdc\x00\x10"


def pack_set_transform(path: str, T: np.ndarray, head: bytes | None = None) -> bytes:
    """The msgpack bytes meshcat sends for ``set_transform`` of ``path`` to the 4×4 ``T``
    (``head``: :func:`set_transform_head` of ``path``, when kept), in a few µs (the generic
    packer takes ≈ 50 µs)."""
    return pack_columns(path, np.asarray(T, dtype=float).T.ravel().tolist(), head)


def pack_columns(path: str, columns: list[float], head: bytes | None = None) -> bytes:
    """:func:`pack_set_transform` of the 4×4 given as its 16 cells column by column."""
    cells: list[float] = [_FLOAT64] * 32
    cells[1::2] = columns
    return (head or set_transform_head(path)) + _MATRIX.pack(*cells)


class Channel:
    """Pipelined commands to the meshcat server: a DEALER socket speaks to the server's REP
    socket, so a send does not wait for its reply; :meth:`drain` collects the replies."""

    def __init__(self, zmq_url: str, timeout_s: float):
        import umsgpack
        import zmq

        self._zmq, self._pack = zmq, umsgpack.packb
        self.timeout_s = timeout_s
        self.socket: zmq.Socket[bytes] = zmq.Context.instance().socket(zmq.DEALER)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.socket.connect(zmq_url)
        # Plain int flags and the backend's bound methods: the sugar's enum arithmetic and
        # checks cost more than the send itself.
        self._raw_send = zmq.backend.Socket.send.__get__(self.socket)
        self._raw_recv = zmq.backend.Socket.recv.__get__(self.socket)
        self._more, self._last = int(zmq.SNDMORE | zmq.NOBLOCK), int(zmq.NOBLOCK)
        self._heads: dict[str, tuple[bytes, bytes]] = {}  # path → its bytes, set_transform head
        self.outstanding = 0  # commands sent and not answered yet
        self._progress_s = time.perf_counter()  # when the last reply came, or waiting began

    def _send(self, kind: bytes, path: str | bytes, data: bytes) -> None:
        if not self.outstanding:
            self._progress_s = time.perf_counter()
        send, more = self._raw_send, self._more  # four frames: envelope, type, path, data
        try:
            send(b"", more)
            send(kind, more)
            send(path if isinstance(path, bytes) else path.encode(), more)
            send(data, self._last)
        except self._zmq.Again:
            raise ViewerError("the meshcat server does not take commands any more") from None
        self.outstanding += 1

    def set_object(self, path: str, geometry: Any, material: Any = None) -> None:
        from meshcat.commands import SetObject

        command = SetObject(geometry, material).lower()
        command["path"] = path
        self._send(b"set_object", path, self._pack(command))

    def set_transform(self, path: str, T: np.ndarray) -> None:
        self.set_columns(path, np.asarray(T, dtype=float).T.ravel().tolist())

    def set_columns(self, path: str, columns: list[float]) -> None:
        """``set_transform`` of the 4×4 given as its 16 cells column by column."""
        heads = self._heads.get(path)
        if heads is None:
            heads = self._heads[path] = (path.encode(), set_transform_head(path))
        self._send(b"set_transform", heads[0], pack_columns(path, columns, heads[1]))

    def set_property(self, path: str, key: str, value: object) -> None:
        """A property of the three.js object at ``path`` (the server keeps every one sent:
        for settings made once, such as the camera)."""
        command = {"type": "set_property", "path": path, "property": key, "value": value}
        self._send(b"set_property", path, self._pack(command))

    def delete(self, path: str) -> None:
        self._send(b"delete", path, self._pack({"type": "delete", "path": path}))

    def drain(self, wait: bool = False) -> None:
        """Collect the replies that came (with ``wait``, all of them); :class:`ViewerError`
        when the server has answered nothing for ``timeout_s``."""
        zmq, recv, flags = self._zmq, self._raw_recv, self._last
        while self.outstanding:
            if wait and not self.socket.poll(int(1e3 * self.timeout_s)):
                break
            try:
                recv(flags)  # the envelope's empty frame, then the reply
            except zmq.Again:
                break
            recv(flags)
            self.outstanding -= 1
            self._progress_s = time.perf_counter()
        if self.outstanding and time.perf_counter() - self._progress_s > self.timeout_s:
            raise ViewerError(f"the meshcat server has not answered for {self.timeout_s:g} s")

    def close(self) -> None:
        self.socket.close(linger=0)


def probe(zmq_url: str, timeout_s: float) -> None:
    """Ask the server at ``zmq_url`` for its web address; :class:`ViewerError` if silent."""
    import zmq

    socket: zmq.Socket[bytes] = zmq.Context.instance().socket(zmq.REQ)
    socket.setsockopt(zmq.LINGER, 0)
    socket.setsockopt(zmq.RCVTIMEO, int(timeout_s * 1e3))
    try:
        socket.connect(zmq_url)
        socket.send(b"url")
        socket.recv()
    except zmq.ZMQError as err:
        raise ViewerError(f"no meshcat server answers at {zmq_url} ({err})") from None
    finally:
        socket.close()


def connect(zmq_url: str | None, timeout_s: float) -> Any:
    """A ``meshcat.Visualizer`` (server, address and web URL) on a new server or ``zmq_url``."""
    try:
        import meshcat
        import zmq
    except ImportError as err:
        raise ViewerError(f"the 3D view needs meshcat (the 'viz' extra): {err}") from None
    if zmq_url is not None:
        probe(zmq_url, timeout_s)
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL
            vis = meshcat.Visualizer(zmq_url=zmq_url)
    except (RuntimeError, OSError, zmq.ZMQError) as err:
        raise ViewerError(f"cannot start the meshcat server: {err}") from None
    return vis
