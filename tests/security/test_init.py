"""`torc secure init`: certificates that name their hosts, private files 0600, ACL per role."""

from __future__ import annotations

import json
import stat

import pytest
import zenoh
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from protocol.errors import ConfigError
from protocol.secure import SecureDir, role_of, tls_endpoint
from services.launch import acl
from services.launch.cli import main
from services.launch.pki import parse_hosts
from services.launch.secure import init, reference
from services.launch.supervisor import REPO_ROOT

HOSTS = "robot-pc=10.0.0.1,gpu-server=10.0.0.2+gpu.lab"


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    """A secured cell's folder for two hosts (router on robot-pc)."""
    path = tmp_path_factory.mktemp("secure")
    init(path, HOSTS)
    return path


def _cert(path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def _alt_names(cert: x509.Certificate) -> list[str]:
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    ips = [str(ip) for ip in san.get_values_for_type(x509.IPAddress)]
    return san.get_values_for_type(x509.DNSName) + ips


def test_host_certificates_are_signed_by_the_ca_and_name_their_host(out):
    """Each host's cert.pem is issued by the CA, has its host as CN and its names, its
    addresses and the loopback names as SANs, and serves as client and server."""
    ca = _cert(out / "ca" / "ca.pem")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    expected = {
        "robot-pc": ["robot-pc", "localhost", "10.0.0.1", "127.0.0.1"],
        "gpu-server": ["gpu-server", "gpu.lab", "localhost", "10.0.0.2", "127.0.0.1"],
    }
    for host, names in expected.items():
        cert = _cert(out / host / "cert.pem")
        cert.verify_directly_issued_by(ca)  # raises when the signature does not check
        assert _cert(out / host / "ca.pem") == ca
        cn = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
        assert cn == host
        assert sorted(_alt_names(cert)) == sorted(names)
        usage = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert set(usage) == {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}


def test_keys_and_passwords_are_private_and_the_router_files_only_on_its_host(out):
    """Keys, the user dictionary and the client configs (passwords) are mode 0600; only
    the router host's folder holds router.json5 and users.txt."""
    private = [out / "ca" / "ca.key", out / "robot-pc" / "users.txt"]
    for host in ("robot-pc", "gpu-server"):
        private += [out / host / "key.pem", *(out / host / "clients").glob("*.json5")]
    assert len(private) > 2 + 2 * 10
    for path in private:
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path
    assert (out / "robot-pc" / "router.json5").is_file()
    assert not (out / "gpu-server" / "router.json5").exists()
    assert not (out / "gpu-server" / "users.txt").exists()


def test_every_role_has_a_login_the_router_knows(out):
    """Every service of the default manifest and the client roles have a client config
    whose user/password pair is in the router's dictionary."""
    folder = SecureDir(out / "robot-pc")
    roles = folder.roles()
    assert {"sim", "planner", "policy-oracle", "policy-random", "operator", "viewer"} <= set(roles)
    users = dict(
        line.split(":", 1) for line in (out / "robot-pc" / "users.txt").read_text().split()
    )
    for role in roles:
        doc = json.loads((out / "robot-pc" / "clients" / f"{role}.json5").read_text())
        login = doc["transport"]["auth"]["usrpwd"]
        assert users[login["user"]] == login["password"] and login["user"] == role


def _callers(key: str) -> set[str]:
    """Roles whose ACL rules let them send a query on `key` (an exact key)."""
    doc = acl.access_control(["sim", "planner", "policy/oracle", "policy/random"])
    return {
        rule["id"].split("/")[0]
        for rule in doc["rules"]
        if "query" in rule["messages"] and rule["flows"] == ["ingress"]
        and any(zenoh.KeyExpr(e).includes(zenoh.KeyExpr(key)) for e in rule["key_exprs"])
    }  # fmt: skip


def test_acl_lets_only_the_planner_drive_the_sim_and_only_oracle_and_bench_read_truth():
    """sim/execute and sim/reset: the planner only; sim/state, sim/scene: ORACLE and bench;
    the viewer queries nothing."""
    assert _callers("torc/cell0/sim/execute") == {"planner"}
    assert _callers("torc/cell0/sim/reset") == {"planner"}
    assert _callers("torc/cell0/sim/state") == {"policy-oracle", "bench"}
    assert _callers("torc/cell0/sim/scene") == {"policy-oracle", "bench"}
    assert "viewer" not in _callers("torc/cell0/sim/health")


def test_init_refuses_an_existing_folder_and_bad_hosts(out, capsys):
    """A second init into the same folder exits 2 (without --force); a repeated host or a
    router host not among the hosts is a config error."""
    assert main(["secure", "init", str(out), "--hosts", "a"]) == 2
    assert "already holds a CA" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="twice"):
        parse_hosts("a,a")
    with pytest.raises(ConfigError, match="not in --hosts"):
        init(out / "other", "a,b", router_host="c")


