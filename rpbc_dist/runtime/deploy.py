"""``rpbc-dist deploy acl`` and ``rpbc-dist deploy certs``: access control and certificates.

**Access control** (:func:`acl_config`).  Zenoh 1.x enforces ``access_control`` in the router,
per connected client (a *subject*, identified here by the common name of its TLS client
certificate, so it needs mutual TLS).  The configuration generated from a scenario is
deny-by-default and grants each process exactly what the runtime uses (``R`` is the run id, or
``*`` for every run; ``N(i)`` the neighbours of agent i; ``C`` the directed channels)::

    agent-i   put ingress         rpbc/R/out/i/j  (j in N(i))    [without netem: rpbc/R/in/j/i]
              put egress          rpbc/R/in/i/j   (j in N(i)), rpbc/R/control
              declare_subscriber  ingress rpbc/R/in/i/*, rpbc/R/control
                                  egress  rpbc/R/out/*/*  [without netem: rpbc/R/in/j/*]
              liveliness_token    ingress rpbc/R/alive/agent-i
              declare_queryable, reply  ingress rpbc/R/status/agent-i
              query               egress  rpbc/R/status/*
    netem     put ingress rpbc/R/in/d/s, egress rpbc/R/out/s/d ((s, d) in C) + control, netem/set
              declare_subscriber  ingress rpbc/R/out/*/*, control, netem/set; egress rpbc/R/in/*/*
              liveliness_token rpbc/R/alive/netem; queryable/reply rpbc/R/status/netem; query egress
    launcher  put ingress rpbc/R/control, rpbc/R/netem/set; control subscriber (ingress, egress)
              declare_subscriber egress rpbc/R/control, rpbc/R/netem/set (to see the subscribers)
              liveliness_token ingress rpbc/R/alive/launcher-$*; liveliness subscriber / query
              ingress and liveliness_token egress rpbc/R/alive/*; query ingress / reply egress
              rpbc/R/status/*

Measured with eclipse-zenoh 1.10.2 (tests/test_deploy_tools.py): a rule allows a message only if
the message's key expression is *included* in one of the rule's key expressions, and a client's
publisher sends nothing unless the router has told it (``declare_subscriber`` **egress**) about a
matching subscriber — hence the egress rules, which must include the subscriber's own (wildcard)
key expression, e.g. the netem's ``rpbc/R/out/*/*``.

**Certificates** (:func:`make_certs`): a CA and one ECDSA P-256 certificate per process
(common name = process name: ``router``, ``netem``, ``launcher``, ``agent-<id>``), plus one Zenoh
configuration file per process (``<name>.json5``): mutual TLS for the clients, and for the router
the TLS listener with ``enable_mtls`` and the generated access control.  The router certificate's
subject alternative names are the hosts / addresses of the scenario's host plan endpoints, plus
``localhost``, ``127.0.0.1``, ``::1`` and any ``--san``.  Meant for tests and first set-ups; keep
``ca.key`` off the robots.  Needs the ``cryptography`` package.

Zenoh TLS keys used (all verified with ``zenoh.Config`` and real sessions, 1.10.2):
``transport/link/tls/root_ca_certificate``, ``listen_certificate``, ``listen_private_key``,
``enable_mtls`` (router: require client certificates; client: *present* its certificate — without
it the router reports "peer sent no certificates"), ``connect_certificate``,
``connect_private_key``, ``verify_name_on_connect``; with ``subject_key="usernames"``:
``transport/auth/usrpwd/dictionary_file`` (router), ``user`` / ``password`` (clients).
"""

from __future__ import annotations

import argparse
import datetime
import ipaddress
import json
import os
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rpbc_dist.schemas import keys
from rpbc_dist.schemas.hosts import NETEM, ROUTER, agent_process
from rpbc_dist.schemas.scenario import Scenario

__all__ = [
    "ACL_SUBJECT_KEYS",
    "LAUNCHER",
    "CertSet",
    "acl_config",
    "add_commands",
    "client_zenoh_config",
    "cmd_acl",
    "cmd_certs",
    "dump_json5",
    "make_certs",
    "process_names",
    "router_zenoh_config",
]

LAUNCHER = "launcher"
"""Common name of the certificate of host launchers and of ``rpbc-dist stop`` / ``netem-set``."""
ACL_SUBJECT_KEYS = ("cert_common_names", "usernames")
EXIT_OK, EXIT_FAIL, EXIT_INVALID = 0, 1, 2


# --------------------------------------------------------------------------- access control
def process_names(scenario: Scenario) -> list[str]:
    """Client processes of a run: netem (if emulated), the launcher, every agent."""
    names = [NETEM] if scenario.network.emulate else []
    return [*names, LAUNCHER, *(agent_process(a.id) for a in scenario.agents)]


