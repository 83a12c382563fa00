"""A secured Zenoh site for the tests, built with ``deploy/`` as a deployment would be.

Certificates come from ``deploy/gen-certs.sh``; the users dictionary and the role files
with their passwords from ``deploy/gen-users.sh`` (``deploy/zenoh/ROLE.json5`` plus the
password); the router uses ``deploy/zenoh/router.json5`` unchanged. The site's other
values (certificate paths, endpoints) are given on the command line (``--cfg KEY:VALUE``,
``--listen``, ``--connect``), the way a site overrides the shipped files.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rabic_contract.zenoh_config import ZenohOptions, parse_cfg_item
from tests.integration.conftest import Proc

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"
ZENOH_DIR = DEPLOY / "zenoh"
ROLES = ("robot", "controller", "operator", "viewer", "recorder")
TLS = "transport/link/tls"
USRPWD = "transport/auth/usrpwd"


def _cfg(key: str, value: object) -> str:
    return f"{key}:{json.dumps(value)}"


def _script(name: str, *args: str) -> None:
    done = subprocess.run(
        [str(DEPLOY / name), *args], capture_output=True, text=True, timeout=60, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(f"{name} failed ({done.returncode}):\n{done.stdout}{done.stderr}")


@dataclass(frozen=True, slots=True)
class Identity:
    """What a client presents instead of its role's own credentials (None: its own).

    Attributes:
        user: user name.
        password: password (None: the site's password of ``user``, or the role's own).
        cert_dir: directory of the certificate (another CA's, say).
        cert: certificate name in that directory (e.g. another role's).
    """

    user: str | None = None
    password: str | None = None
    cert_dir: Path | None = None
    cert: str | None = None


@dataclass(frozen=True)
class SecureSite:
    """Certificates, the users dictionary and the zenoh options of each process.

    Attributes:
        certs: directory with ``ca.pem``, ``router.{pem,key}``, ``ROLE.{pem,key}``.
        users_file: the router's ``user:password`` dictionary.
        passwords: role → password.
        zenoh_dir: the role files with their passwords (``ROLE.json5``).
    """

    certs: Path
    users_file: Path
    passwords: dict[str, str]
    zenoh_dir: Path

    @classmethod
    def create(cls, directory: Path, router_sans: Sequence[str] = ()) -> SecureSite:
        """Generate certificates (router SANs: loopback + ``router_sans``) and passwords.

        Raises:
            RuntimeError: openssl is missing or a deploy script failed.
        """
        if shutil.which("openssl") is None:
            raise RuntimeError("openssl not found: run deploy/install-system-deps.sh (as root)")
        certs = directory / "certs"
        sans = [a for san in router_sans for a in ("-s", san)]
        _script("gen-certs.sh", "-o", str(certs), *sans)
        _script("gen-users.sh", "-o", str(directory), *ROLES)
        users_file = directory / "users.txt"
        passwords = dict(line.split(":", 1) for line in users_file.read_text().splitlines())
        return cls(certs=certs, users_file=users_file, passwords=passwords, zenoh_dir=directory / "zenoh")

    def router_argv(self, *listen: str) -> list[str]:
        """`rabic router` arguments: the deploy config, listening on ``listen``."""
        argv = ["router", "--config", str(ZENOH_DIR / "router.json5")]
        for endpoint in listen:
            argv += ["--listen", endpoint]
        for item in (
            _cfg(f"{TLS}/root_ca_certificate", str(self.certs / "ca.pem")),
            _cfg(f"{TLS}/listen_certificate", str(self.certs / "router.pem")),
            _cfg(f"{TLS}/listen_private_key", str(self.certs / "router.key")),
            _cfg(f"{USRPWD}/dictionary_file", str(self.users_file)),
        ):
            argv += ["--cfg", item]
        return argv

    def client_cfg(self, role: str, identity: Identity | None = None) -> list[str]:
        """``--cfg`` items for a client of ``role``: the site's certificate paths, and the
        user, password or certificate of ``identity`` where it gives one."""
        ident = identity or Identity()
        certs = ident.cert_dir or self.certs
        cert = ident.cert or role
        items = [
            _cfg(f"{TLS}/root_ca_certificate", str(self.certs / "ca.pem")),
            _cfg(f"{TLS}/connect_certificate", str(certs / f"{cert}.pem")),
            _cfg(f"{TLS}/connect_private_key", str(certs / f"{cert}.key")),
        ]
        if ident.user is not None:
            items.append(_cfg(f"{USRPWD}/user", ident.user))
        if ident.user is not None or ident.password is not None:
            password = (
                self.passwords.get(ident.user or role, "") if ident.password is None else ident.password
            )
            items.append(_cfg(f"{USRPWD}/password", password))
        return items

    def client_argv(self, role: str, connect: str, identity: Identity | None = None) -> list[str]:
        """Zenoh command-line options of a ``role`` process connecting to ``connect``."""
        argv = ["--config", str(self.zenoh_dir / f"{role}.json5"), "--connect", connect]
        for item in self.client_cfg(role, identity):
            argv += ["--cfg", item]
        return argv

    def client_options(
        self, role: str, connect: str, identity: Identity | None = None, extra_cfg: Sequence[str] = ()
    ) -> ZenohOptions:
        """The same as :meth:`client_argv`, for a session opened by the test itself."""
        items = [*self.client_cfg(role, identity), *extra_cfg]
        return ZenohOptions(
            config_file=str(self.zenoh_dir / f"{role}.json5"),
            connect=(connect,),
            cfg=tuple(parse_cfg_item(i) for i in items),
        )


def start_rabic(
    name: str,
    argv: Sequence[str],
    log_dir: Path,
    prefix: Sequence[str] = (),
    module: str = "rabic_cli.main",
) -> Proc:
    """Start ``[prefix...] python -m MODULE ARGV...`` (from the repository root) with its
    output in ``log_dir/NAME.log``. The caller stops it (:meth:`Proc.stop`), also on failure.
    """
    proc = Proc(name, [*prefix, sys.executable, "-m", module, *argv], log_dir / f"{name}.log", cwd=REPO)
    return proc.start()
