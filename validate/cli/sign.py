"""``rigval sign``: sign a saved run's report digitally (PAdES) with the laboratory's certificate."""

from __future__ import annotations

from pathlib import Path

from ..io.errors import InputError
from .common import EXIT_OK, history_args, recording_history


def add_parser(sub) -> None:
    sg = sub.add_parser("sign", help="sign a saved run's report digitally (PAdES) with the laboratory's certificate",
                        description="Sign the report of a saved acceptance run for one signatory (performed, "
                                    "checked or authorised). The first signature renders the issue to be signed, "
                                    "without its DRAFT marks and with a visible signature field per signatory, "
                                    "into RUN/report-signed.pdf; each later signature is added to that file as an "
                                    "incremental update, so earlier signatures stay valid. The key and certificate "
                                    "are the laboratory's (PEM or DER); the signature is PAdES baseline B (SHA-256).",
                        epilog="Example: rigval sign rigval-acceptance/RV-20261212-101500-1A2B3C --role authorised_by "
                               "--key signer.key.pem --cert signer.cert.pem --passphrase-env SIGNER_PASSPHRASE")
    sg.add_argument("run", help="folder written by 'rigval acceptance'")
    sg.add_argument("--role", required=True, choices=["performed_by", "checked_by", "authorised_by"],
                    help="which signatory signs")
    sg.add_argument("--key", required=True, help="the signer's private key (PEM or DER)")
    sg.add_argument("--cert", required=True, help="the signer's X.509 certificate (PEM or DER)")
    sg.add_argument("--chain", action="append", metavar="CERT", help="an intermediate certificate (repeatable)")
    sg.add_argument("--passphrase-env", metavar="VAR", help="environment variable holding the key's passphrase")
    sg.add_argument("--name", help="the signer's name in the signature (default: the report's signatory)")
    sg.add_argument("--location", help="where the report was signed")
    sg.add_argument("--tsa", metavar="URL", help="an RFC 3161 time-stamping authority (HTTP): its token over the "
                    "signature is embedded (PAdES B-T); without it the signing time is the signer's clock")
    sg.add_argument("--out", help="signed PDF (default RUN/report-signed.pdf)")
    sg.add_argument("--no-history", action="store_true", help="do not record the signed report in the history")
    history_args(sg)
    sg.set_defaults(func=run)


def run(args) -> int:
    """Sign a saved run's report: the first signature renders the issue for signing (no DRAFT mark, one
    signature field per signatory) into RUN/report-signed.pdf; later ones add theirs to that file."""
    import os
    from ..io.errors import atomic_write
    from ..protocols.acceptance import Acceptance
    from ..report.content import signatories
    from ..report.issue import write_reports
    from ..report.signing import FIELDS, check_credentials, check_order, sign
    run = Path(args.run)
    acc = Acceptance.load(run)
    out = Path(args.out) if args.out else run / "report-signed.pdf"
    passphrase = None
    if args.passphrase_env:
        if args.passphrase_env not in os.environ:
            raise InputError(args.passphrase_env, "is not set", field="--passphrase-env",
                             expected="the name of an environment variable holding the key's passphrase")
        passphrase = os.environ[args.passphrase_env].encode()
    people = signatories(acc.plan, acc.info)
    names = {s["key"]: s["name"] for s in people}
    order = [s["key"] for s in people]
    if not out.exists():                             # nobody has signed: only the first may, before any rendering
        check_order(args.role, order, {FIELDS[r]: False for r in order}, out)
    subject = check_credentials(args.key, args.cert, passphrase, name=args.name or names.get(args.role, ""))
    if out.exists():
        unsigned = out.read_bytes()
        if not (args.name or names.get(args.role)):
            raise InputError(out, f"prints no name for {FIELDS[args.role]!r}, while the signature would read "
                             f"{subject!r}", field=args.role, expected="a signatory named in the report",
                             hint=f"reissue the report naming the signatory (rigval report {run} --force --reason "
                                  f"... --{args.role.replace('_', '-')} NAME), then sign it")
    else:
        if not names.get(args.role):                 # the first signatory's name is the certificate's
            acc.info = {**acc.info, "sign": {**(acc.info.get("sign") or {}), args.role: args.name or subject}}
        tmp = out.with_name(out.name + ".unsigned")
        write_reports(run, None, tmp, True, final=True, acc=acc)
        unsigned = tmp.read_bytes()
        tmp.unlink()
        names = {s["key"]: s["name"] for s in signatories(acc.plan, acc.info)}
    signed = sign(unsigned, args.role, args.key, args.cert, args.chain or (), passphrase,
                  name=args.name or names.get(args.role, ""), location=args.location or "", where=out,
                  order=order, tsa_url=args.tsa)
    with atomic_write(out, "wb", overwrite=True) as fh:
        fh.write(signed)
    history = None if args.no_history else recording_history(args)
    if history is not None:
        history.record_report(acc.info["report_id"], int(acc.info.get("revision", 1)), "signed", out,
                              acc.info.get("issued", ""))
    print(f"report {acc.info['report_id']} revision {acc.info.get('revision', 1)} signed ({args.role}): {out}")
    return EXIT_OK
