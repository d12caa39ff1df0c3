"""Zenoh access control and per-process Zenoh configurations of a scenario (``rpbc-dist deploy``).

**Access control** (:func:`acl_config`).  Zenoh 1.x enforces ``access_control`` in the router,
per connected client (a *subject*, identified here by the common name of its TLS client
certificate, so it needs mutual TLS).  The configuration generated from a scenario is
deny-by-default and grants each process exactly what the runtime uses (``R`` is the run id, or
``*`` for every run; ``N(i)`` the neighbours of agent i; ``C`` the directed channels)::

    agent-i   put ingress         rpbc/R/out/i/j  (j in N(i))    [without netem: rpbc/R/in/j/i]
                                  rpbc/R/telemetry/agent-i
              put egress          rpbc/R/in/i/j   (j in N(i)), rpbc/R/control
              declare_subscriber  ingress rpbc/R/in/i/*, rpbc/R/control
                                  egress  rpbc/R/out/*/*  [without netem: rpbc/R/in/j/*],
                                          rpbc/R/telemetry/* (the live view's subscription)
              liveliness_token    ingress rpbc/R/alive/agent-i
              declare_queryable, reply  ingress rpbc/R/status/agent-i
              query               egress  rpbc/R/status/*
    netem     put ingress rpbc/R/in/d/s, egress rpbc/R/out/s/d ((s, d) in C) + control, netem/set
              declare_subscriber  ingress rpbc/R/out/*/*, control, netem/set; egress rpbc/R/in/*/*
              liveliness_token rpbc/R/alive/netem; queryable/reply rpbc/R/status/netem; query egress
    live      declare_subscriber ingress rpbc/R/telemetry/*, control; put egress the same;
              liveliness_token rpbc/R/alive/live; query ingress / reply egress rpbc/R/status/netem
    launcher  put ingress rpbc/R/control, rpbc/R/netem/set; control subscriber (ingress, egress)
              declare_subscriber egress rpbc/R/control, rpbc/R/netem/set (to see the subscribers)
              liveliness_token ingress rpbc/R/alive/launcher-$*; liveliness subscriber / query
              ingress and liveliness_token egress rpbc/R/alive/*; query ingress / reply egress
              rpbc/R/status/*

Measured with eclipse-zenoh 1.10.2 (tests/test_runtime_deploy.py): a rule allows a message only if
the message's key expression is *included* in one of the rule's key expressions, and a client's
publisher sends nothing unless the router has told it (``declare_subscriber`` **egress**) about a
matching subscriber — hence the egress rules, which must include the subscriber's own (wildcard)
key expression, e.g. the netem's ``rpbc/R/out/*/*``.

**Zenoh configurations** (:func:`router_zenoh_config`, :func:`client_zenoh_config`): the
router's TLS listener with ``enable_mtls`` and the access control, and each client's mutual TLS;
the certificates they name are made by :func:`rpbc_dist.runtime.certs.make_certs`.

Zenoh TLS keys used (all verified with ``zenoh.Config`` and real sessions, 1.10.2):
``transport/link/tls/root_ca_certificate``, ``listen_certificate``, ``listen_private_key``,
``enable_mtls`` (router: require client certificates; client: *present* its certificate — without
it the router reports "peer sent no certificates"), ``connect_certificate``,
``connect_private_key``, ``verify_name_on_connect``; with ``subject_key="usernames"``:
``transport/auth/usrpwd/dictionary_file`` (router), ``user`` / ``password`` (clients).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from rpbc_dist.schemas import keys
from rpbc_dist.schemas.hosts import LAUNCHER, NETEM, ROUTER
from rpbc_dist.schemas.scenario import Scenario

__all__ = [
    "ACL_SUBJECT_KEYS",
    "LAUNCHER",
    "LIVE",
    "acl_config",
    "client_zenoh_config",
    "dump_json5",
    "process_names",
    "router_zenoh_config",
    "unique",
]

ACL_SUBJECT_KEYS = ("cert_common_names", "usernames")
"""How the router may identify a client: TLS certificate common name, or Zenoh user name."""
LIVE = "live"
"""The live view's process name (``rpbc-dist live``): reads telemetry and the netem status."""


