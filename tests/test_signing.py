"""Digital signatures of reports: PAdES signatures made with pyHanko, checked with OpenSSL."""

import io
from pathlib import Path

import pytest
from helpers import openssl_verifies, signing_identity

from rigval.io import InputError
from rigval.report.render import render_pdf
from rigval.report.signing import FIELDS, field_names, sign, signatures

PAGE = """<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>t</title></head><body>
<h1>Report T-1</h1><table><tr><th>Authorised by</th><td id="sig-authorised_by" style="height: 3em; width: 60%">x</td></tr>
<tr><th>Checked by</th><td id="sig-checked_by" style="height: 3em; width: 60%">x</td></tr></table></body></html>"""


@pytest.fixture(scope="module")
def unsigned():
    return render_pdf(PAGE, [("result.json", b'{"a": 1}', "Data")], signature_fields=True)


def test_a_report_for_signing_carries_a_visible_field_per_signature_cell(unsigned):
    from pypdf import PdfReader
    assert field_names(unsigned) == {"Authorised by": False, "Checked by": False}
    reader = PdfReader(io.BytesIO(unsigned))
    widgets = [a.get_object() for a in reader.pages[0]["/Annots"]]
    boxes = {w["/T"]: [float(x) for x in w["/Rect"]] for w in widgets}
    width, height = (float(x) for x in reader.pages[0].mediabox[2:])
    for name, (x1, y1, x2, y2) in boxes.items():
        assert 0 < x1 < x2 <= width and 0 < y1 < y2 <= height and y2 - y1 > 10, (name, boxes[name])
    # the authorised-by cell is above the checked-by cell on the page
    assert boxes["Authorised by"][1] > boxes["Checked by"][1]
    assert 'pdfaid:part="3"' in reader.xmp_metadata.stream.get_data().decode()


def test_two_signatures_each_verify_with_openssl_and_a_changed_byte_breaks_them(unsigned, tmp_path):
    key, cert = signing_identity(tmp_path, "C. Head", passphrase=b"secret")
    once = sign(unsigned, "authorised_by", key, cert, passphrase=b"secret", name="C. Head")
    key2, cert2 = signing_identity(tmp_path / "..", "B. Reviewer")
    twice = sign(once, "checked_by", key2, cert2)
    assert twice.startswith(once), "the second signature must be an incremental update"
    assert field_names(twice) == {"Authorised by": True, "Checked by": True}
    found = {s["field"]: s for s in signatures(twice)}
    assert found["Authorised by"]["intact"] and found["Checked by"]["intact"]
    assert "C. Head" in found["Authorised by"]["signer"] and found["Checked by"]["coverage"] == "ENTIRE_FILE"
    assert openssl_verifies(twice, "Authorised by", cert, tmp_path)
    assert openssl_verifies(twice, "Checked by", cert2, tmp_path)
    assert not openssl_verifies(twice, "Checked by", cert, tmp_path), "the wrong certificate must not verify"
    i = twice.index(b"Report T-1") if b"Report T-1" in twice else len(once) // 2
    tampered = twice[:i] + bytes([twice[i] ^ 1]) + twice[i + 1:]
    assert not openssl_verifies(tampered, "Authorised by", cert, tmp_path)


def test_a_signed_field_a_missing_field_and_a_wrong_key_are_clear_errors(unsigned, tmp_path):
    key, cert = signing_identity(tmp_path)
    once = sign(unsigned, "authorised_by", key, cert)
    with pytest.raises(InputError, match="signed already"):
        sign(once, "authorised_by", key, cert)
    with pytest.raises(InputError, match="no signature field 'Performed by'"):
        sign(once, "performed_by", key, cert)
    (tmp_path / "junk.pem").write_text("not a key")
    with pytest.raises(InputError, match="is not a readable private key") as exc:
        sign(unsigned, "checked_by", tmp_path / "junk.pem", cert)
    assert exc.value.field == "--key"
    with pytest.raises(InputError, match="no such file"):
        sign(unsigned, "checked_by", tmp_path / "missing.pem", cert)
    with pytest.raises(InputError, match="not a readable PDF"):
        sign(b"%PDF-1.7 truncated", "checked_by", key, cert, where="x.pdf")
    assert set(FIELDS.values()) >= set(field_names(unsigned))


