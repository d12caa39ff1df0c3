"""The ``netem-set`` client: publish one reconfiguration request and wait for its result.

Requests are the JSON objects of :mod:`rpbc_dist.netem.reconfig` (``add`` / ``update`` /
``remove`` / ``set``); the client validates them locally with the same models the netem uses
(invalid input never reaches the network), publishes on ``rpbc/<run>/netem/set`` and polls the
netem's status until the result of its request id appears.  ``list`` only reads the status.
"""

from __future__ import annotations

import json
import sys
import time
import uuid
from collections.abc import Callable
from typing import Any

import zenoh
from pydantic import ValidationError

from rpbc_dist.netem.reconfig import admit, match_channels
from rpbc_dist.runtime.commands import CommandSigner
from rpbc_dist.runtime.credentials import ProcessCredentials
from rpbc_dist.runtime.session import client_config, close_session, open_session
from rpbc_dist.schemas import keys
from rpbc_dist.schemas.network import ChannelOverride

EXIT_OK, EXIT_FAIL, EXIT_INVALID = 0, 1, 2

Printer = Callable[[str], None]


def _login(credentials: ProcessCredentials | None) -> dict[str, str]:
    return credentials.zenoh_settings() if credentials is not None else {}


def _signed(run: str, request: dict[str, Any], credentials: ProcessCredentials | None) -> bytes:
    """The wire bytes of ``request``: signed (with the run id) when the credentials hold the
    control key, else plain JSON (a netem without credentials)."""
    if credentials is not None and credentials.control_private:
        signer = CommandSigner(credentials.control_private, f"{credentials.process}:netem-set")
        return signer.sign({**request, "run": run})
    return json.dumps(request).encode()


def _stderr(s: str) -> None:
    print(s, file=sys.stderr)


def build_override(
    *,
    delay_min: float | None = None,
    delay_max: float | None = None,
    slope: float | None = None,
    delay_constant: float | None = None,
    loss: float | None = None,
    json_text: str | None = None,
) -> ChannelOverride:
    """The :class:`ChannelOverride` described by the ``netem-set`` shorthand flags.

    ``json_text`` is a ChannelOverride document; the explicit options replace its fields.

    Raises:
        ValueError: contradictory / incomplete options or an invalid model (clear message).
    """
    doc: dict[str, Any] = {}
    if json_text is not None:
        try:
            loaded = json.loads(json_text)
        except ValueError as exc:
            raise ValueError(f"--json is not valid JSON: {exc}") from None
        if not isinstance(loaded, dict):
            raise ValueError("--json must be a JSON object (a ChannelOverride)")
        doc.update(loaded)
    walk = (delay_min, delay_max, slope)
    if delay_constant is not None and any(v is not None for v in walk):
        raise ValueError("--delay-constant cannot be combined with --delay-min/--delay-max/--slope")
    if delay_constant is not None:
        doc["delay"] = {"kind": "constant", "value_s": delay_constant}
    elif any(v is not None for v in walk):
        if delay_min is None or delay_max is None:
            raise ValueError("a random-walk delay needs both --delay-min and --delay-max")
        d: dict[str, Any] = {"kind": "random_walk", "min_s": delay_min, "max_s": delay_max}
        if slope is not None:
            d["max_slope"] = slope
        doc["delay"] = d
    if loss is not None:
        doc["loss"] = {"kind": "bernoulli", "p": loss}
    if not doc:
        raise ValueError("nothing to set: give --delay-*, --loss or --json")
    try:
        return ChannelOverride.model_validate(doc)
    except ValidationError as exc:
        lines = [
            f"{'.'.join(str(x) for x in e['loc']) or '(top level)'}: {e['msg']}"
            for e in exc.errors()
        ]
        raise ValueError("invalid channel model: " + "; ".join(lines)) from None


def check_request(request: dict[str, Any]) -> dict[str, Any]:
    """Validate ``request`` (a netem/set object) as the netem will; returns it.

    Raises:
        ValueError: the netem would reject it (the message names the field).
    """
    v = admit(json.dumps(request).encode())
    if not v.ok:
        raise ValueError(v.error)
    return request


def query_status(session: zenoh.Session, run: str, timeout_s: float = 1.0) -> dict[str, Any] | None:
    """The netem's status (``None`` if nobody answered in time or the reply is not JSON)."""
    try:
        for reply in session.get(keys.status_key(run, "netem"), timeout=timeout_s):
            if reply.ok is not None:
                doc = json.loads(reply.ok.payload.to_string())
                if isinstance(doc, dict):
                    return doc
    except Exception:
        return None
    return None


