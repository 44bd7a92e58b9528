"""The certificates of a secured cell: one CA and one certificate per host (`cryptography`).

Keys are ECDSA P-256 in PKCS#8 PEM, written with mode 0600. A host certificate names its
host as common name and carries every name and address it is reached by as subject
alternative names, plus ``localhost`` and ``127.0.0.1`` (tests and same-host clients);
it serves both as the router's listening certificate and as the client certificate
of every process on that host (extended key usage serverAuth and clientAuth).
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import re
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from protocol.errors import ConfigError

LOOPBACK_NAMES = ("localhost", "127.0.0.1")  # in every host certificate (tests, same host)
_HOST = re.compile(r"^[A-Za-z0-9][A-Za-z0-9.\-]*$")
PRIVATE_MODE = 0o600  # keys and passwords: owner read/write only


@dataclass(frozen=True)
class Host:
    """One machine of the cell.

    Attributes:
        name: host name; the certificate's common name and a DNS name in it.
        addresses: further names or IP addresses the host is reached by.
    """

    name: str
    addresses: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for value in (self.name, *self.addresses):
            if not _HOST.match(value):
                raise ConfigError(
                    f"host {value!r} must be a host name or an IP address "
                    "(letters, digits, '.', '-')"
                )

    def alt_names(self) -> list[str]:
        """Subject alternative names of its certificate, in order, without repeats."""
        return list(dict.fromkeys((self.name, *self.addresses, *LOOPBACK_NAMES)))


def parse_hosts(text: str) -> list[Host]:
    """Hosts from ``robot-pc=10.0.0.1,gpu-server=10.0.0.2`` (``=ADDR`` optional; ``+`` joins).

    Raises:
        ConfigError: no host, a repeated host or a malformed name.
    """
    hosts: list[Host] = []
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        name, _, addrs = item.partition("=")
        hosts.append(Host(name.strip(), tuple(a.strip() for a in addrs.split("+") if a.strip())))
    names = [h.name for h in hosts]
    if not hosts:
        raise ConfigError("--hosts names no host; e.g. --hosts robot-pc=10.0.0.1,gpu-server")
    if len(set(names)) != len(names):
        raise ConfigError(f"--hosts names a host twice: {names}")
    return hosts


def _general_name(value: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(value))
    except ValueError:
        return x509.DNSName(value)


def _name(common_name: str) -> x509.Name:
    return x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "torc"),
            x509.NameAttribute(NameOID.COMMON_NAME, common_name),
        ]
    )


def _builder(
    subject: x509.Name, issuer: x509.Name, key: ec.EllipticCurvePrivateKey, days: int
) -> x509.CertificateBuilder:
    now = datetime.datetime.now(datetime.UTC)
    return (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(issuer)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))  # clock skew between hosts
        .not_valid_after(now + datetime.timedelta(days=days))
    )


def new_key() -> ec.EllipticCurvePrivateKey:
    """A fresh ECDSA P-256 private key."""
    return ec.generate_private_key(ec.SECP256R1())


def make_ca(name: str, days: int) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A self-signed CA key and certificate valid `days` [days]."""
    key = new_key()
    cert = (
        _builder(_name(name), _name(name), key, days)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
        .sign(key, hashes.SHA256())
    )
    return key, cert


def make_host_cert(
    host: Host, ca_key: ec.EllipticCurvePrivateKey, ca_cert: x509.Certificate, days: int
) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A key and a certificate for `host`, signed by the CA, valid `days` [days]."""
    key = new_key()
    cert = (
        _builder(_name(host.name), ca_cert.subject, key, days)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.SubjectAlternativeName([_general_name(n) for n in host.alt_names()]),
            critical=False,
        )
        .add_extension(
            x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
            ),
            critical=False,
        )
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=False,
                crl_sign=False,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False
        )
        .sign(ca_key, hashes.SHA256())
    )
    return key, cert


def write_private(path: Path, data: bytes) -> None:
    """Write `data` to `path`, readable by its owner only (created 0600, never wider)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, PRIVATE_MODE)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, PRIVATE_MODE)  # an existing file keeps its old mode through os.open


def write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    """Write `key` as unencrypted PKCS#8 PEM with mode 0600."""
    write_private(
        path,
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        ),
    )


def write_cert(path: Path, cert: x509.Certificate) -> None:
    """Write `cert` as PEM (public; mode 0644)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