class _Acl:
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
            self.rules.append({"id": rid, "permission": "allow", "flows": [flow],
                               "messages": list(messages), "key_exprs": _unique(key_exprs)})
            ids.append(rid)
        self.policies.append({"id": name, "subjects": [name], "rules": ids})

    def config(self) -> dict[str, Any]:
        return {"enabled": True, "default_permission": "deny", "rules": self.rules,
                "subjects": self.subjects, "policies": self.policies}


def _unique(items: Iterable[str]) -> list[str]:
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
    ctl, nset, status_all, alive_all = f"{r}/control", f"{r}/netem/set", f"{r}/status/*", \
        f"{r}/alive/*"
    emulate = scenario.network.emulate
    acl = _Acl(subject_key)
    for a in scenario.agents:
        i = a.id
        nb = scenario.neighbours(i)
        me = agent_process(i)
        if emulate:
            tx = [f"{r}/out/{i}/{j}" for j in nb]
            tx_subs = [f"{r}/out/*/*"]  # the netem's subscription
        else:
            tx = [f"{r}/in/{j}/{i}" for j in nb]
            tx_subs = [f"{r}/in/{j}/*" for j in nb]  # the neighbours' subscriptions
        acl.subject(me, [
            ("ingress", ["put"], tx),
            ("egress", ["declare_subscriber"], tx_subs),
            ("ingress", ["declare_subscriber"], [f"{r}/in/{i}/*", ctl]),
            ("egress", ["put"], [*(f"{r}/in/{i}/{j}" for j in nb), ctl]),
            ("ingress", ["liveliness_token"], [f"{r}/alive/{me}"]),
            ("ingress", ["declare_queryable", "reply"], [f"{r}/status/{me}"]),
            ("egress", ["query"], [status_all]),
        ])
    if emulate:
        chans = scenario.directed_channels()
        acl.subject(NETEM, [
            ("ingress", ["declare_subscriber"], [f"{r}/out/*/*", ctl, nset]),
            ("egress", ["put"], [*(f"{r}/out/{s}/{d}" for s, d in chans), ctl, nset]),
            ("ingress", ["put"], [f"{r}/in/{d}/{s}" for s, d in chans]),
            ("egress", ["declare_subscriber"], [f"{r}/in/*/*"]),
            ("ingress", ["liveliness_token"], [f"{r}/alive/{NETEM}"]),
            ("ingress", ["declare_queryable", "reply"], [f"{r}/status/{NETEM}"]),
            ("egress", ["query"], [status_all]),
        ])
    acl.subject(LAUNCHER, [
        ("ingress", ["put"], [ctl, nset]),
        ("ingress", ["declare_subscriber"], [ctl]),
        ("egress", ["put"], [ctl]),
        ("egress", ["declare_subscriber"], [ctl, nset]),
        ("ingress", ["liveliness_token"], [f"{r}/alive/{LAUNCHER}-$*"]),
        ("ingress", ["declare_liveliness_subscriber", "liveliness_query"], [alive_all]),
        ("egress", ["liveliness_token"], [alive_all]),
        ("ingress", ["query"], [status_all]),
        ("egress", ["reply"], [status_all]),
    ])
    return acl.config()


def dump_json5(config: dict[str, Any], header: str = "") -> str:
    """A Zenoh configuration as JSON5 text (JSON plus ``//`` header comment lines)."""
    lines = [f"// {ln}".rstrip() for ln in header.splitlines()] if header else []
    return "\n".join([*lines, json.dumps(config, indent=2)]) + "\n"