@pytest.mark.parametrize("case, match", [
    ("another key", "is not the private key of the certificate"),
    ("rsa key, ec certificate", "(key: RSA 2048; certificate: EC secp256r1)"),
    ("expired", "the certificate expired on 2026-03-02"),
    ("not yet valid", "the certificate not valid before 2099-01-01"),
    ("encipherment only", "does not allow digital signatures"),
    ("someone else's", "the certificate is 'D. Other''s, while the report names 'C. Head'"),
])
def test_credentials_that_cannot_make_a_valid_signature_are_refused_before_signing(unsigned, tmp_path, case, match):
    """Each would have given an invalid signature (or one a verifier rejects): refused by name, before pyHanko
    is asked to sign, naming the file."""
    key, cert = signing_identity(tmp_path, prefix="good")
    if case == "another key":
        key, _ = signing_identity(tmp_path, prefix="other")
    elif case == "rsa key, ec certificate":
        _, cert = signing_identity(tmp_path, kind="ec", prefix="ec")
    elif case == "expired":
        key, cert = signing_identity(tmp_path, valid_from=(2026, 1, 1), days=60, prefix="old")
    elif case == "not yet valid":
        key, cert = signing_identity(tmp_path, valid_from=(2099, 1, 1), prefix="future")
    elif case == "encipherment only":
        key, cert = signing_identity(tmp_path, signing_usage=False, prefix="enc")
    elif case == "someone else's":
        key, cert = signing_identity(tmp_path, "D. Other", prefix="else")
    with pytest.raises(InputError, match=match.replace("(", r"\(").replace(")", r"\)")) as exc:
        sign(unsigned, "authorised_by", key, cert, name="C. Head")
    assert exc.value.field in ("--key", "--cert")


def test_an_ec_key_with_its_certificate_signs_and_verifies(unsigned, tmp_path):
    key, cert = signing_identity(tmp_path, kind="ec")
    signed = sign(unsigned, "authorised_by", key, cert, name="c.  head")      # the name up to case and spaces
    assert signatures(signed)[0]["intact"] and openssl_verifies(signed, "Authorised by", cert, tmp_path)


def test_signatories_sign_in_the_plans_order(unsigned, tmp_path):
    key, cert = signing_identity(tmp_path)
    with pytest.raises(InputError, match="'Authorised by' signs after 'Checked by'"):
        sign(unsigned, "authorised_by", key, cert, order=("checked_by", "authorised_by"))
    once = sign(unsigned, "checked_by", key, cert, order=("checked_by", "authorised_by"))
    assert field_names(sign(once, "authorised_by", key, cert, order=("checked_by", "authorised_by"))) == \
        {"Authorised by": True, "Checked by": True}


def _fonts_without_a_font_file(pdf: bytes) -> set:
    """Every font dictionary reachable from the catalogue and the pages (appearance streams included) whose
    glyphs are not embedded (pikepdf, independently of the PDF engine and the signing library)."""
    import pikepdf
    doc = pikepdf.open(io.BytesIO(pdf))
    seen, bad = set(), set()

    def walk(o, depth=0):
        if depth > 40:
            return
        if isinstance(o, (pikepdf.Dictionary, pikepdf.Stream)):
            if o.is_indirect:
                if o.objgen in seen:
                    return
                seen.add(o.objgen)
            if "/BaseFont" in o and o.get("/Subtype") != "/Type3":
                fd = o.DescendantFonts[0].get("/FontDescriptor") if o.get("/Subtype") == "/Type0" else \
                    o.get("/FontDescriptor")
                if fd is None or not any(k in fd for k in ("/FontFile", "/FontFile2", "/FontFile3")):
                    bad.add(str(o.BaseFont))
            for k in list(o.keys()):
                if k not in ("/Parent", "/P"):
                    walk(o[k], depth + 1)
        elif isinstance(o, pikepdf.Array):
            for x in o:
                walk(x, depth + 1)
    walk(doc.Root)
    return bad


