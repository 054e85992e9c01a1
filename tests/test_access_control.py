"""The router config of deploy/ (user/password authentication + ACL), started by the tests as a
Python Zenoh session in router mode. Each test fails if its rule is removed from router.json5."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from services.bus import keys

from conftest import free_port

ZENOH_DIR = Path(__file__).resolve().parents[1] / "deploy" / "zenoh"
PASSWORDS = dict(line.split(":", 1) for line in (ZENOH_DIR / "users.txt").read_text().split())


def router(endpoint: str, acl: bool = True) -> zenoh.Session:
    conf = zenoh.Config.from_file(str(ZENOH_DIR / "router.json5"))
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5(
        "transport/auth/usrpwd/dictionary_file", json.dumps(str(ZENOH_DIR / "users.txt"))
    )
    if not acl:
        conf.insert_json5("access_control/enabled", "false")
    return zenoh.open(conf)


def client(endpoint: str, user: str | None) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("connect/timeout_ms", "3000")
    conf.insert_json5("connect/exit_on_failure", "true")
    conf.insert_json5("scouting/multicast/enabled", "false")
    if user is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(PASSWORDS[user]))
    return zenoh.open(conf)


@pytest.fixture(params=[True, False], ids=["acl", "acl-off-control"])
def stack(request: pytest.FixtureRequest) -> Iterator[tuple[str, bool]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    r = router(endpoint, acl=request.param)
    try:
        yield endpoint, request.param
    finally:
        r.close()


def delivered(endpoint: str, publisher_user: str, key: str, subscriber_user: str) -> bool:
    """Whether a put by ``publisher_user`` on ``key`` reaches ``subscriber_user``."""
    got: list[bytes] = []
    sub_s, pub_s = client(endpoint, subscriber_user), client(endpoint, publisher_user)
    try:
        sub = sub_s.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
        time.sleep(0.3)
        for _ in range(3):
            pub_s.put(key, b'{"probe": true}')
        time.sleep(0.5)
        sub.undeclare()
        return bool(got)
    finally:
        pub_s.close()
        sub_s.close()


def test_client_without_credentials_is_refused(stack: tuple[str, bool]) -> None:
    endpoint, _ = stack
    with pytest.raises(zenoh.ZError):
        client(endpoint, None).close()
    client(endpoint, "operator").close()  # with credentials it connects


def test_only_planners_publish_plans(stack: tuple[str, bool]) -> None:
    endpoint, acl = stack
    key = keys.plan("m1")
    assert delivered(endpoint, "planner", key, "vehicle")
    for intruder in ("operator", "vehicle", "exporter"):
        assert delivered(endpoint, intruder, key, "vehicle") is (not acl), intruder


def test_only_vehicles_publish_telemetry(stack: tuple[str, bool]) -> None:
    endpoint, acl = stack
    key = keys.telemetry("uav1")
    assert delivered(endpoint, "vehicle", key, "planner")
    for intruder in ("operator", "planner", "recorder"):
        assert delivered(endpoint, intruder, key, "planner") is (not acl), intruder


def test_operators_can_still_submit(stack: tuple[str, bool]) -> None:
    endpoint, _ = stack
    assert delivered(endpoint, "operator", keys.REQUESTS, "planner")


def test_the_console_subscribes_and_queries_but_cannot_publish(stack: tuple[str, bool]) -> None:
    endpoint, acl = stack
    assert delivered(endpoint, "vehicle", keys.telemetry("uav1"), "console")  # it reads the bus
    for key in (keys.status("m1"), keys.REQUESTS, keys.plan("m1"), keys.telemetry("uav1")):
        assert delivered(endpoint, "console", key, "planner") is (not acl), key
    # its queries (submit, abort, records) reach the planner and come back
    planner, console = client(endpoint, "planner"), client(endpoint, "console")
    try:
        q = planner.declare_queryable(keys.SUBMIT, lambda query: query.reply(
            keys.SUBMIT, b'{"answer": true}'))
        time.sleep(0.3)
        replies = list(console.get(keys.SUBMIT, payload=b"{}", timeout=3.0))
        assert [r.ok.payload.to_bytes() for r in replies if r.ok] == [b'{"answer": true}']
        q.undeclare()
    finally:
        console.close()
        planner.close()
