"""Certificates and per-process Zenoh configurations (rpbc_dist.runtime.certs.make_certs)."""

from __future__ import annotations

import stat
from pathlib import Path

import zenoh
from cryptography import x509
from cryptography.x509.oid import NameOID

from rpbc_dist.runtime.certs import make_certs
from rpbc_dist.runtime.credentials import load_plan_secrets
from rpbc_dist.runtime.deploy import process_names
from rpbc_dist.schemas.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
PAPER_HOSTS = ROOT / "rpbc_dist" / "data" / "scenarios" / "paper_hosts.yaml"


def test_make_certs_files_chain_names_and_reuse(tmp_path: Path) -> None:
    s = load_scenario(PAPER_HOSTS)
    d = tmp_path / "certs"
    res = make_certs(s, d, sans=["hub.local"], days=2)
    assert not res.ca_reused
    names = ["router", *process_names(s)]
    assert res.issued == [*names, "run-secrets.json"]
    # the plan's secrets: owner-only, loadable, a fresh key pair
    assert stat.S_IMODE((d / "run-secrets.json").stat().st_mode) == 0o600
    assert load_plan_secrets(d / "run-secrets.json").secret
    ca = x509.load_pem_x509_certificate((d / "ca.pem").read_bytes())
    for n in names:
        cert = x509.load_pem_x509_certificate((d / f"{n}.pem").read_bytes())
        cert.verify_directly_issued_by(ca)
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == n
        assert stat.S_IMODE((d / f"{n}.key").stat().st_mode) == 0o600
    assert stat.S_IMODE((d / "ca.key").stat().st_mode) == 0o600
    router = x509.load_pem_x509_certificate((d / "router.pem").read_bytes())
    san = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "hub.local" in san.get_values_for_type(x509.DNSName)
    assert {str(a) for a in san.get_values_for_type(x509.IPAddress)} >= {"10.77.0.1", "127.0.0.1"}
    for cfg in res.configs:
        zenoh.Config.from_file(str(d / cfg))
    again = make_certs(s, d)
    assert again.ca_reused and again.issued == [] and again.kept == names
    forced = make_certs(s, d, force=True)
    assert forced.ca_reused and forced.issued == [*names, "run-secrets.json"]  # rotated too
    (x509.load_pem_x509_certificate((d / "agent-1.pem").read_bytes()).verify_directly_issued_by(ca))
