"""The MQTT publisher against a real mosquitto on a loopback port."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import sys
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import aiomqtt
import pytest

from gcs_bridge.publishing.mqtt import MqttPublisher, NullPublisher, Publisher, parse_broker_url
from tests.gcs_bridge.mosquitto import Mosquitto, free_port, mosquitto
from tests.paths import ROOT

WAIT_S = 10.0


broker = mosquitto  # the running-broker fixture, under a name that reads well here


class Subscriber:
    """An independent aiomqtt client collecting everything under a prefix, in order."""

    def __init__(self) -> None:
        self.seen: list[aiomqtt.Message] = []
        self._arrived = asyncio.Event()
        self._cursor: dict[str, int] = {}

    def put(self, m: aiomqtt.Message) -> None:
        self.seen.append(m)
        self._arrived.set()

    async def next(self, topic: str, timeout: float = WAIT_S) -> aiomqtt.Message:
        """The next message on `topic` not returned before (retained ones come in any order)."""
        async with asyncio.timeout(timeout):
            while True:
                start = self._cursor.get(topic, 0)
                for i in range(start, len(self.seen)):
                    if self.seen[i].topic.matches(topic):
                        self._cursor[topic] = i + 1
                        return self.seen[i]
                self._cursor[topic] = len(self.seen)
                self._arrived.clear()
                await self._arrived.wait()

    def payloads(self, topic: str) -> list[Any]:
        """Decoded JSON payloads of every message seen on `topic`, in order."""
        return [json.loads(payload(m)) for m in self.seen if m.topic.matches(topic)]


@contextlib.asynccontextmanager
async def subscribed(port: int, prefix: str = "gcs-bridge") -> AsyncIterator[Subscriber]:
    sub = Subscriber()
    async with aiomqtt.Client("127.0.0.1", port) as client:
        await client.subscribe(f"{prefix}/#", qos=1)

        async def pump() -> None:
            async for m in client.messages:
                sub.put(m)

        task = asyncio.create_task(pump())
        try:
            yield sub
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task


def payload(m: aiomqtt.Message) -> bytes:
    assert isinstance(m.payload, bytes | bytearray)
    return bytes(m.payload)


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


async def test_telemetry_is_rate_limited_per_vehicle(broker: Mosquitto) -> None:
    """100 samples 0.1 s apart at 2 Hz: 20 per vehicle are published, each with t and vehicle."""
    clock = FakeClock()
    async with (
        subscribed(broker.port) as sub,
        MqttPublisher(broker.url, clock=clock, telemetry_hz=2.0) as pub,
    ):
        await pub.wait_connected(WAIT_S)
        accepted = {"uav1": 0, "ugv1": 0}
        for k in range(100):
            clock.now = 0.1 * k
            for vid in accepted:
                accepted[vid] += pub.telemetry(vid, {"k": k, "energy_j": float("nan")})
            await pub.flush(WAIT_S)  # one sample per vehicle in flight at a time: none coalesced
        pub.event("done")
        await sub.next("gcs-bridge/events")
        got = sub.payloads("gcs-bridge/vehicles/+/telemetry")
    assert 19 <= accepted["uav1"] <= 21 and accepted["ugv1"] == accepted["uav1"]
    for vid in accepted:
        mine = [m for m in got if m["vehicle"] == vid]
        assert len(mine) == accepted[vid]
        assert [m["k"] for m in mine] == list(range(0, 100, 5))[: len(mine)]
        assert all(m["energy_j"] is None and isinstance(m["t"], float) for m in mine)


async def test_late_subscriber_gets_the_retained_plan_mission_and_status(
    broker: Mosquitto,
) -> None:
    """plan and mission are retained: a subscriber that joins later still receives them."""
    async with MqttPublisher(broker.url) as pub:
        pub.plan('{"format": "uavugv-plan/1"}')
        pub.mission("uav1", {"legs": [1, 2]})
        await pub.flush(WAIT_S)
        async with subscribed(broker.port) as sub:
            plan = await sub.next("gcs-bridge/plan")
            mission = await sub.next("gcs-bridge/vehicles/uav1/mission")
            status = await sub.next("gcs-bridge/status")
    assert plan.retain and payload(plan) == b'{"format": "uavugv-plan/1"}'
    assert json.loads(payload(mission)) == {"legs": [1, 2]}
    assert payload(status) == b"online"


async def test_events_arrive_in_order_with_time_and_kind(broker: Mosquitto) -> None:
    """event(kind, **fields) -> {"t", "kind", fields...} on {prefix}/events, not retained."""
    async with (
        subscribed(broker.port, "fleet7") as sub,
        MqttPublisher(broker.url, prefix="fleet7", wall_clock=lambda: 1234.5) as pub,
    ):
        pub.event("link_lost", vehicle="uav1")
        pub.event("replan", n=3, objective_s=6300.0)
        first = await sub.next("fleet7/events")
        second = await sub.next("fleet7/events")
    assert json.loads(payload(first)) == {"t": 1234.5, "kind": "link_lost", "vehicle": "uav1"}
    assert json.loads(payload(second)) == {
        "t": 1234.5,
        "kind": "replan",
        "n": 3,
        "objective_s": 6300.0,
    }
    assert not first.retain


async def test_clean_exit_says_offline(broker: Mosquitto) -> None:
    """Leaving the context manager publishes the retained status "offline"."""
    async with subscribed(broker.port) as sub:
        async with MqttPublisher(broker.url) as pub:
            await pub.wait_connected(WAIT_S)
            assert payload(await sub.next("gcs-bridge/status")) == b"online"
        assert payload(await sub.next("gcs-bridge/status")) == b"offline"


_PUBLISHER = """
import asyncio, sys
from gcs_bridge.publishing.mqtt import MqttPublisher

