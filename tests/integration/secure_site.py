"""A secured Zenoh site for the tests, built from ``deploy/`` as a deployment would be.

Certificates come from ``deploy/gen-certs.sh``; the users dictionary gets a random
password per role; the router and every role use the ``deploy/zenoh/*.json5`` files
unchanged, with the site's values (certificate paths, password, endpoints) given on the
command line (``--cfg KEY:VALUE``, ``--listen``, ``--connect``), the way a site overrides
the shipped files.
"""

from __future__ import annotations

import json
import os
import secrets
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


@dataclass(frozen=True, slots=True)
class Identity:
    """What a client presents instead of its role's own credentials (None: its own).

    Attributes:
        user: user name.
        password: password (None: the site's password of ``user``).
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
    """

    certs: Path
    users_file: Path
    passwords: dict[str, str]

    @classmethod
    def create(cls, directory: Path, router_sans: Sequence[str] = ()) -> SecureSite:
        """Generate certificates (router SANs: loopback + ``router_sans``) and passwords.

        Raises:
            RuntimeError: openssl is missing or gen-certs.sh failed.
        """
        if shutil.which("openssl") is None:
            raise RuntimeError("openssl not found: run deploy/install-system-deps.sh (as root)")
        certs = directory / "certs"
        argv = [str(DEPLOY / "gen-certs.sh"), "-o", str(certs)]
        for san in router_sans:
            argv += ["-s", san]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False)
        if done.returncode != 0:
            raise RuntimeError(f"gen-certs.sh failed ({done.returncode}):\n{done.stdout}{done.stderr}")
        passwords = {role: secrets.token_urlsafe(18) for role in ROLES}
        users_file = directory / "users.txt"
        users_file.write_text("".join(f"{r}:{p}\n" for r, p in passwords.items()))
        users_file.chmod(0o600)
        return cls(certs=certs, users_file=users_file, passwords=passwords)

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
        """``--cfg`` items for a client of ``role``: its own user, password and certificate,
        or those of ``identity`` where it says so."""
        ident = identity or Identity()
        certs = ident.cert_dir or self.certs
        cert = ident.cert or role
        user = ident.user or role
        password = self.passwords.get(user, "") if ident.password is None else ident.password
        return [
            _cfg(f"{TLS}/root_ca_certificate", str(self.certs / "ca.pem")),
            _cfg(f"{TLS}/connect_certificate", str(certs / f"{cert}.pem")),
            _cfg(f"{TLS}/connect_private_key", str(certs / f"{cert}.key")),
            _cfg(f"{USRPWD}/user", user),
            _cfg(f"{USRPWD}/password", password),
        ]

    def client_argv(self, role: str, connect: str, identity: Identity | None = None) -> list[str]:
        """Zenoh command-line options of a ``role`` process connecting to ``connect``."""
        argv = ["--config", str(ZENOH_DIR / f"{role}.json5"), "--connect", connect]
        for item in self.client_cfg(role, identity):
            argv += ["--cfg", item]
        return argv

    def client_options(
        self, role: str, connect: str, identity: Identity | None = None, extra_cfg: Sequence[str] = ()
    ) -> ZenohOptions:
        """The same as :meth:`client_argv`, for a session opened by the test itself."""
        items = [*self.client_cfg(role, identity), *extra_cfg]
        return ZenohOptions(
            config_file=str(ZENOH_DIR / f"{role}.json5"),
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
    log_path = log_dir / f"{name}.log"
    with open(log_path, "w") as fh:
        popen = subprocess.Popen(
            [*prefix, sys.executable, "-m", module, *argv],
            stdout=fh,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=REPO,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    return Proc(name, popen, log_path)
