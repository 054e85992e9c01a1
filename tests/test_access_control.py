"""The router config of deploy/ (user/password authentication + ACL), started by the tests as a
Python Zenoh session in router mode. Each test fails if its rule is removed from router.json5."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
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


def client(endpoint: str, user: str | None, timeout_ms: int = 3000) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("connect/timeout_ms", str(timeout_ms))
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


def delivered_across(pub_ep: str, publisher_user: str, key: str, sub_ep: str,
                     subscriber_user: str) -> bool:
    """Whether a put by ``publisher_user`` at router ``pub_ep`` reaches ``subscriber_user`` at
    router ``sub_ep``."""
    got: list[bytes] = []
    sub_s, pub_s = client(sub_ep, subscriber_user), client(pub_ep, publisher_user)
    try:
        sub = sub_s.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
        time.sleep(0.3)
        for _ in range(3):
            pub_s.put(key, b'{"probe": true}')
        time.sleep(0.4)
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


@pytest.fixture
def mesh_of_three() -> Iterator[list[str]]:
    """Three routers, each loading router.json5 and connected to the others as user "router"."""
    endpoints = [f"tcp/127.0.0.1:{free_port()}" for _ in range(3)]
    routers = []
    for i, ep in enumerate(endpoints):
        conf = zenoh.Config.from_file(str(ZENOH_DIR / "router.json5"))
        conf.insert_json5("listen/endpoints", json.dumps([ep]))
        conf.insert_json5("connect/endpoints", json.dumps(endpoints[:i]))
        conf.insert_json5(
            "transport/auth/usrpwd/dictionary_file", json.dumps(str(ZENOH_DIR / "users.txt"))
        )
        routers.append(zenoh.open(conf))
    try:
        deadline = time.monotonic() + 5
        while any(len(list(r.info.routers_zid())) < 2 for r in routers):
            assert time.monotonic() < deadline, "the mesh did not form"
            time.sleep(0.05)
        yield endpoints
    finally:
        for r in routers:
            r.close()


def test_every_router_of_a_mesh_authenticates_and_enforces_the_acl(
    mesh_of_three: list[str],
) -> None:
    for ep in mesh_of_three:  # no credentials: refused at every router
        with pytest.raises(zenoh.ZError):
            client(ep, None, timeout_ms=500).close()
    # subscribers at A, B and C; every user publishes every key at every router
    probes = {
        keys.plan("m1"): "planner",
        keys.telemetry("u1"): "vehicle",
        keys.planner_load("p0"): "planner",
        keys.REQUESTS: None,  # anyone but the console
    }
    got: dict[tuple[str, str], set[str]] = {}
    subs = [client(ep, "recorder") for ep in mesh_of_three]
    pubs = {(user, i): client(ep, user) for i, ep in enumerate(mesh_of_three)
            for user in ("planner", "vehicle", "operator", "console")}
    try:
        def sink(j: int, key: str) -> Callable[[zenoh.Sample], None]:
            return lambda s: got.setdefault((key, s.payload.to_bytes().decode()), set()).add(
                f"r{j}")

        for j, sub in enumerate(subs):
            for key in probes:
                sub.declare_subscriber(key, sink(j, key))
        time.sleep(0.5)
        for (user, i), pub in pubs.items():
            for key in probes:
                pub.put(key, f"{user}@r{i}".encode())
        time.sleep(0.8)
        for (user, i) in pubs:
            for key, only in probes.items():
                allowed = user == only if only else user != "console"
                reached = got.get((key, f"{user}@r{i}"), set())
                assert reached == ({"r0", "r1", "r2"} if allowed else set()), (key, user, i)
    finally:
        for session in [*pubs.values(), *subs]:
            session.close()


def test_a_router_without_the_mesh_password_cannot_join(mesh_of_three: list[str]) -> None:
    conf = zenoh.Config.from_file(str(ZENOH_DIR / "router.json5"))
    rogue_ep = f"tcp/127.0.0.1:{free_port()}"
    conf.insert_json5("listen/endpoints", json.dumps([rogue_ep]))
    conf.insert_json5("connect/endpoints", json.dumps(mesh_of_three))
    conf.insert_json5("transport/auth/usrpwd/password", json.dumps("guessed"))
    conf.insert_json5("transport/auth/usrpwd/dictionary_file",
                      json.dumps(str(ZENOH_DIR / "users.txt")))
    rogue = zenoh.open(conf)
    try:
        time.sleep(1.0)
        assert list(rogue.info.routers_zid()) == []
        assert not delivered_across(rogue_ep, "planner", keys.plan("m1"), mesh_of_three[0],
                                    "vehicle")
    finally:
        rogue.close()


def test_only_planners_place_missions_and_go_live_as_planners(mesh_of_three: list[str]) -> None:
    """A non-planner can neither ask a planner to take a mission nor pose as a live planner
    (a fake primary would swallow submissions)."""
    a, _, c = mesh_of_three
    planner = client(a, "planner")
    try:
        tokens: list[str] = []
        planner.liveliness().declare_subscriber(
            keys.alive("planner", "*"), lambda s: tokens.append(str(s.key_expr)), history=True)
        q = planner.declare_queryable(keys.planner_assign("p0"),
                                      lambda query: query.reply(keys.planner_assign("p0"), b"{}"))
        time.sleep(0.3)
        for user, allowed in (("operator", False), ("console", False), ("vehicle", False),
                              ("planner", True)):
            other = client(c, user)
            try:
                token = other.liveliness().declare_token(keys.alive("planner", f"x-{user}"))
                replies = [r for r in other.get(keys.planner_assign("p0"), payload=b"{}",
                                                timeout=1.5) if r.ok is not None]
                time.sleep(0.3)
                assert bool(replies) is allowed, user
                assert (keys.alive("planner", f"x-{user}") in tokens) is allowed, user
                token.undeclare()
            finally:
                other.close()
        q.undeclare()
    finally:
        planner.close()