def test_secure_dir_names_what_is_missing(out, tmp_path):
    """A folder without certificates, or a role without a login, is a ConfigError that says
    what to give instead; tcp endpoints become tls, other protocols are refused."""
    with pytest.raises(ConfigError, match=r"missing ca\.pem"):
        SecureDir(tmp_path)
    with pytest.raises(ConfigError, match="no config for role 'nobody'"):
        SecureDir(out / "robot-pc").client_config("tls/127.0.0.1:1", "nobody")
    with pytest.raises(ConfigError, match="no config for the router"):
        SecureDir(out / "gpu-server").router_config("tls/0.0.0.0:7447")
    assert tls_endpoint("tcp/10.0.0.1:7447") == "tls/10.0.0.1:7447"
    with pytest.raises(ConfigError, match="tls/HOST:PORT"):
        tls_endpoint("udp/10.0.0.1:7447")
    assert role_of("policy/random") == "policy-random" and role_of("status") == "operator"


def test_deploy_secure_holds_the_current_reference_configs(tmp_path):
    """deploy/secure/{router,client}.json5 are what `torc secure reference` writes now
    (regenerate with `torc secure reference deploy/secure`), and Zenoh accepts both."""
    for path in reference(tmp_path):
        committed = REPO_ROOT / "deploy" / "secure" / path.name
        assert committed.read_text() == path.read_text(), f"{committed} is stale"
        zenoh.Config.from_json5(path.read_text())


def test_a_host_given_a_manifest_gets_only_its_services_logins(tmp_path):
    """With ``--manifest gpu-server=FILE`` the GPU server's folder holds the logins of FILE's
    services, the bench cell's announcement and the client roles only, and the router binds
    each service login to the certificates of the hosts that hold it."""
    manifest = tmp_path / "gpu.toml"
    manifest.write_text(
        'name = "gpu"\n[[service]]\nname = "perception"\nmodule = "services.perception"\n'
    )
    argv = ["secure", "init", str(tmp_path / "x"), "--hosts", "robot-pc,gpu-server"]
    assert main([*argv, "--manifest", f"gpu-server={manifest}"]) == 0
    assert SecureDir(tmp_path / "x" / "gpu-server").roles() == [
        "bench", "cell", "operator", "perception", "replay", "viewer",
    ]  # fmt: skip
    assert "sim" in SecureDir(tmp_path / "x" / "robot-pc").roles()
    router = json.loads((tmp_path / "x" / "robot-pc" / "router.json5").read_text())
    subjects = {s["id"]: s for s in router["access_control"]["subjects"]}
    assert subjects["sim"]["cert_common_names"] == ["robot-pc"]
    assert subjects["perception"]["cert_common_names"] == ["robot-pc", "gpu-server"]
    assert main([*argv[:2], str(tmp_path / "y"), *argv[3:], "--manifest", "gpu=x.toml"]) == 2
