"""Fan-out from zenoh's threads to the web page's WebSocket clients.

A `Hub` holds one bounded asyncio queue per connected client. `publish()` may be called from
any thread (zenoh's callbacks, the camera's poller): it hands the message to each client's
event loop, and a client that does not keep up loses its oldest messages, never the server's
memory nor the other clients' pace.
"""

from __future__ import annotations

import asyncio
import threading
from typing import Any


class Hub:
    """Clients subscribe with their event loop; every published message goes to each queue."""

    def __init__(self, depth: int = 256):
        self.depth = depth  # messages kept per client; beyond it the oldest is dropped
        self._clients: dict[asyncio.Queue, asyncio.AbstractEventLoop] = {}
        self._lock = threading.Lock()
        self.dropped = 0  # messages a slow client never got (for tests and logs)

    def subscribe(self, loop: asyncio.AbstractEventLoop | None = None) -> asyncio.Queue:
        """A new client's queue (call it from the client's event loop)."""
        queue: asyncio.Queue = asyncio.Queue(self.depth)
        with self._lock:
            self._clients[queue] = loop or asyncio.get_running_loop()
        return queue

    def unsubscribe(self, queue: asyncio.Queue) -> None:
        with self._lock:
            self._clients.pop(queue, None)

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self._clients)

    def publish(self, message: Any) -> None:
        """Queue `message` for every client, from any thread."""
        with self._lock:
            clients = list(self._clients.items())
        for queue, loop in clients:
            try:
                loop.call_soon_threadsafe(self._put, queue, message)
            except RuntimeError:  # the client's loop is closed: it is going away
                self.unsubscribe(queue)

    def _put(self, queue: asyncio.Queue, message: Any) -> None:
        if queue.full():
            queue.get_nowait()
            self.dropped += 1
        queue.put_nowait(message)
