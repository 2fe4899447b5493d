"""Certificates of a secure deployment: a private CA and one certificate per identity, made and
checked with the `cryptography` package (no openssl on the command line).

    make_certs(dir, identities, sans=("10.213.0.1",), days=365)   # gmpcc certs DIR
    check_identity(dir, "mpcc")   # raises CertificateError naming the file and the reason

Files in DIR: ca.pem / ca.key (the CA), <identity>.pem / <identity>.key (CN = the identity,
subject alternative names localhost, 127.0.0.1 and the extra SANs, signed by the CA, usable as
TLS server and client certificate). Keys are written with mode 0600. No zenoh here.
"""
from __future__ import annotations

import datetime as dt
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from common.config import ConfigError

CA_NAME = "ca"
DEFAULT_SANS = ("localhost", "127.0.0.1")
KEY_MODE = 0o600
# a clock a little behind the CA's must still accept a certificate made just now
BACKDATE_S = 300


class CertificateError(ConfigError):
    """A certificate or key that cannot be used; the message names the file and the reason."""

    def __init__(self, path: Path | str, reason: str):
        super().__init__("", reason, str(path))
        self.file = str(path)


@dataclass(frozen=True)
class IdentityFiles:
    """The files of one identity in a certificates folder."""

    ca: Path
    cert: Path
    key: Path

    @classmethod
    def of(cls, certs_dir: str | Path, identity: str) -> "IdentityFiles":
        d = Path(certs_dir)
        return cls(ca=d / f"{CA_NAME}.pem", cert=d / f"{identity}.pem", key=d / f"{identity}.key")


def _san(name: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(name))
    except ValueError:
        return x509.DNSName(name)


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    # created 0600 from the start: the key is never readable by others, not even briefly
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, KEY_MODE)
    with os.fdopen(fd, "wb") as f:
        f.write(pem)
    os.chmod(path, KEY_MODE)   # an existing file keeps its mode through O_CREAT


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _validity(days: float, now: dt.datetime | None = None) -> tuple[dt.datetime, dt.datetime]:
    now = now or dt.datetime.now(dt.timezone.utc)
    return now - dt.timedelta(seconds=BACKDATE_S), now + dt.timedelta(days=days)


def make_ca(days: float = 3650, common_name: str = "gmpcc private CA",
            now: dt.datetime | None = None) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    """A self-signed CA certificate and its key (P-256)."""
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])
    not_before, not_after = _validity(days, now)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(not_before).not_valid_after(not_after)
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                         content_commitment=False, key_encipherment=False,
                                         data_encipherment=False, key_agreement=False,
                                         encipher_only=False, decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                           critical=False)
            .sign(key, hashes.SHA256()))
    return cert, key