def _poll(session: zenoh.Session, run: str, t_end: float) -> dict[str, Any] | None:
    status = None
    while status is None and time.monotonic() < t_end:
        status = query_status(session, run, max(0.1, min(1.0, t_end - time.monotonic())))
    return status


def _await_result(
    session: zenoh.Session, run: str, req_id: str, t_end: float
) -> dict[str, Any] | None:
    while time.monotonic() < t_end:
        status = query_status(session, run, max(0.1, min(1.0, t_end - time.monotonic())))
        for res in (status or {}).get("sets", []):
            if res.get("id") == req_id:
                return res
        time.sleep(0.05)
    return None


def send_request(
    run: str,
    connect: str | list[str],
    request: dict[str, Any],
    *,
    timeout_s: float = 5.0,
    out: Printer = print,
    err: Printer = _stderr,
    credentials: ProcessCredentials | None = None,
) -> int:
    """Publish one netem/set ``request`` (an id is added) and wait for its result; with
    ``credentials`` (a launcher's: router login and control signing key) the request is
    signed, as a netem with credentials requires.

    Returns an exit code: 0 applied, 1 no netem / rejected by the netem / timeout, 2 invalid
    input (a channel pattern that matches no channel of the running netem).
    """
    t_end = time.monotonic() + timeout_s
    request = {**request, "id": uuid.uuid4().hex}
    session = open_session(client_config(connect, _login(credentials)), deadline_s=timeout_s)
    try:
        status = _poll(session, run, t_end)
        if status is None:
            err(
                f"rpbc-dist netem-set: no netem answers on {keys.status_key(run, 'netem')} "
                f"within {timeout_s:g} s"
            )
            return EXIT_FAIL
        known = list(status.get("channels", {}))
        if not match_channels(request["channel"], known):
            err(
                f"rpbc-dist netem-set: unknown channel {request['channel']!r}; the netem of "
                f"run {run!r} has: {', '.join(known) or 'none'} (or '*')"
            )
            return EXIT_INVALID
        session.put(keys.netem_set_key(run), _signed(run, request, credentials))
        res = _await_result(session, run, request["id"], t_end)
        if res is None:
            err(
                f"rpbc-dist netem-set: the netem status did not reflect the change within "
                f"{timeout_s:g} s"
            )
            return EXIT_FAIL
        if not res.get("ok"):
            err(f"rpbc-dist netem-set: the netem rejected the change: {res.get('error')}")
            return EXIT_FAIL
        change = {k: v for k, v in request.items() if k not in ("channel", "id", "op")}
        out(
            f"netem-set: {request.get('op', 'set')} on {', '.join(res.get('applied', []))}: "
            f"{json.dumps(change.get('model', change))}"
        )
        return EXIT_OK
    finally:
        if not close_session(session):
            err("rpbc-dist netem-set: warning: Zenoh session close timed out")


def format_stacks(status: dict[str, Any], pattern: str = "*") -> list[str]:
    """One line per impairment of every channel matching ``pattern``:
    ``channel  name  kind  parameters``."""
    chans = status.get("channels", {})
    lines = []
    for name in match_channels(pattern, list(chans)):
        for e in chans[name].get("impairments", []):
            params = {k: v for k, v in e.items() if k not in ("name", "kind")}
            lines.append(
                f"{name}\t{e.get('name')}\t{e.get('kind')}\t"
                f"{json.dumps(params, separators=(',', ':'))}"
            )
        if not chans[name].get("impairments"):
            lines.append(f"{name}\t-\t-\t(no impairments)")
    return lines


def list_stacks(
    run: str,
    connect: str | list[str],
    pattern: str = "*",
    *,
    timeout_s: float = 5.0,
    out: Printer = print,
    err: Printer = _stderr,
    credentials: ProcessCredentials | None = None,
) -> int:
    """Print the impairment stacks of the running netem (exit 0; 1 if no netem answers)."""
    session = open_session(client_config(connect, _login(credentials)), deadline_s=timeout_s)
    try:
        status = _poll(session, run, time.monotonic() + timeout_s)
        if status is None:
            err(
                f"rpbc-dist netem-set: no netem answers on {keys.status_key(run, 'netem')} "
                f"within {timeout_s:g} s"
            )
            return EXIT_FAIL
        for line in format_stacks(status, pattern):
            out(line)
        return EXIT_OK
    finally:
        if not close_session(session):
            err("rpbc-dist netem-set: warning: Zenoh session close timed out")