# --------------------------------------------------------------------------- zenoh configs
def router_zenoh_config(
    cert_dir: Path, listen: list[str] | None = None, acl: dict[str, Any] | None = None,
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
    tls: dict[str, Any] = {"root_ca_certificate": str(d / "ca.pem"),
                           "verify_name_on_connect": True}
    if mtls:
        tls.update({"enable_mtls": True, "connect_certificate": str(d / f"{name}.pem"),
                    "connect_private_key": str(d / f"{name}.key")})
    cfg: dict[str, Any] = {"mode": "client"}
    if connect:
        cfg["connect"] = {"endpoints": list(connect)}
    cfg["transport"] = {"link": {"tls": tls}}
    return cfg


# --------------------------------------------------------------------------- certificates
@dataclass
class CertSet:
    """What :func:`make_certs` wrote."""

    dir: Path
    ca_reused: bool = False
    issued: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    configs: list[str] = field(default_factory=list)
    router_sans: list[str] = field(default_factory=list)


def _crypto() -> Any:
    try:
        from cryptography import x509  # noqa: F401
    except ImportError:  # pragma: no cover - depends on the environment
        raise RuntimeError("rpbc-dist deploy certs needs the 'cryptography' package "
                           "(pip install cryptography), or make the certificates with openssl "
                           "(README, \"Running across hosts\")") from None
    import cryptography

    return cryptography


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.chmod(path, 0o600)


def _san_entries(names: Iterable[str]) -> list[Any]:
    from cryptography import x509

    out: list[Any] = []
    for n in names:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            out.append(x509.DNSName(n))
    return out


def make_certs(
    scenario: Scenario,
    out_dir: Path,
    *,
    sans: Iterable[str] = (),
    days: int = 365,
    force: bool = False,
    run: str = "*",
    acl: bool = True,
) -> CertSet:
    """CA + one certificate per process + one Zenoh configuration per process in ``out_dir``.

    An existing ``ca.pem``/``ca.key`` pair is reused (so certificates can be added later);
    existing process certificates are kept unless ``force``.  Private keys are mode 0600.

    Args:
        scenario: the run's scenario (processes; host plan for endpoints and the router's SANs).
        out_dir: folder to write (created).
        sans: further subject alternative names of the router certificate (host names / IPs).
        days: validity of new certificates.
        force: re-issue every process certificate (and a new CA if ``ca.key`` is missing).
        run: run id the generated access control is restricted to (default any run).
        acl: put the generated access control into ``router.json5``.

    Raises:
        RuntimeError: ``cryptography`` is not installed.
        ValueError: an unusable existing CA.
    """
    _crypto()
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    res = CertSet(out)
    now = datetime.datetime.now(datetime.timezone.utc)
    start, end = now - datetime.timedelta(minutes=10), now + datetime.timedelta(days=days)
    pem = serialization.Encoding.PEM

    def key_bytes(k: Any) -> bytes:
        return k.private_bytes(pem, serialization.PrivateFormat.PKCS8,
                               serialization.NoEncryption())

    ca_pem, ca_key_path = out / "ca.pem", out / "ca.key"
    if ca_pem.exists() and ca_key_path.exists():
        try:
            ca_cert = x509.load_pem_x509_certificate(ca_pem.read_bytes())
            ca_key = serialization.load_pem_private_key(ca_key_path.read_bytes(), None)
        except Exception as exc:
            raise ValueError(f"{out}: cannot load the existing CA: {exc}") from None
        res.ca_reused = True
    else:
        ca_key = ec.generate_private_key(ec.SECP256R1())
        name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "rpbc-dist CA"),
                          x509.NameAttribute(NameOID.ORGANIZATION_NAME, scenario.name or "rpbc")])
        ca_cert = (
            x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(start).not_valid_after(end + datetime.timedelta(days=1))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(
                digital_signature=True, key_cert_sign=True, crl_sign=True,
                content_commitment=False, key_encipherment=False, data_encipherment=False,
                key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()),
                           critical=False)
            .sign(ca_key, hashes.SHA256())
        )
        _write_private(ca_key_path, key_bytes(ca_key))
        ca_pem.write_bytes(ca_cert.public_bytes(pem))
        force = True  # certificates of another CA are useless now

    plan = scenario.hosts
    router_names = _unique([*(plan.router_names() if plan else []), "localhost", "127.0.0.1",
                            "::1", *sans])
    res.router_sans = router_names
    for name in [ROUTER, *process_names(scenario)]:
        cert_path, key_path = out / f"{name}.pem", out / f"{name}.key"
        if cert_path.exists() and key_path.exists() and not force:
            res.kept.append(name)
            continue
        k = ec.generate_private_key(ec.SECP256R1())
        alt = router_names if name == ROUTER else [name]
        cert = (
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
            .issuer_name(ca_cert.subject).public_key(k.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(start).not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                  ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.SubjectAlternativeName(_san_entries(alt)), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256())
        )
        _write_private(key_path, key_bytes(k))
        cert_path.write_bytes(cert.public_bytes(pem))
        res.issued.append(name)

    # one Zenoh configuration per process
    listen = [plan.router_listen] if plan else None
    header = (f"Generated by rpbc-dist deploy certs for scenario {scenario.name!r}; "
              f"certificates in {out}.")
    rc = router_zenoh_config(out, listen, acl_config(scenario, run) if acl else None)
    (out / f"{ROUTER}.json5").write_text(dump_json5(rc, header + "\nRouter: mutual TLS"
                                                    + (" + access control" if acl else "")))
    res.configs.append(f"{ROUTER}.json5")
    for name in process_names(scenario):
        connect = None
        if plan is not None:
            connect = [plan.endpoint_for(name)] if name in plan.root else plan.endpoints()[:1]
        cc = client_zenoh_config(out, name, connect)
        (out / f"{name}.json5").write_text(dump_json5(cc, header + f"\nClient {name}: mTLS"))
        res.configs.append(f"{name}.json5")
    return res


