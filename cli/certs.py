"""`gmpcc certs DIR [--san HOST_OR_IP ...] [--days N] [--force]`: a private CA and one certificate
per identity for the secure placements (deploy/secure/*.yaml, docs/security.md).

Writes DIR/ca.pem, DIR/ca.key and, for each identity (robot_bridge, predictor, guidance, mpcc,
detector, operator, observer), DIR/<identity>.pem and DIR/<identity>.key: CN = the identity,
subject alternative names localhost, 127.0.0.1 and every --san (the addresses or host names the
services are reached at: the robot's and the laptop's for the split). Keys are mode 0600. An
existing, non-empty DIR is refused unless --force (a new CA locks out every host that still
holds the old certificates). `--reissue NAME` (repeatable) renews only those identities'
certificates and keys under the CA already in DIR (a key to replace, a certificate near its
end); the other files are kept.

Copy to each host only what it needs: ca.pem and the .pem/.key of the identities it runs
(never ca.key, which stays on the machine that makes certificates).
"""
from __future__ import annotations

import argparse
import sys

from common.config import ConfigError
from common.security import IDENTITIES


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", metavar="DIR", help="folder to write the CA and the certificates into")
    p.add_argument("--san", action="append", default=[], metavar="HOST_OR_IP",
                   help="a further subject alternative name of every certificate (repeatable), "
                        "e.g. --san 10.213.0.1 --san 10.213.0.2")
    p.add_argument("--days", type=float, default=365.0, metavar="N",
                   help="validity of the identities' certificates in days (default %(default)s; "
                        "the CA's is twice that)")
    p.add_argument("--force", action="store_true", help="replace the files of an existing DIR")
    p.add_argument("--reissue", action="append", default=[], metavar="NAME",
                   help="renew only this identity's certificate and key, signed by DIR/ca.key "
                        "(repeatable)")


def run(args: argparse.Namespace) -> int:
    from common import certs

    if not args.days > 0:
        print("gmpcc certs: --days must be positive", file=sys.stderr)
        return 2
    unknown = [n for n in args.reissue if n not in IDENTITIES]
    if unknown:
        print(f"gmpcc certs: unknown identity {', '.join(unknown)} (known: "
              f"{', '.join(IDENTITIES)})", file=sys.stderr)
        return 2
    try:
        if args.reissue:
            written = certs.reissue(args.dir, tuple(args.reissue), sans=tuple(args.san),
                                    days=args.days)
        else:
            written = certs.make_certs(args.dir, IDENTITIES, sans=tuple(args.san), days=args.days,
                                       force=args.force)
    except (FileExistsError, ConfigError) as exc:
        print(f"gmpcc certs: {exc}", file=sys.stderr)
        return 2
    for path in written:
        print(path)
    what = (f"renewed {', '.join(args.reissue)}" if args.reissue else "subject alternative names "
            + ", ".join(dict.fromkeys((*certs.DEFAULT_SANS, *args.san))))
    print(f"gmpcc certs: {len(written)} files in {args.dir}; {what}", file=sys.stderr)
    return 0
