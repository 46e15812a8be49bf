"""Digital signatures of a report (PAdES baseline B, with pyHanko).

A report to be signed is rendered without its DRAFT marks and carries one visible signature field
per signatory (performed, checked, authorised), placed in the authorisation table's "Date and
signature" cells. :func:`sign` fills one field with a signature made with the key and certificate
the laboratory supplies, as an incremental update: every earlier signature stays valid, and the
bytes each one covers stay in the file. :func:`signatures` lists the signatures of a PDF and
whether each one is intact.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

from ..io.errors import InputError

# field name in the PDF of each signatory of the report
FIELDS = {"performed_by": "Performed by", "checked_by": "Checked by", "authorised_by": "Authorised by"}


def _pyhanko():
    with warnings.catch_warnings():                       # pyHanko still imports cryptography's DSA
        warnings.simplefilter("ignore")
        from pyhanko.pdf_utils.incremental_writer import IncrementalPdfFileWriter
        from pyhanko.sign import fields, signers
    return IncrementalPdfFileWriter, fields, signers


def add_fields(pdf: bytes, boxes: dict) -> bytes:
    """``pdf`` with an empty signature field for each ``key: (page, (x1, y1, x2, y2))`` of ``boxes``
    (PDF points, origin bottom left); field names from :data:`FIELDS`."""
    writer_cls, fields, _ = _pyhanko()
    w = writer_cls(io.BytesIO(pdf))
    for key, (page, box) in boxes.items():
        fields.append_signature_field(w, fields.SigFieldSpec(FIELDS[key], on_page=page, box=tuple(box),
                                                            empty_field_appearance=True))
    out = io.BytesIO()
    w.write(out)
    return out.getvalue()


def field_names(pdf: bytes) -> dict:
    """Signature fields of ``pdf``: name -> signed (bool)."""
    _, fields, _ = _pyhanko()
    from pyhanko.pdf_utils.reader import PdfFileReader
    return {name: value is not None for name, value, _ in fields.enumerate_sig_fields(PdfFileReader(io.BytesIO(pdf)))}


def sign(pdf: bytes, role: str, key_file, cert_file, chain_files=(), passphrase: bytes | None = None,
         name: str = "", location: str = "", reason: str = "", where="report PDF") -> bytes:
    """Sign the field of ``role`` (a key of :data:`FIELDS`) of ``pdf`` (named ``where`` in errors); returns the
    signed PDF."""
    writer_cls, fields, signers = _pyhanko()
    try:
        present = field_names(pdf)
    except Exception as exc:                              # pyHanko's reader names no file
        raise InputError(where, f"is not a readable PDF ({exc})", expected="the report PDF rigval wrote for signing",
                         hint="remove it, or name another file with --out") from None
    field = FIELDS[role]
    if field not in present:
        raise InputError(where, f"has no signature field {field!r}", field=role,
                         expected=f"one of {sorted(present) or 'none: render the report for signing first'}")
    if present[field]:
        raise InputError(where, f"{field!r} is signed already", field=role,
                         expected=f"an unsigned field: {sorted(k for k, v in present.items() if not v) or 'none left'}")
    for label, path in (("--key", key_file), ("--cert", cert_file), *(("--chain", c) for c in chain_files)):
        if not Path(path).is_file():
            raise InputError(path, "no such file", field=label, expected="a PEM or DER file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            signer = signers.SimpleSigner.load(str(key_file), str(cert_file), ca_chain_files=[str(c) for c in chain_files],
                                               key_passphrase=passphrase)
    except Exception as exc:                                # pyHanko names no file: say which were given
        raise InputError(key_file, f"the key and certificate could not be loaded ({exc})", field="--key / --cert",
                         expected="a private key (PEM or DER) and its X.509 certificate; --passphrase-env for an "
                                  "encrypted key") from None
    if signer is None:
        raise InputError(key_file, "the key and certificate could not be loaded", field="--key / --cert",
                         expected="a private key (PEM or DER) and its X.509 certificate; --passphrase-env for an "
                                  "encrypted key")
    meta = signers.PdfSignatureMetadata(field_name=field, md_algorithm="sha256",
                                        subfilter=fields.SigSeedSubFilter.PADES, name=name or None,
                                        location=location or None, reason=reason or f"{field} (ISO/IEC 17025 7.8.2.1 o)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = signers.sign_pdf(writer_cls(io.BytesIO(pdf)), meta, signer=signer)
    return out.getvalue()


def signatures(pdf: bytes) -> list[dict]:
    """Each signature of ``pdf``: field, signer (certificate subject), whether the bytes it covers are
    unchanged (``intact``) and whether it covers the whole file but later signatures' updates."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from pyhanko.pdf_utils.reader import PdfFileReader
        from pyhanko.sign.validation import validate_pdf_signature
        from pyhanko_certvalidator import ValidationContext
        reader = PdfFileReader(io.BytesIO(pdf))
        out = []
        for sig in reader.embedded_signatures:
            cert = sig.signer_cert
            status = validate_pdf_signature(sig, ValidationContext(trust_roots=[cert]))
            out.append({"field": sig.field_name, "signer": cert.subject.human_friendly, "intact": status.intact,
                        "valid": status.valid, "coverage": status.coverage.name,
                        "signed_at": str(sig.self_reported_timestamp or "")})
    return out