# --------------------------------------------------------------------------- access control
def process_names(scenario: Scenario) -> list[str]:
    """Client processes of a run: netem (if emulated), the launcher, every agent."""
    names = [NETEM] if scenario.network.emulate else []
    return [*names, LAUNCHER, *(keys.agent_name(a.id) for a in scenario.agents)]


class _Acl:
    """Builder of an ``access_control`` section: one subject, policy and rule set per process."""

    def __init__(self, subject_key: str) -> None:
        self.subject_key = subject_key
        self.rules: list[dict[str, Any]] = []
        self.subjects: list[dict[str, Any]] = []
        self.policies: list[dict[str, Any]] = []

    def subject(self, name: str, grants: list[tuple[str, list[str], list[str]]]) -> None:
        """``grants``: (flow, messages, key expressions) allowed to subject ``name``."""
        self.subjects.append({"id": name, self.subject_key: [name]})
        ids = []
        for flow, messages, key_exprs in grants:
            rid = f"{name}/{flow}/{'+'.join(messages)}"
            self.rules.append(
                {
                    "id": rid,
                    "permission": "allow",
                    "flows": [flow],
                    "messages": list(messages),
                    "key_exprs": unique(key_exprs),
                }
            )
            ids.append(rid)
        self.policies.append({"id": name, "subjects": [name], "rules": ids})

    def config(self) -> dict[str, Any]:
        """The ``access_control`` section (deny by default)."""
        return {
            "enabled": True,
            "default_permission": "deny",
            "rules": self.rules,
            "subjects": self.subjects,
            "policies": self.policies,
        }


def unique(items: Iterable[str]) -> list[str]:
    """``items`` without repetitions, in first-seen order."""
    out: list[str] = []
    for x in items:
        if x not in out:
            out.append(x)
    return out


def acl_config(
    scenario: Scenario, run: str = "*", subject_key: str = "cert_common_names"
) -> dict[str, Any]:
    """The deny-by-default Zenoh ``access_control`` section for ``scenario``'s processes.

    Args:
        scenario: the run's scenario (agents, graph, whether netem is in the path).
        run: run id the rules are restricted to, or ``"*"`` (any run; the default, since run ids
            are usually made at launch time).
        subject_key: how the router identifies a client: ``"cert_common_names"`` (mutual TLS,
            the default) or ``"usernames"`` (Zenoh user/password authentication).

    Raises:
        ValueError: invalid ``run`` or ``subject_key``.
    """
    if subject_key not in ACL_SUBJECT_KEYS:
        raise ValueError(f"subject_key must be one of {ACL_SUBJECT_KEYS}, got {subject_key!r}")
    if run != "*":
        keys.check_run_id(run)
    r = f"{keys.PREFIX}/{run}"
    ctl, nset, status_all, alive_all = (
        f"{r}/control",
        f"{r}/netem/set",
        f"{r}/status/*",
        f"{r}/alive/*",
    )
    emulate = scenario.network.emulate
    acl = _Acl(subject_key)
    for a in scenario.agents:
        i = a.id
        nb = scenario.neighbours(i)
        me = keys.agent_name(i)
        if emulate:
            tx = [f"{r}/out/{i}/{j}" for j in nb]
            tx_subs = [f"{r}/out/*/*"]  # the netem's subscription
        else:
            tx = [f"{r}/in/{j}/{i}" for j in nb]
            tx_subs = [f"{r}/in/{j}/*" for j in nb]  # the neighbours' subscriptions
        acl.subject(
            me,
            [
                ("ingress", ["put"], [*tx, f"{r}/telemetry/{me}"]),
                ("egress", ["declare_subscriber"], [*tx_subs, f"{r}/telemetry/*"]),
                ("ingress", ["declare_subscriber"], [f"{r}/in/{i}/*", ctl]),
                ("egress", ["put"], [*(f"{r}/in/{i}/{j}" for j in nb), ctl]),
                ("ingress", ["liveliness_token"], [f"{r}/alive/{me}"]),
                ("ingress", ["declare_queryable", "reply"], [f"{r}/status/{me}"]),
                ("egress", ["query"], [status_all]),
            ],
        )
    if emulate:
        chans = scenario.directed_channels()
        acl.subject(
            NETEM,
            [
                ("ingress", ["declare_subscriber"], [f"{r}/out/*/*", ctl, nset]),
                ("egress", ["put"], [*(f"{r}/out/{s}/{d}" for s, d in chans), ctl, nset]),
                ("ingress", ["put"], [f"{r}/in/{d}/{s}" for s, d in chans]),
                ("egress", ["declare_subscriber"], [f"{r}/in/*/*"]),
                ("ingress", ["liveliness_token"], [f"{r}/alive/{NETEM}"]),
                ("ingress", ["declare_queryable", "reply"], [f"{r}/status/{NETEM}"]),
                ("egress", ["query"], [status_all]),
            ],
        )
    acl.subject(LIVE, _live_grants(r))
    acl.subject(
        LAUNCHER,
        [
            ("ingress", ["put"], [ctl, nset]),
            ("ingress", ["declare_subscriber"], [ctl]),
            ("egress", ["put"], [ctl]),
            ("egress", ["declare_subscriber"], [ctl, nset]),
            ("ingress", ["liveliness_token"], [f"{r}/alive/{LAUNCHER}-$*"]),
            ("ingress", ["declare_liveliness_subscriber", "liveliness_query"], [alive_all]),
            ("egress", ["liveliness_token"], [alive_all]),
            ("ingress", ["query"], [status_all]),
            ("egress", ["reply"], [status_all]),
        ],
    )
    return acl.config()