# --------------------------------------------------------------------------- CLI
def _load(path: str) -> Scenario | None:
    from rpbc_dist.cli import load_or_report

    return load_or_report(path)


def cmd_acl(args: argparse.Namespace) -> int:
    """``rpbc-dist deploy acl SCENARIO [-o FILE] [--run RUN] [--subjects KEY]``."""
    s = _load(args.scenario)
    if s is None:
        return EXIT_INVALID
    try:
        acl = acl_config(s, args.run, args.subjects)
    except ValueError as exc:
        print(f"rpbc-dist deploy acl: {exc}", file=sys.stderr)
        return EXIT_INVALID
    text = dump_json5(
        {"access_control": acl},
        f"Zenoh access control for scenario {s.name!r} (run {args.run}), generated by "
        f"rpbc-dist deploy acl.\nDeny by default; subjects by {args.subjects}. Put this "
        f"section into the ROUTER's configuration.")
    if args.output in (None, "-"):
        sys.stdout.write(text)
    else:
        Path(args.output).write_text(text)
        print(f"wrote {args.output}: {len(acl['subjects'])} subjects, {len(acl['rules'])} rules",
              file=sys.stderr)
    return EXIT_OK


def cmd_certs(args: argparse.Namespace) -> int:
    """``rpbc-dist deploy certs SCENARIO DIR [--san NAME ...] [--days N] [--force]``."""
    s = _load(args.scenario)
    if s is None:
        return EXIT_INVALID
    try:
        res = make_certs(s, Path(args.dir), sans=args.san or (), days=args.days,
                         force=args.force, run=args.run, acl=not args.no_acl)
    except (RuntimeError, ValueError) as exc:
        print(f"rpbc-dist deploy certs: {exc}", file=sys.stderr)
        return EXIT_FAIL
    print(f"{res.dir}: CA {'reused' if res.ca_reused else 'created'} (ca.pem, ca.key)")
    if res.issued:
        print(f"  issued: {', '.join(res.issued)}  (<name>.pem, <name>.key)")
    if res.kept:
        print(f"  kept:   {', '.join(res.kept)}  (--force re-issues)")
    print(f"  router certificate names: {', '.join(res.router_sans)}")
    print(f"  Zenoh configurations: {', '.join(res.configs)}")
    print("  copy ca.pem and each host's <name>.pem/.key/.json5 to that host; keep ca.key safe")
    return EXIT_OK


def add_commands(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``deploy acl`` and ``deploy certs`` (each with ``func(args) -> exit code``)."""
    dp = subparsers.add_parser("deploy", help="deployment helpers: Zenoh access control, "
                                              "certificates")
    sub = dp.add_subparsers(dest="deploy_command", required=True)
    a = sub.add_parser("acl", help="print a deny-by-default Zenoh access-control configuration "
                                   "generated from a scenario",
                       description=cmd_acl.__doc__)
    a.add_argument("scenario")
    a.add_argument("-o", "--output", help="file to write (default: stdout)")
    a.add_argument("--run", default="*", help="restrict the rules to this run id (default: any)")
    a.add_argument("--subjects", choices=ACL_SUBJECT_KEYS, default="cert_common_names",
                   help="identify clients by TLS certificate common name (default; needs mutual "
                        "TLS) or by Zenoh user name (user/password authentication)")
    a.set_defaults(func=cmd_acl)
    c = sub.add_parser("certs", help="make a CA, one certificate per process and their Zenoh "
                                     "configurations (mutual TLS + access control)",
                       description=cmd_certs.__doc__)
    c.add_argument("scenario")
    c.add_argument("dir", help="output folder")
    c.add_argument("--san", action="append",
                   help="extra host name / IP address of the router certificate (repeatable)")
    c.add_argument("--days", type=int, default=365, help="validity of new certificates")
    c.add_argument("--force", action="store_true", help="re-issue existing certificates")
    c.add_argument("--run", default="*", help="restrict router.json5's access control to this "
                                              "run id (default: any run)")
    c.add_argument("--no-acl", action="store_true",
                   help="router.json5 without access control (mutual TLS only)")
    c.set_defaults(func=cmd_certs)
    return dp


def main(argv: list[str] | None = None) -> int:
    """``python -m rpbc_dist.runtime.deploy {acl,certs} ...``."""
    p = argparse.ArgumentParser(prog="rpbc-dist")
    sub = p.add_subparsers(dest="command", required=True)
    add_commands(sub)
    args = p.parse_args(["deploy", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
