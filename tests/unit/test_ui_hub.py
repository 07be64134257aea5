"""The fan-out to the page's WebSocket clients (ui/hub.py): every client gets every message,
published from other threads, and a slow client loses its oldest messages, not the others'."""

from __future__ import annotations

import asyncio
import threading

from ui.hub import Hub


def test_every_client_gets_what_other_threads_publish_and_a_slow_one_drops_the_oldest():
    async def main():
        hub = Hub(depth=3)
        fast, slow = hub.subscribe(), hub.subscribe()
        got = []

        async def read_fast():
            while len(got) < 5:
                got.append(await fast.get())

        reader = asyncio.create_task(read_fast())
        for n in range(5):  # published from another thread, one at a time
            thread = threading.Thread(target=hub.publish, args=({"n": n},))
            thread.start()
            thread.join()
            await asyncio.sleep(0.01)
        await asyncio.wait_for(reader, 30)
        assert [m["n"] for m in got] == [0, 1, 2, 3, 4]
        assert [slow.get_nowait()["n"] for _ in range(slow.qsize())] == [2, 3, 4]
        assert hub.dropped == 2
        hub.unsubscribe(fast)
        hub.unsubscribe(slow)
        assert hub.clients == 0
        hub.publish({"n": 5})  # nobody listens: nothing happens

    asyncio.run(main())