def test_a_signed_report_stays_pdf_a_with_its_fonts_embedded_and_one_producer(unsigned, tmp_path):
    import pikepdf
    key, cert = signing_identity(tmp_path)
    key2, cert2 = signing_identity(tmp_path, "B. Reviewer", prefix="second")
    signed = sign(sign(unsigned, "authorised_by", key, cert), "checked_by", key2, cert2)
    assert _fonts_without_a_font_file(signed) == set()
    doc = pikepdf.open(io.BytesIO(signed))
    with doc.open_metadata() as xmp:
        assert xmp.get("pdf:Producer") == str(doc.docinfo["/Producer"]) and xmp.get("pdfaid:part") == "3"
    assert all(openssl_verifies(signed, f, c, tmp_path) for f, c in (("Authorised by", cert), ("Checked by", cert2)))


def test_a_signature_time_stamped_by_an_authority_carries_its_token(unsigned, tmp_path):
    """With --tsa, the signature embeds an RFC 3161 token that OpenSSL's time-stamping authority made (PAdES
    B-T): pyHanko finds it and validates it against the authority's certificate, OpenSSL still verifies the
    signature, and the appearance names the authority. An authority that does not answer is a clear error."""
    import datetime as dt
    import warnings
    from helpers import openssl_tsa
    key, cert = signing_identity(tmp_path)
    with openssl_tsa(tmp_path) as (url, tsa_cert):
        stamped = sign(unsigned, "authorised_by", key, cert, tsa_url=url)
    found = {s["field"]: s for s in signatures(stamped)}["Authorised by"]
    assert found["intact"] and found["time_stamped_at"]
    token_time = dt.datetime.fromisoformat(found["time_stamped_at"])
    assert abs((token_time - dt.datetime.now(dt.timezone.utc)).total_seconds()) < 600
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from asn1crypto import pem, x509
        from pyhanko.pdf_utils.reader import PdfFileReader
        from pyhanko.sign.validation import validate_pdf_signature
        from pyhanko_certvalidator import ValidationContext
        roots = [x509.Certificate.load(pem.unarmor(Path(p).read_bytes())[2]) for p in (cert, tsa_cert)]
        sig = PdfFileReader(io.BytesIO(stamped)).embedded_signatures[0]
        status = validate_pdf_signature(sig, ValidationContext(trust_roots=roots),
                                        ts_validation_context=ValidationContext(trust_roots=roots))
    assert status.intact and status.timestamp_validity is not None and status.timestamp_validity.valid
    assert status.timestamp_validity.intact and "Time-Stamping Authority" in \
        status.timestamp_validity.signing_cert.subject.human_friendly
    assert openssl_verifies(stamped, "Authorised by", cert, tmp_path)
    assert f"(time-stamped by {url})" in _appearance_text(stamped)
    plain = sign(unsigned, "authorised_by", key, cert)
    assert "(signer's clock)" in _appearance_text(plain) and signatures(plain)[0]["time_stamped_at"] == ""
    with pytest.raises(InputError, match="no time-stamp token from the time-stamping authority") as err:
        sign(unsigned, "authorised_by", key, cert, tsa_url=url)          # the authority has stopped
    assert err.value.field == "--tsa"


def _appearance_text(pdf: bytes) -> str:
    """The text the signature appearances show: the /ActualText of their form XObjects' spans (a PDF
    string, its octal escapes decoded), one line each."""
    import re
    from pypdf import PdfReader
    out = []
    for annot in PdfReader(io.BytesIO(pdf)).pages[0].get("/Annots", []):
        ap = annot.get_object().get("/AP")
        stack = [ap["/N"].get_object()] if ap is not None else []
        while stack:
            x = stack.pop()
            for text in re.findall(rb"/ActualText \((.*?)\)\s*>>", x.get_data(), re.S):
                out.append(re.sub(rb"\\([0-7]{3})", lambda m: bytes([int(m.group(1), 8)]), text).decode("latin-1"))
            for res in (x.get("/Resources", {}).get("/XObject", {}) or {}).values():
                stack.append(res.get_object())
    return "\n".join(out)