async def main():
    async with MqttPublisher(sys.argv[1], client_id="killed") as pub:
        pub.status("running")
        await pub.flush(10)
        print("ready", flush=True)
        await asyncio.Event().wait()

asyncio.run(main())
"""


async def test_last_will_says_offline_when_the_publisher_dies(broker: Mosquitto) -> None:
    """A publisher killed with SIGKILL leaves the retained status "offline" (its last will)."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-c", _PUBLISHER, broker.url,
        stdout=asyncio.subprocess.PIPE, cwd=ROOT,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        async with asyncio.timeout(WAIT_S):
            assert (await proc.stdout.readline()).strip() == b"ready"
        async with subscribed(broker.port) as sub:
            assert payload(await sub.next("gcs-bridge/status")) == b"running"
            os.kill(proc.pid, signal.SIGKILL)
            status = await sub.next("gcs-bridge/status")
        assert payload(status) == b"offline"
        async with subscribed(broker.port) as late:
            assert payload(await late.next("gcs-bridge/status")) == b"offline"
    finally:
        if proc.returncode is None:
            proc.kill()
        await proc.wait()


async def test_broker_down_never_raises_and_delivers_once_it_is_up(tmp_path: Path) -> None:
    """No broker: calls return, telemetry is dropped; once it is up, retained + events arrive."""
    port = free_port()
    async with MqttPublisher(
        f"mqtt://127.0.0.1:{port}", backoff_initial_s=0.05, backoff_max_s=0.2
    ) as pub:
        assert pub.telemetry("uav1", {"x": 1}) is False
        pub.plan('{"p": 1}')
        pub.mission("uav1", {"m": 1})
        pub.event("link_lost", vehicle="uav1")
        pub.status("planning")
        with pytest.raises(TimeoutError):
            await pub.wait_connected(0.3)
        with Mosquitto(tmp_path, port) as broker:
            await pub.flush(WAIT_S)
            async with subscribed(broker.port) as sub:
                assert payload(await sub.next("gcs-bridge/plan")) == b'{"p": 1}'
                assert payload(await sub.next("gcs-bridge/status")) == b"planning"
            assert pub.dropped_telemetry == 1
            async with subscribed(broker.port) as sub:
                pub.event("site_visited", site="s1")
                assert json.loads(payload(await sub.next("gcs-bridge/events")))["kind"] == (
                    "site_visited"
                )


async def test_reconnects_after_a_broker_restart(tmp_path: Path) -> None:
    """Stop and restart mosquitto on the same port: publishing resumes, retained values return."""
    broker = Mosquitto(tmp_path)
    broker.start()
    try:
        async with MqttPublisher(broker.url, backoff_initial_s=0.05, backoff_max_s=0.2) as pub:
            pub.plan('{"p": 2}')
            await pub.flush(WAIT_S)
            assert pub.connects == 1
            broker.stop()
            pub.event("link_lost", vehicle="ugv1")  # queued while the broker is away
            broker.start()
            async with subscribed(broker.port) as sub:
                event = await sub.next("gcs-bridge/events", timeout=WAIT_S)
                pub.telemetry("ugv1", {"x": 3})
                telemetry = await sub.next("gcs-bridge/vehicles/ugv1/telemetry")
            async with subscribed(broker.port) as late:
                plan = await late.next("gcs-bridge/plan")
            assert pub.connects >= 2
    finally:
        broker.stop()
    assert json.loads(payload(event))["vehicle"] == "ugv1"
    assert json.loads(payload(telemetry))["x"] == 3
    assert payload(plan) == b'{"p": 2}'  # the restarted broker had no persistence


async def test_null_publisher_has_the_same_interface() -> None:
    """NullPublisher accepts every call and publishes nothing."""
    pub: Publisher = NullPublisher()
    async with pub:
        assert pub.telemetry("uav1", {}) is False
        pub.plan("{}")
        pub.mission("uav1", {})
        pub.event("replan")
        pub.status("online")


def test_mqtt_publisher_implements_the_protocol() -> None:
    """Both publishers offer every method of the Publisher protocol."""
    names = [n for n in vars(Publisher) if not n.startswith("_") or n in ("__aenter__",)]
    for cls in (MqttPublisher, NullPublisher):
        assert all(callable(getattr(cls, n)) for n in names)


@pytest.mark.parametrize(
    ("url", "host", "port"),
    [("mqtt://127.0.0.1:1999", "127.0.0.1", 1999), ("mqtt://localhost", "localhost", 1883)],
)
def test_broker_urls(url: str, host: str, port: int) -> None:
    """mqtt://HOST[:PORT], port 1883 by default."""
    address = parse_broker_url(url)
    assert (address.host, address.port) == (host, port)


@pytest.mark.parametrize("url", ["tcp://127.0.0.1:1883", "mqtt://", "mqtt://h:99999", "h:1"])
def test_bad_broker_urls_are_refused(url: str) -> None:
    """Anything but mqtt://HOST[:PORT] is a ValueError at construction."""
    with pytest.raises(ValueError):
        MqttPublisher(url)


def test_bad_topics_and_reserved_fields_are_refused() -> None:
    """Vehicle ids with topic wildcards or separators, and an event field `t`: ValueError."""
    pub = MqttPublisher("mqtt://127.0.0.1:1")
    for bad in ("a/b", "+", "#", ""):
        with pytest.raises(ValueError):
            pub.mission(bad, {})
    with pytest.raises(ValueError):
        pub.event("replan", t=1.0)
