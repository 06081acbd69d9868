"""One peer's outgoing messages, written by a task of its own: a peer that stops reading waits alone.

The session never awaits a peer's socket. It offers messages to the peer's Outbox and goes on; the
Outbox's task writes them one by one. The queue is bounded in messages and bytes: a message that does
not fit is refused (the caller decides what that means: a video packet is dropped for that viewer, a
control message ends the peer). A single write that takes longer than `send_timeout` means the
transport is dead (a headset out of Wi-Fi range keeps its TCP connection open for minutes): the
transport is aborted, which ends the peer's receive loop, instead of waiting for a flush that never comes.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Awaitable, Callable


class Outbox:
    def __init__(self, send: Callable[[bytes | str], Awaitable[None]], abort: Callable[[], None],
                 max_messages: int = 8, max_bytes: int = 16 << 20, send_timeout: float = 10.0):
        self._send, self._abort = send, abort
        self.max_messages, self.max_bytes, self.send_timeout = max_messages, max_bytes, send_timeout
        self._queue: deque[bytes | str] = deque()
        self._bytes = 0
        self._wake = asyncio.Event()
        self.dead = False
        self._task: asyncio.Task | None = None

    def start(self) -> Outbox:
        self._task = asyncio.get_running_loop().create_task(self._run())
        return self

    def offer(self, msg: bytes | str) -> bool:
        """Queue `msg` unless the queue is full (or the peer is dead); False when it was refused."""
        if self.dead or len(self._queue) >= self.max_messages or self._bytes + len(msg) > self.max_bytes:
            return False
        self._queue.append(msg)
        self._bytes += len(msg)
        self._wake.set()
        return True

    @property
    def empty(self) -> bool:
        return not self._queue

    @property
    def room(self) -> int:
        """Messages it would still take now."""
        return 0 if self.dead else self.max_messages - len(self._queue)

    def kill(self) -> None:
        """Give up on this peer: abort its transport now (no flush) and refuse everything from here on."""
        if not self.dead:
            self.dead = True
            self._queue.clear()
            self._abort()

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)

    async def _run(self) -> None:
        while not self.dead:
            if not self._queue:
                self._wake.clear()
                await self._wake.wait()
                continue
            msg = self._queue.popleft()
            self._bytes -= len(msg)
            try:
                await asyncio.wait_for(self._send(msg), self.send_timeout)
            except (TimeoutError, ConnectionError, RuntimeError):
                self.kill()  # stuck or broken: nothing more will get through
