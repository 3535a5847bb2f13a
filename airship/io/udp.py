"""The HIL link's sockets: UDP on loopback that takes datagrams from its peer only.

:class:`PeerSocket` binds ``127.0.0.1:port`` and connects to the peer's address, so the
kernel hands it the peer's datagrams and no one else's: a stranger's datagram never reaches
the exchange's hot path, whatever its content, and costs it nothing. On Linux a second socket
shares the port (SO_REUSEPORT: the kernel prefers the connected socket for the peer's
datagrams and gives every other sender's to the unconnected one), so that strangers are
counted, with what the kernel dropped for them when that socket's buffer was full
(SO_RXQ_OVFL), and reported by :meth:`PeerSocket.drain`; elsewhere strangers are dropped by
the kernel uncounted. What reached the socket between its bind and its connect, before the
kernel filtered for the peer, is dropped at once (strangers' counted). A port already in use
is refused as before (OSError), not shared.
"""

from __future__ import annotations

import math
import socket
import struct
import sys

SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)
DRAIN_MAX = 4096  # datagrams read per drain at the most


class PeerSocket:
    """The connected socket ``sock`` and the count of strangers' datagrams (see the module)."""

    def __init__(self, port: int, peer_port: int, host: str = "127.0.0.1"):
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind((host, port))  # in use: OSError here, as a plain bind would raise
        finally:
            probe.close()
        self.peer = (host, peer_port)
        self.strangers = 0  # datagrams from anyone but the peer, read or dropped by the kernel
        self.last_stranger: tuple[str, int] | None = None
        self._told, self._told_at = 0, -math.inf  # what news() last reported, and when
        self._kernel_dropped = 0
        self._watch = None
        shared = sys.platform.startswith("linux") and hasattr(socket, "SO_REUSEPORT")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if shared:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        self.sock.bind((host, port))
        self.sock.connect(self.peer)
        if shared:
            w = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            w.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            try:
                w.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            except OSError:
                pass
            w.bind((host, port))
            w.setblocking(False)
            self._watch = w
        self._purge()

    def _purge(self) -> None:
        """Drop what was queued on the socket between its bind and its connect, when any
        sender's datagrams reached it: strangers' are counted; the peer's own (it started
        first) are dropped too, and it sends again, as it does for any lost datagram."""
        self.sock.setblocking(False)
        try:
            for _ in range(DRAIN_MAX):
                try:
                    _, addr = self.sock.recvfrom(1)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    continue  # an ICMP error queued on the socket
                if addr != self.peer:
                    self.strangers += 1
                    self.last_stranger = addr
        finally:
            self.sock.setblocking(True)

    def drain(self) -> int:
        """Count and drop the strangers' datagrams waiting; the number new since the last
        drain."""
        if self._watch is None:
            return 0
        before = self.strangers
        for _ in range(DRAIN_MAX):
            try:
                _, anc, _, addr = self._watch.recvmsg(1, socket.CMSG_SPACE(4))
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                continue  # an ICMP error queued on the socket
            self.strangers += 1
            self.last_stranger = addr
            for level, kind, data in anc:
                if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(data) >= 4:
                    dropped = struct.unpack("I", data[:4])[0]
                    self.strangers += max(0, dropped - self._kernel_dropped)
                    self._kernel_dropped = max(self._kernel_dropped, dropped)
        return self.strangers - before

    def send(self, datagram: bytes) -> None:
        """Send to the peer; nothing if its port refused an earlier datagram (not there)."""
        try:
            self.sock.send(datagram)
        except OSError:
            pass

    def news(self, now: float, every: float) -> str | None:
        """Drain, and say what strangers sent since the last news, at most every ``every`` s
        of ``now``'s clock; None when there is nothing (yet) to say."""
        self.drain()
        if self.strangers == self._told or now - self._told_at < every:
            return None
        host, port = self.last_stranger or ("?", 0)
        text = (f"{self.strangers - self._told} datagrams from strangers dropped (last from "
                f"{host}:{port}), {self.strangers} in all")
        self._told, self._told_at = self.strangers, now
        return text

    def close(self) -> None:
        self.sock.close()
        if self._watch is not None:
            self._watch.close()
