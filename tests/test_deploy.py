"""deploy/ is checked by parsing: Docker cannot run here."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest
import yaml
import zenoh

from services.cli.main import build_parser

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"


def compose() -> dict:
    return yaml.safe_load((DEPLOY / "compose.yaml").read_text())


def test_compose_has_router_and_services() -> None:
    doc = compose()
    svc = doc["services"]
    assert {"router", "planner", "vehicle", "recorder", "console"} <= set(svc)
    assert svc["router"]["image"].startswith("eclipse/zenoh:")
    assert "healthcheck" in svc["router"]
    for name in ("planner", "vehicle", "recorder", "console"):
        assert svc[name]["depends_on"]["router"]["condition"] == "service_healthy"
    assert "replicas" in svc["planner"]["deploy"]  # scalable: --scale planner=N


def test_compose_restarts_every_service_and_mounts_credentials_as_secrets() -> None:
    doc = compose()
    for name, svc in doc["services"].items():
        assert svc["restart"] == "unless-stopped", name
        for secret in svc.get("secrets", []):
            assert (DEPLOY / doc["secrets"][secret["source"]]["file"]).exists(), secret
        mounted = {s["target"] for s in svc.get("secrets", [])}
        for arg in svc.get("command", []):  # every config file a command names is mounted
            if arg.startswith("/etc/") and arg.endswith(".json5"):
                assert arg in mounted, (name, arg)
    assert "deploy/zenoh" not in (DEPLOY / "Dockerfile").read_text()  # nothing baked in


@pytest.mark.parametrize("name", ["planner", "vehicle", "recorder", "console"])
def test_each_service_command_is_a_real_cli_command(name: str) -> None:
    cmd = compose()["services"][name]["command"]
    args = build_parser().parse_args(cmd)
    assert args.command == "serve" and args.name == name
    assert args.config and (DEPLOY / "zenoh" / Path(args.config).name).exists()


def test_planner_healthcheck_is_a_real_cli_command() -> None:
    test = compose()["services"]["planner"]["healthcheck"]["test"]
    assert test[0] == "CMD" and test[1] == "skytether"
    args = build_parser().parse_args(test[2:])
    assert args.command == "health" and args.role == "planner"


@pytest.mark.parametrize("path", sorted((DEPLOY / "zenoh").glob("*.json5")), ids=lambda p: p.name)
def test_zenoh_configs_load_with_zenoh(path: Path) -> None:
    conf = zenoh.Config.from_file(str(path))
    mode = "router" if path.name == "router.json5" else "client"
    assert conf.get_json("mode") == f'"{mode}"'
    assert conf.get_json("scouting/multicast/enabled") == "false"
    if mode == "router":
        assert conf.get_json("access_control/enabled") == "true"
    else:
        user = "operator" if path.stem == "client" else path.stem
        assert conf.get_json("transport/auth/usrpwd/user") == f'"{user}"'


def test_router_config_authenticates_and_restricts_plans_and_telemetry() -> None:
    import json5  # type: ignore[import-not-found]

    doc = json5.loads((DEPLOY / "zenoh" / "router.json5").read_text())
    assert doc["transport"]["auth"]["usrpwd"]["dictionary_file"].endswith("users.txt")
    acl = doc["access_control"]
    assert acl["enabled"] is True
    keys_by_rule = {r["id"]: r["key_exprs"] for r in acl["rules"]}
    assert keys_by_rule["publish plans"] == ["skytether/v1/missions/*/plan"]
    assert keys_by_rule["publish telemetry"] == ["skytether/v1/vehicles/*/telemetry"]
    users = {line.split(":")[0] for line in (DEPLOY / "zenoh" / "users.txt").read_text().split()}
    assert doc["transport"]["auth"]["usrpwd"]["user"] in users  # routers of a mesh log in
    users -= {"router"}  # router-to-router traffic is checked where it entered the mesh
    subjects = {s["id"]: set(s["usernames"]) for s in acl["subjects"]}
    assert "planner" not in subjects["not planners"] and "vehicle" not in subjects["not vehicles"]
    assert subjects["not planners"] | {"planner"} == users
    assert subjects["not vehicles"] | {"vehicle"} == users


def test_console_is_published_on_loopback_and_checked_on_its_health_endpoint() -> None:
    svc = compose()["services"]["console"]
    assert all(p.startswith("127.0.0.1:") for p in svc["ports"])  # no login of its own
    args = build_parser().parse_args(svc["command"])
    assert args.listen.endswith(":8080") and args.foxglove.endswith(":8765")
    probe = svc["healthcheck"]["test"]
    assert probe[:3] == ["CMD", "python", "-c"] and "/healthz" in probe[3]
    compile(probe[3], "healthcheck", "exec")


def test_router_config_keeps_the_console_to_subscribing_and_querying() -> None:
    import json5  # type: ignore[import-not-found]

    acl = json5.loads((DEPLOY / "zenoh" / "router.json5").read_text())["access_control"]
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s["usernames"] for s in acl["subjects"]}
    policy = next(p for p in acl["policies"] if p["subjects"] == ["console"])
    assert subjects["console"] == ["console"]
    (rule,) = (rules[r] for r in policy["rules"])
    assert rule["permission"] == "deny" and set(rule["messages"]) == {"put", "delete"}
    assert rule["key_exprs"] == ["skytether/v1/**"]


def test_dockerfile_entrypoint_is_the_cli() -> None:
    text = (DEPLOY / "Dockerfile").read_text()
    entry = next(line for line in text.splitlines() if line.startswith("ENTRYPOINT"))
    assert (
        shlex.split(entry.replace("[", " ").replace("]", " ").replace(",", " "))[1] == "skytether"
    )
