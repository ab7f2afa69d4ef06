"""Queues between the link's receive loop and its consumers.

`Feed`: one consumer's bounded queue of a stream (messages, events, telemetry),
iterated with `async for`; when the consumer falls behind, the oldest items go,
so a slow consumer never stalls the link. `Replies`: the messages one request
waits for, registered by message id before the request is sent, and failed
with LinkLost when the link is lost.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncIterator, Callable
from typing import Any, Generic, TypeAlias, TypeVar

__all__ = ["Feed", "Message", "Replies"]

log = logging.getLogger(__name__)

# A decoded pymavlink message; its fields are per-type attributes no type checker can see.
Message: TypeAlias = Any
T = TypeVar("T")


class _End:
    """The marker that ends a feed."""


_END = _End()


class Feed(Generic[T]):
    """A bounded queue for one consumer; when full, the oldest item goes."""

    def __init__(self, maxsize: int) -> None:
        self._queue: asyncio.Queue[T | _End] = asyncio.Queue(maxsize)
        self.dropped = 0

    def put(self, item: T | _End) -> None:
        if self._queue.full():
            self._queue.get_nowait()
            self.dropped += 1
            if self.dropped in (1, 100, 10_000):
                log.warning("a slow consumer lost %d messages", self.dropped)
        self._queue.put_nowait(item)

    def end(self) -> None:
        self.put(_END)

    async def get(self, timeout: float) -> T | None:
        """The next item, None once the feed has ended; TimeoutError after `timeout` s."""
        async with asyncio.timeout(timeout):
            item = await self._queue.get()
        if isinstance(item, _End):
            self._queue.put_nowait(item)  # every later get ends the same way
            return None
        return item

    async def __aiter__(self) -> AsyncIterator[T]:
        while True:
            item = await self._queue.get()
            if isinstance(item, _End):
                return
            yield item


class Replies:
    """Messages of some ids satisfying `match`, queued as they arrive (`MavlinkLink.replies`)."""

    def __init__(
        self, msg_ids: frozenset[int], match: Callable[[Message], bool], fail_on_loss: bool
    ) -> None:
        self.msg_ids = msg_ids
        self.match = match
        self.fail_on_loss = fail_on_loss
        self._queue: asyncio.Queue[Message | BaseException] = asyncio.Queue()

    def offer(self, msg: Message) -> bool:
        try:
            if not self.match(msg):
                return False
        except Exception:  # a predicate on a field a malformed message lacks
            log.debug("reply predicate failed on %s", msg, exc_info=True)
            return False
        self._queue.put_nowait(msg)
        return True

    def fail(self, exc: BaseException) -> None:
        self._queue.put_nowait(exc)

    async def get(self, timeout: float) -> Message:
        """The next matching message; TimeoutError after `timeout` s, LinkLost if the link is."""
        async with asyncio.timeout(timeout):
            item = await self._queue.get()
        if isinstance(item, BaseException):
            self._queue.put_nowait(item)
            raise item
        return item