def make_identity(identity: str, ca_cert: x509.Certificate, ca_key: ec.EllipticCurvePrivateKey,
                  sans: tuple[str, ...] = (), days: float = 365,
                  now: dt.datetime | None = None) -> tuple[x509.Certificate,
                                                            ec.EllipticCurvePrivateKey]:
    """A certificate for `identity` (CN), valid as TLS server and client, signed by the CA, with
    subject alternative names localhost, 127.0.0.1 and `sans` (host names or IP addresses)."""
    key = ec.generate_private_key(ec.SECP256R1())
    not_before, not_after = _validity(days, now)
    names = list(dict.fromkeys((*DEFAULT_SANS, *sans)))
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, identity)]))
            .issuer_name(ca_cert.subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(not_before).not_valid_after(not_after)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName([_san(n) for n in names]), critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                  ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=False,
                                         crl_sign=False, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return cert, key


def make_certs(certs_dir: str | Path, identities: tuple[str, ...], *, sans: tuple[str, ...] = (),
               days: float = 365, force: bool = False,
               now: dt.datetime | None = None) -> list[Path]:
    """Write a new CA and a certificate + key per identity into `certs_dir`; returns the files.

    An existing folder with files in it is refused (FileExistsError) unless `force`: a new CA
    silently replacing the old one would lock every host still holding the old certificates out.
    """
    d = Path(certs_dir)
    if d.exists() and any(d.iterdir()) and not force:
        raise FileExistsError(f"{d} exists and is not empty (pass --force to replace its "
                              f"certificates)")
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    ca_cert, ca_key = make_ca(days=max(days, 1) * 2, now=now)
    written = []
    for name, (cert, key) in [(CA_NAME, (ca_cert, ca_key))] + [
            (ident, make_identity(ident, ca_cert, ca_key, sans, days, now))
            for ident in identities]:
        _write_cert(d / f"{name}.pem", cert)
        _write_key(d / f"{name}.key", key)
        written += [d / f"{name}.pem", d / f"{name}.key"]
    return written


def _sans_of(path: Path) -> tuple[str, ...]:
    """The subject alternative names of an existing certificate (none if there is none)."""
    try:
        cert = x509.load_pem_x509_certificate(path.read_bytes())
        ext = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except (OSError, ValueError, x509.ExtensionNotFound):
        return ()
    return tuple(str(n.value) for n in ext)


def reissue(certs_dir: str | Path, identities: tuple[str, ...], *, sans: tuple[str, ...] = (),
            days: float = 365, now: dt.datetime | None = None) -> list[Path]:
    """New certificates and keys for `identities`, signed by the CA already in `certs_dir`
    (ca.pem + ca.key), with the subject alternative names `sans` or else those of the
    certificate they replace; the other files are kept. Returns the files written."""
    d = Path(certs_dir)
    ca_cert = _load_cert(d / f"{CA_NAME}.pem", "CA certificate")
    try:
        ca_key = serialization.load_pem_private_key((d / f"{CA_NAME}.key").read_bytes(),
                                                    password=None)
    except (OSError, ValueError, TypeError) as exc:
        raise CertificateError(d / f"{CA_NAME}.key", f"CA key unusable ({exc})") from None
    written = []
    for ident in identities:
        cert, key = make_identity(ident, ca_cert, ca_key, sans or _sans_of(d / f"{ident}.pem"),
                                  days, now)
        _write_cert(d / f"{ident}.pem", cert)
        _write_key(d / f"{ident}.key", key)
        written += [d / f"{ident}.pem", d / f"{ident}.key"]
    return written


def _load_cert(path: Path, what: str) -> x509.Certificate:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CertificateError(path, f"{what} missing (make one with: gmpcc certs "
                                     f"{path.parent})") from None
    except OSError as exc:
        raise CertificateError(path, f"{what} unreadable: {exc.strerror}") from None
    try:
        return x509.load_pem_x509_certificate(data)
    except ValueError as exc:
        raise CertificateError(path, f"{what} is not a PEM certificate ({exc})") from None


def _common_name(cert: x509.Certificate) -> str | None:
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else None


def _check_dates(path: Path, cert: x509.Certificate, now: dt.datetime) -> None:
    if now > cert.not_valid_after_utc:
        raise CertificateError(path, f"expired on {cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC")
    if now < cert.not_valid_before_utc:
        start = f"{cert.not_valid_before_utc:%Y-%m-%d %H:%M}"
        raise CertificateError(path, f"not valid before {start} UTC (is this machine's clock "
                                     "right?)")


def check_identity(certs_dir: str | Path, identity: str,
                   now: dt.datetime | None = None) -> IdentityFiles:
    """Check the files of `identity` before a session uses them: the CA, the certificate (CN is
    the identity, in its validity period, signed by this CA) and the key (readable, the
    certificate's). Raises CertificateError naming the file and the reason."""
    files = IdentityFiles.of(certs_dir, identity)
    now = now or dt.datetime.now(dt.timezone.utc)
    if not Path(certs_dir).is_dir():
        raise CertificateError(certs_dir, "no such certificates folder (make one with: gmpcc "
                                          f"certs {certs_dir})")
    ca = _load_cert(files.ca, "CA certificate")
    _check_dates(files.ca, ca, now)
    cert = _load_cert(files.cert, f"certificate of {identity}")
    cn = _common_name(cert)
    if cn != identity:
        raise CertificateError(files.cert, f"is the certificate of {cn!r}, not of {identity!r}")
    _check_dates(files.cert, cert, now)
    if cert.issuer != ca.subject:
        raise CertificateError(files.cert, f"issued by {cert.issuer.rfc4514_string()!r}, not by "
                                           f"the CA of {files.ca} ({ca.subject.rfc4514_string()!r})")
    try:
        cert.verify_directly_issued_by(ca)
    except (InvalidSignature, ValueError, TypeError) as exc:
        raise CertificateError(files.cert, f"not signed by the CA of {files.ca} "
                                           f"({exc or 'bad signature'})") from None
    try:
        key = serialization.load_pem_private_key(files.key.read_bytes(), password=None)
    except FileNotFoundError:
        raise CertificateError(files.key, f"key of {identity} missing") from None
    except OSError as exc:
        raise CertificateError(files.key, f"key of {identity} unreadable: {exc.strerror}") from None
    except (ValueError, TypeError) as exc:
        raise CertificateError(files.key, f"not an unencrypted PEM private key ({exc})") from None
    if key.public_key().public_bytes(serialization.Encoding.DER,
                                     serialization.PublicFormat.SubjectPublicKeyInfo) != \
            cert.public_key().public_bytes(serialization.Encoding.DER,
                                           serialization.PublicFormat.SubjectPublicKeyInfo):
        raise CertificateError(files.key, f"does not belong to the certificate {files.cert}")
    return files


def probe_tls(endpoint: str, certs_dir: str | Path, identity: str, timeout_s: float = 1.0) -> str:
    """A TLS handshake of our own with `endpoint` (tls/HOST:PORT), as `identity` of `certs_dir`
    and checking the other end as Zenoh does (our CA, the address named in its certificate):
    the reason a Zenoh link there does not come up, in words."""
    import socket
    import ssl

    host, _, port = endpoint.split("/", 1)[1].rpartition(":")
    host = host.strip("[]")
    files = IdentityFiles.of(certs_dir, identity)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.load_verify_locations(files.ca)
    ctx.load_cert_chain(files.cert, files.key)
    try:
        raw = socket.create_connection((host, int(port)), timeout=timeout_s)
    except OSError as exc:
        return f"no TCP connection ({exc.strerror or exc}): the host down or nothing listening"
    try:
        with ctx.wrap_socket(raw, server_hostname=host) as tls:
            # TLS 1.3: a server refusing our certificate says so after the handshake
            tls.settimeout(min(timeout_s, 0.5))
            try:
                tls.recv(1)
            except (TimeoutError, socket.timeout):
                pass
            return ("the TLS handshake succeeds as " + identity + ": the link should come up "
                    "(check the other side's log)")
    except ssl.SSLCertVerificationError as exc:
        return (f"TLS refused: the certificate at {endpoint} does not verify against {files.ca} "
                f"({exc.verify_message}): another CA, expired, or not naming {host}")
    except ssl.SSLError as exc:
        return f"TLS refused by {endpoint} ({exc.reason or exc}): it does not accept our " \
               f"certificate {files.cert} (another CA, or expired)"
    except OSError as exc:
        return f"TLS handshake failed ({exc})"
