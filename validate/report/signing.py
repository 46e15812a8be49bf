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
    (PDF points, origin bottom left); field names from :data:`FIELDS`.

    Parameters
    ----------
    pdf : bytes, the report.
    boxes : dict, signatory role -> ``(page index, (x1, y1, x2, y2))``.

    Returns
    -------
    bytes, the PDF with its fields.
    """
    writer_cls, fields, _ = _pyhanko()
    from pyhanko.pdf_utils import generic
    from pyhanko.pdf_utils.metadata.model import VENDOR
    w = writer_cls(io.BytesIO(pdf))
    # pyHanko writes its own name as the XMP producer of every update and appends it to the Info one: one
    # producer in both, as PDF/A asks, from this update on
    info = generic.DictionaryObject(dict(w.trailer["/Info"].get_object()) if "/Info" in w.trailer else {})
    info[generic.NameObject("/Producer")] = generic.TextStringObject(VENDOR)
    w.set_info(info)
    for key, (page, box) in boxes.items():
        fields.append_signature_field(w, fields.SigFieldSpec(FIELDS[key], on_page=page, box=tuple(box),
                                                            empty_field_appearance=True))
    out = io.BytesIO()
    w.write(out)
    return out.getvalue()


def field_names(pdf: bytes) -> dict:
    """The signature fields of a PDF and whether each is signed.

    Parameters
    ----------
    pdf : bytes

    Returns
    -------
    dict, field name -> signed (bool).
    """
    _, fields, _ = _pyhanko()
    from pyhanko.pdf_utils.reader import PdfFileReader
    return {name: value is not None for name, value, _ in fields.enumerate_sig_fields(PdfFileReader(io.BytesIO(pdf)))}


def _load_pem_or_der(path, load_pem, load_der, what: str, field: str, **kwargs):
    data = Path(path).read_bytes()
    for load in (load_pem, load_der):
        try:
            return load(data, **kwargs)
        except TypeError as exc:                          # an encrypted key without its passphrase, or v.v.
            raise InputError(path, f"the {what} could not be read ({exc})", field=field,
                             expected="--passphrase-env naming the key's passphrase when the key is encrypted, "
                                      "and only then") from None
        except ValueError:
            continue
    raise InputError(path, f"is not a readable {what}", field=field, expected=f"a {what} in PEM or DER")


def _key_kind(key) -> str:
    """'RSA 2048', 'EC secp256r1', 'Ed25519', ... of a private or public key."""
    curve = getattr(key, "curve", None)
    if curve is not None:
        return f"EC {curve.name}"
    size = getattr(key, "key_size", None)
    kind = type(key).__name__.lstrip("_").replace("PrivateKey", "").replace("PublicKey", "")
    return f"{kind} {size}" if size else kind


def check_credentials(key_file, cert_file, passphrase: bytes | None = None, *, when=None, name: str = ""):
    """Refuse a key and certificate that cannot make a valid signature, before anything is signed: the key
    must be the certificate's (its public key the certificate's, which also catches an RSA key with an EC
    certificate), the certificate valid at ``when`` (default now, UTC) and, where it states its key usage,
    allowed for digital signatures (or non-repudiation). ``name``: the signatory's printed name, which must be
    the certificate subject's common name where both are given.

    Parameters
    ----------
    key_file, cert_file : paths of the private key and the certificate (PEM or DER).
    passphrase : bytes, optional, the key's.
    when : datetime, optional, when the signature is made (UTC).
    name : str, the signatory's printed name.

    Returns
    -------
    str, the certificate subject's common name.

    Raises
    ------
    InputError
        Naming the file and what is wrong with it.
    """
    import datetime as dt
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization
    for label, path in (("--key", key_file), ("--cert", cert_file)):
        if not Path(path).is_file():
            raise InputError(path, "no such file", field=label, expected="a PEM or DER file")
    cert = _load_pem_or_der(cert_file, x509.load_pem_x509_certificate, x509.load_der_x509_certificate,
                            "X.509 certificate", "--cert")
    key = _load_pem_or_der(key_file, serialization.load_pem_private_key, serialization.load_der_private_key,
                           "private key", "--key", password=passphrase)
    spki = serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
    if key.public_key().public_bytes(*spki) != cert.public_key().public_bytes(*spki):
        raise InputError(key_file, f"is not the private key of the certificate {Path(cert_file).name} (key: "
                         f"{_key_kind(key)}; certificate: {_key_kind(cert.public_key())})", field="--key",
                         expected="the private key the certificate was issued for",
                         hint="a signature with another key would not verify")
    when = when or dt.datetime.now(dt.timezone.utc)
    start, end = cert.not_valid_before_utc, cert.not_valid_after_utc
    if not start <= when <= end:
        state = "expired on" if when > end else "not valid before"
        raise InputError(cert_file, f"the certificate {state} {(end if when > end else start):%Y-%m-%d %H:%M} UTC",
                         field="--cert", expected=f"a certificate valid at the signing time ({when:%Y-%m-%d %H:%M} "
                                                  "UTC)", hint="renew the certificate with the laboratory's CA")
    try:
        usage = cert.extensions.get_extension_for_class(x509.KeyUsage).value
    except x509.ExtensionNotFound:
        usage = None
    if usage is not None and not (usage.digital_signature or usage.content_commitment):
        raise InputError(cert_file, "the certificate's key usage does not allow digital signatures",
                         field="--cert", expected="keyUsage digitalSignature (or nonRepudiation)")
    cn = cert.subject.get_attributes_for_oid(x509.oid.NameOID.COMMON_NAME)
    subject = str(cn[0].value) if cn else cert.subject.rfc4514_string()
    if name and " ".join(name.split()).casefold() != " ".join(subject.split()).casefold():
        raise InputError(cert_file, f"the certificate is {subject!r}'s, while the report names {name!r}",
                         field="--cert", expected=f"the certificate of {name!r}, the signatory the report prints",
                         hint="sign with that person's certificate, or correct the name in a reissue")
    return subject


def check_order(role: str, order, present: dict, where="report PDF") -> None:
    """Refuse ``role`` while the field of a signatory before it in ``order`` is unsigned; ``present``: field
    name -> signed (bool), as :func:`field_names` gives it (every field unsigned for a report not yet rendered).

    Parameters
    ----------
    role : str, the signatory's role (a key of :data:`FIELDS`).
    order : sequence of roles, in the order they sign.
    present : dict, field name -> signed.
    where : str, the file's name in the error.
    """
    if role not in order:
        return
    waiting = [FIELDS[r] for r in order[:list(order).index(role)] if present.get(FIELDS[r]) is False]
    if waiting:
        raise InputError(where, f"{FIELDS[role]!r} signs after {', '.join(map(repr, waiting))}", field=role,
                         expected=f"the signatories in the plan's order: {', '.join(FIELDS[r] for r in order)}",
                         hint=f"sign {waiting[0]!r} first")


def sign(pdf: bytes, role: str, key_file, cert_file, chain_files=(), passphrase: bytes | None = None,
         name: str = "", location: str = "", reason: str = "", where="report PDF", order=(),
         tsa_url: str | None = None) -> bytes:
    """Sign the field of ``role`` (a key of :data:`FIELDS`) of ``pdf`` (named ``where`` in errors); returns the
    signed PDF. ``order``: the signatories' roles in the order they sign (the plan's); a role is refused
    while a field of an earlier one is unsigned. The credentials are checked first
    (:func:`check_credentials`); ``name`` is the printed name, checked against the certificate.
    ``tsa_url``: an RFC 3161 time-stamping authority (HTTP) whose token over the signature is embedded in it
    (PAdES B-T); without one the signing time is the signer's clock, and the appearance says so.

    Parameters
    ----------
    pdf : bytes, the report.
    role : str
    key_file, cert_file : paths of the private key and the certificate.
    chain_files : paths of the certificates between it and its root.
    passphrase : bytes, optional.
    name, location, reason : str, printed in the signature and its appearance.
    where : str, the file's name in errors.
    order : sequence of roles.
    tsa_url : str, optional.

    Returns
    -------
    bytes, the signed PDF (an incremental update of ``pdf``).
    """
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
    check_order(role, order, present, where)
    for path in chain_files:
        if not Path(path).is_file():
            raise InputError(path, "no such file", field="--chain", expected="a PEM or DER file")
    subject = check_credentials(key_file, cert_file, passphrase, name=name)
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
                                        subfilter=fields.SigSeedSubFilter.PADES, name=name or subject,
                                        location=location or None, reason=reason or f"{field} (ISO/IEC 17025 7.8.2.1 o)")
    timestamper = None
    if tsa_url:
        from pyhanko.sign import timestamps
        timestamper = timestamps.HTTPTimeStamper(tsa_url, timeout=30)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out = signers.PdfSigner(meta, signer=signer, stamp_style=_stamp_style(tsa_url), timestamper=timestamper
                                    ).sign_pdf(writer_cls(io.BytesIO(pdf)))
    except Exception as exc:
        if timestamper is None:
            raise
        raise InputError(tsa_url, f"no time-stamp token from the time-stamping authority ({exc})", field="--tsa",
                         expected="the HTTP address of an RFC 3161 time-stamping authority that answers",
                         hint="check the address and the network, or sign without --tsa (the signer's clock)") from None
    return out.getvalue()


def _stamp_style(tsa_url: str | None = None):
    """The visible signature: who signed and when, in an embedded font (the file stays PDF/A), with no
    artwork over the text. The time is the signer's clock; with a time-stamping authority the appearance
    names it (its token, embedded in the signature, holds the authority's time)."""
    import matplotlib
    from pyhanko import stamp
    from pyhanko.pdf_utils.font.opentype import GlyphAccumulatorFactory
    from pyhanko.pdf_utils.text import TextBoxStyle
    # shipped with matplotlib; 1000 units per em, the glyph space pyHanko writes its widths in
    font = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "STIXGeneral.ttf"
    when = f"time-stamped by {tsa_url}".replace("%", "%%") if tsa_url else "signer's clock"
    return stamp.TextStampStyle(stamp_text=f"Signed by %(signer)s\nsigned at %(ts)s ({when})",
                                text_box_style=TextBoxStyle(font=GlyphAccumulatorFactory(str(font), font_size=8),
                                                            font_size=8),
                                background=None, border_width=1, timestamp_format="%Y-%m-%d %H:%M:%S %Z")


def signatures(pdf: bytes) -> list[dict]:
    """Each signature of ``pdf``: field, signer (certificate subject), whether the bytes it covers are
    unchanged (``intact``) and whether it covers the whole file but later signatures' updates.

    Parameters
    ----------
    pdf : bytes

    Returns
    -------
    list of dict, one per signature, in the file's order.
    """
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
                        "signed_at": str(sig.self_reported_timestamp or ""), "time_stamped_at": _token_time(sig)})
    return out


def _token_time(sig) -> str:
    """The time an RFC 3161 token embedded in the signature states (the authority's clock), or ""."""
    unsigned = sig.signer_info["unsigned_attrs"]
    for attr in (unsigned if unsigned.native is not None else []):
        if attr["type"].native == "signature_time_stamp_token":
            token = attr["values"][0]["content"]
            return str(token["encap_content_info"]["content"].parsed["gen_time"].native)
    return ""