def _live_grants(r: str) -> list[tuple[str, list[str], list[str]]]:
    """The live view (``rpbc/<run>`` = ``r``): reads the telemetry, queries the netem's status,
    obeys stop commands, holds its liveliness token; publishes nothing."""
    ctl, tel, netem = f"{r}/control", f"{r}/telemetry/*", f"{r}/status/{NETEM}"
    return [
        ("ingress", ["declare_subscriber"], [tel, ctl]),
        ("egress", ["put"], [tel, ctl]),
        ("ingress", ["liveliness_token"], [f"{r}/alive/{LIVE}"]),
        ("ingress", ["query"], [netem]),
        ("egress", ["reply"], [netem]),
    ]


def dump_json5(config: dict[str, Any], header: str = "") -> str:
    """A Zenoh configuration as JSON5 text (JSON plus ``//`` header comment lines)."""
    lines = [f"// {ln}".rstrip() for ln in header.splitlines()] if header else []
    return "\n".join([*lines, json.dumps(config, indent=2)]) + "\n"


# --------------------------------------------------------------------------- zenoh configs
def router_zenoh_config(
    cert_dir: Path,
    listen: list[str] | None = None,
    acl: dict[str, Any] | None = None,
    mtls: bool = True,
) -> dict[str, Any]:
    """Router configuration: TLS listener (``router.pem``/``router.key`` in ``cert_dir``)."""
    d = Path(cert_dir).resolve()
    tls: dict[str, Any] = {
        "root_ca_certificate": str(d / "ca.pem"),
        "listen_certificate": str(d / f"{ROUTER}.pem"),
        "listen_private_key": str(d / f"{ROUTER}.key"),
        "enable_mtls": mtls,
    }
    cfg: dict[str, Any] = {"mode": "router"}
    if listen:
        cfg["listen"] = {"endpoints": list(listen)}
    cfg["transport"] = {"link": {"tls": tls}}
    if acl is not None:
        cfg["access_control"] = acl
    return cfg


def client_zenoh_config(
    cert_dir: Path, name: str, connect: list[str] | None = None, mtls: bool = True
) -> dict[str, Any]:
    """Client configuration of process ``name``: trust the CA, present ``<name>.pem``."""
    d = Path(cert_dir).resolve()
    tls: dict[str, Any] = {"root_ca_certificate": str(d / "ca.pem"), "verify_name_on_connect": True}
    if mtls:
        tls.update(
            {
                "enable_mtls": True,
                "connect_certificate": str(d / f"{name}.pem"),
                "connect_private_key": str(d / f"{name}.key"),
            }
        )
    cfg: dict[str, Any] = {"mode": "client"}
    if connect:
        cfg["connect"] = {"endpoints": list(connect)}
    cfg["transport"] = {"link": {"tls": tls}}
    return cfg
