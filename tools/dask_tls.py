"""Certificates for a Dask cluster that only its own machines can use (TLS, both ways).

A Dask scheduler runs whatever code a client submits, and its workers run it: a scheduler
open on the network is a remote shell for anyone who can reach it. With TLS and a private
certificate authority, the scheduler, the workers and the client each present a
certificate signed by that authority and accept only peers that do (Dask checks both ends
against ``--tls-ca-file``), so nobody without a certificate you issued can connect, and
the traffic is encrypted.

    python tools/dask_tls.py tls/              # ca.pem, ca-key.pem (keep it), and a
                                               # certificate + key per role: scheduler,
                                               # worker, client (copy each where it is used)

It runs ``openssl`` (elliptic-curve P-256 keys, valid for ``--days``) and prints the
commands that use the files. Copy ``ca.pem`` and a role's ``<role>.pem`` and
``<role>-key.pem`` to each machine of that role; ``ca-key.pem`` stays with you.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROLES = ("scheduler", "worker", "client")
#: Leaf certificates: no authority of their own, good for either end of a connection.
LEAF_EXTENSIONS = (
    "basicConstraints=critical,CA:FALSE\n"
    "keyUsage=critical,digitalSignature,keyEncipherment\n"
    "extendedKeyUsage=serverAuth,clientAuth\n"
)
KEY = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True, text=True)


def make(directory: Path, days: int = 365, roles: tuple[str, ...] = ROLES) -> dict[str, Path]:
    """Writes a CA and one signed certificate and key per role into ``directory``;
    returns the paths by name (``ca``, ``<role>``, ``<role>-key``)."""
    if shutil.which("openssl") is None:
        raise SystemExit("openssl is not installed (Debian: apt-get install openssl)")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    out = {"ca": d / "ca.pem", "ca-key": d / "ca-key.pem"}
    subj = "/CN=replication-dask-ca"
    _openssl("req", "-x509", *KEY, "-keyout", str(out["ca-key"]), "-out", str(out["ca"]),
             "-days", str(days), "-subj", subj)  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        ext = Path(tmp) / "leaf.ext"
        ext.write_text(LEAF_EXTENSIONS)
        for role in roles:
            cert, key, csr = d / f"{role}.pem", d / f"{role}-key.pem", Path(tmp) / f"{role}.csr"
            _openssl("req", *KEY, "-keyout", str(key), "-out", str(csr), "-subj", f"/CN={role}")
            _openssl("x509", "-req", "-in", str(csr), "-CA", str(out["ca"]), "-CAkey",
                     str(out["ca-key"]), "-CAcreateserial", "-out", str(cert), "-days",
                     str(days), "-extfile", str(ext))  # fmt: skip
            out[role], out[f"{role}-key"] = cert, key
    for p in d.glob("*-key.pem"):
        p.chmod(0o600)
    return out


def usage(d: Path) -> str:
    """The commands that use the files of :func:`make`."""
    tls = f"--tls-ca-file {d}/ca.pem"
    return (
        f"dask scheduler --protocol tls --host 0.0.0.0 {tls} "
        f"--tls-cert {d}/scheduler.pem --tls-key {d}/scheduler-key.pem\n"
        f"dask worker tls://<scheduler host>:8786 --nthreads 1 {tls} "
        f"--tls-cert {d}/worker.pem --tls-key {d}/worker-key.pem\n"
        f"export DASK_SCHEDULER=tls://<scheduler host>:8786\n"
        f"export DASK_DISTRIBUTED__COMM__TLS__CA_FILE={d}/ca.pem\n"
        f"export DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT={d}/client.pem\n"
        f"export DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY={d}/client-key.pem\n"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("directory", type=Path, help="where to write the certificates")
    ap.add_argument("--days", type=int, default=365, help="validity, days")
    args = ap.parse_args(argv)
    make(args.directory, args.days)
    print(usage(args.directory.resolve()), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
