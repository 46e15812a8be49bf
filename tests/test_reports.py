import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import chromium, open_in_browser, run_cli

ROOT = Path(__file__).resolve().parents[1]
EVIL = "<script>alert(1)</script>"
TEST_DATE = "2026-12-01T09:30:00+01:00"


def rigval_process(*args, cwd=None, **kw):
    """``python -m rigval ARGS`` in a process of its own."""
    return subprocess.run([sys.executable, "-m", "rigval", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, **kw)


rigval = run_cli        # the report and signing commands in this process: no process start per call


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("acc") / "run"
    env = {**os.environ, "RIGVAL_HISTORY": str(out.parent / "history.sqlite")}   # never the working folder's
    r = rigval_process("acceptance", "--out", out, "--operator", EVIL, "--lab", "Lab & Co <test>", "--date", TEST_DATE,
               "--received", "2026-11-20", "--checked-by", "B. Reviewer", "--authorised-by", "C. Head", env=env)
    assert r.returncode == 0 and "CONFORMS" in r.stdout, r.stdout + r.stderr
    return out


@pytest.mark.slow
def test_html_renders_in_a_real_headless_browser_without_errors(run, tmp_path):
    page = open_in_browser(run / "report.html", tmp_path)
    assert page["images"] >= 8 and page["broken"] == 0 and page["errors"] == [], page
    assert page["scripts"] == 0 and page["screen_std"] > 0.05, "the first screen is blank"


def _report_id(html: str) -> str:
    return re.search(r"Report <strong>([^<]+)</strong>", html).group(1)


@pytest.mark.slow
def test_pdf_has_id_and_page_numbers_on_every_page_verdicts_first_and_vector_figures(run):
    """Every page carries the report id and "Page i of n"; page 1 states the verdicts; every figure is SVG in
    the HTML and vector graphics in the PDF: no page draws a raster image."""
    from pypdf import PdfReader
    html = (run / "report.html").read_text()
    report_id = _report_id(html)
    n_figures = html.count("data:image/svg+xml;base64,")
    assert "data:image/png" not in html
    reader = PdfReader(str(run / "report.pdf"))
    n = len(reader.pages)
    text = ""
    for i, page in enumerate(reader.pages, start=1):
        page_text = page.extract_text()
        assert report_id in page_text, i
        assert f"Page {i} of {n}" in page_text, i
        xobjects = page["/Resources"].get("/XObject", {})
        content = page.get_contents().get_data().decode("latin-1")
        rasters = [k for k, v in xobjects.items() if v.get_object().get("/Subtype") == "/Image"
                   and re.search(re.escape(k) + r"\s+Do", content)]
        assert rasters == [], f"page {i} draws raster images {rasters}"
        text += page_text
    first = reader.pages[0].extract_text()
    assert "Overall statement of conformity" in first and "Criterion" in first and "Statement" in first
    assert re.search(r"CONFORMS|DOES NOT CONFORM|INCONCLUSIVE", first)
    assert n_figures >= 8
    for k in range(1, n_figures + 1):
        assert f"Figure {k}." in text, k


def _squeezed(text: str) -> str:
    return re.sub(r"\s+", "", text)


def _table_headers(html: str) -> list[list[str]]:
    """The header cells of every table with a header row, in document order, as text."""
    import html as h
    out = []
    for thead in re.findall(r"<thead>(.*?)</thead>", html, flags=re.S):
        out.append([h.unescape(re.sub(r"<[^>]+>", "", c)) for c in re.findall(r"<th>(.*?)</th>", thead, flags=re.S)])
    return out


@pytest.mark.slow
def test_every_column_header_of_every_table_is_in_the_pdf_text_and_readable(run):
    from pypdf import PdfReader
    html = (run / "report.html").read_text()
    text = _squeezed("".join(p.extract_text() for p in PdfReader(str(run / "report.pdf")).pages))
    headers = _table_headers(html)
    assert len(headers) >= 20
    for cells in headers:
        for c in cells:
            assert _squeezed(c) in text, c
            # readable names, not code names: no snake_case identifiers, no ASCII unit spellings
            assert not re.search(r"[a-z]_[a-z]{2,}", c) and not re.search(r"\b(um|deg)\b", c), c


@pytest.mark.slow
def test_every_table_header_repeats_on_each_pdf_page_the_table_spans(run):
    """The pages each table spans come from WeasyPrint's layout of the report's HTML; the header text is then
    looked for in the text pypdf extracts from those pages of the saved PDF."""
    import weasyprint
    from pypdf import PdfReader
    from rigval.resources import template_dir
    html = (run / "report.html").read_text()
    doc = weasyprint.HTML(string=html, base_url=str(template_dir())).render()
    pages = [_squeezed(p.extract_text()) for p in PdfReader(str(run / "report.pdf")).pages]
    assert len(doc.pages) == len(pages)
    spans: dict = {}
    for number, page in enumerate(doc.pages):
        for box in page._page_box.descendants():
            if type(box).__name__ == "TableBox" and any(type(g).__name__ == "TableRowGroupBox" and not g.is_header
                                                        and g.children for g in box.children):
                spans.setdefault(id(box.element), (box.element, set()))[1].add(number)
    multi = [(el, sorted(pp)) for el, pp in spans.values() if len(pp) > 1 and el.find("thead") is not None]
    assert len(multi) >= 3, "the report should have tables that run over pages"
    for table, on_pages in multi:
        header = ["".join(th.itertext()) for th in table.find("thead").iter("th")]
        for number in on_pages:
            for cell in header:
                assert _squeezed(cell) in pages[number], (cell, number + 1)


# a table (or any element) wider than the page's content box, and the document's horizontal overflow
_OVERFLOW = """
const body = document.body, style = getComputedStyle(body), box = body.getBoundingClientRect();
const right = box.right - parseFloat(style.paddingRight) + 1;
const wide = Array.from(body.querySelectorAll('*')).filter(e => e.getBoundingClientRect().right > right)
    .map(e => e.tagName + ' ' + (e.textContent || '').slice(0, 50));
const tables = Array.from(document.querySelectorAll('table')).filter(t => t.scrollWidth > t.clientWidth)
    .map(t => 'table ' + (t.caption ? t.caption.textContent : t.textContent).slice(0, 50));
const doc = document.documentElement;
return wide.concat(tables).concat(doc.scrollWidth > doc.clientWidth ? ['document ' + doc.scrollWidth] : []);
"""


@pytest.mark.slow
def test_no_table_is_wider_than_its_page_in_chromium_on_screen_and_in_print(run, tmp_path):
    """At a 1280 px viewport, and in print emulation at the width of an A4 page inside its margins
    (182 mm = 688 CSS px), no element is wider than the page and every table fits its own box. Chromium's
    own print (Page.printToPDF) then keeps the text at its size (no shrink-to-fit) and the report id on
    every page."""
    import base64
    import io
    from pypdf import PdfReader
    html = run / "report.html"
    with chromium(tmp_path) as driver:
        driver.get(html.resolve().as_uri())
        assert driver.execute_script("return window.innerWidth") == 1280
        assert driver.execute_script(_OVERFLOW) == []
        driver.execute_cdp_cmd("Emulation.setEmulatedMedia", {"media": "print"})
        driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                               {"width": 688, "height": 1000, "deviceScaleFactor": 1, "mobile": False})
        assert driver.execute_script("return matchMedia('print').matches")
        assert driver.execute_script(_OVERFLOW) == []
        driver.execute_cdp_cmd("Emulation.clearDeviceMetricsOverride", {})
        driver.execute_cdp_cmd("Emulation.setEmulatedMedia", {"media": ""})
        pdf = base64.b64decode(driver.execute_cdp_cmd("Page.printToPDF", {"preferCSSPageSize": True,
                                                                         "printBackground": True})["data"])
    reader = PdfReader(io.BytesIO(pdf))
    report_id = _report_id(html.read_text())
    sizes = []

    def visit(text, cm, tm, font, size):
        a, b, c, d = (tm[0] * cm[0] + tm[1] * cm[2], tm[0] * cm[1] + tm[1] * cm[3],
                      tm[2] * cm[0] + tm[3] * cm[2], tm[2] * cm[1] + tm[3] * cm[3])
        if text.strip():
            sizes.extend([size * abs(a * d - b * c) ** 0.5] * len(text.strip()))

    for i, page in enumerate(reader.pages, start=1):
        assert report_id in page.extract_text(visitor_text=visit), f"Chromium's print lost the id on page {i}"
    import numpy as np
    assert np.median(sizes) >= 7.9, f"Chromium printed the text at {np.median(sizes):.1f} pt"


@pytest.mark.slow
def test_user_text_is_escaped(run):
    html = (run / "report.html").read_text()
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "<script" not in html and "Lab &amp; Co &lt;test&gt;" in html


@pytest.mark.slow
def test_report_command_reproduces_the_html_from_saved_results(run, tmp_path):
    r = rigval("report", run, "--html", tmp_path / "again.html", "--pdf", tmp_path / "again.pdf")
    assert r.returncode == 0, r.stderr
    # the issue date and revision are the run's: a copy is the same HTML, byte for byte
    assert (tmp_path / "again.html").read_text() == (run / "report.html").read_text()
    assert (tmp_path / "again.pdf").read_bytes()[:5] == b"%PDF-"
    # an existing report is kept unless --force
    before = (run / "report.html").read_bytes()
    r = rigval("report", run)
    assert r.returncode == 2 and "--force" in r.stderr and (run / "report.html").read_bytes() == before


@pytest.mark.slow
def test_existing_output_is_kept_and_an_interrupted_run_leaves_no_report(run, tmp_path):
    before = (run / "report.html").read_bytes()
    r = rigval("acceptance", "--out", run)
    assert r.returncode == 2 and "--force" in r.stderr and (run / "report.html").read_bytes() == before
    out = tmp_path / "killed"
    p = subprocess.Popen([sys.executable, "-m", "rigval", "acceptance", "--out", str(out)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60.0          # killed in the protocols, once its workers run them
    workers = []
    while not workers and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
        workers = _children(p.pid)
    assert workers, "the acceptance runs its protocols in worker processes"
    time.sleep(1.0)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert not out.exists() and not (out / "report.html").exists()
    # its workers do not outlive it (they would wait on their queue for ever)
    deadline = time.monotonic() + 15.0
    while any(_alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [pid for pid in workers if _alive(pid)]


def _alive(pid: int) -> bool:
    """The process runs (a zombie, ended but not yet reaped by its new parent, does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _children(pid: int) -> list:
    """The process ids whose parent is ``pid`` (Linux /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


@pytest.mark.slow
def test_readme_main_command_produces_both_reports(tmp_path):
    block = (ROOT / "README.md").read_text().split("```")[1]
    lines = [l for l in block.strip().splitlines() if l.strip()]
    main = lines[0].split("&&")[-1].strip()
    args = shlex.split(main)
    assert args[0] == "rigval"
    # a first run on a new machine: nothing compiled yet
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "fresh-numba-cache")}
    r = rigval_process(*args[1:], cwd=tmp_path, env=env)
    assert r.returncode == 0 and "CONFORMS" in r.stdout and "NOT CONFORM" not in r.stdout, r.stdout + r.stderr
    assert list((tmp_path / "fresh-numba-cache").rglob("*.nbi")), "the run did not compile into the fresh cache"
    pdfs = list(tmp_path.rglob("report.pdf"))
    htmls = list(tmp_path.rglob("report.html"))
    assert len(pdfs) == 1 and len(htmls) == 1
    assert pdfs[0].read_bytes()[:5] == b"%PDF-" and "<!DOCTYPE html>" in htmls[0].read_text()


@pytest.mark.slow
def test_pdf_is_pdf_a_3b_with_the_raw_results_attached_byte_identical(run):
    """The one PDF is the whole record: PDF/A-3b identification (XMP pdfaid part 3, conformance B), an sRGB
    OutputIntent with its ICC profile, and every result file and protocol file attached as an associated file
    (/AF, AFRelationship Data or Source) whose bytes equal the saved files (checked with pypdf, not WeasyPrint)."""
    import json
    from pypdf import PdfReader
    reader = PdfReader(str(run / "report.pdf"))
    xmp = reader.xmp_metadata.stream.get_data().decode("utf-8")
    assert 'pdfaid:part="3"' in xmp and 'pdfaid:conformance="B"' in xmp
    root = reader.trailer["/Root"]
    intents = root["/OutputIntents"]
    assert intents[0]["/S"] == "/GTS_PDFA1" and len(intents[0]["/DestOutputProfile"].get_object().get_data()) > 1000
    attached = reader.attachments
    saved = {p.relative_to(run).as_posix(): p.read_bytes() for p in run.rglob("*") if p.suffix in (".json", ".csv")}
    assert saved and set(saved) <= set(attached)
    for name, data in saved.items():
        assert attached[name] == [data], name
    for p in run.glob("results/*/result.json"):
        spec = json.loads(p.read_text(encoding="utf-8"))["spec"]
        assert attached[f"protocols/{spec['protocol']}.yaml"] == [spec["text"].encode("utf-8")]
    associated = {fs.get_object()["/F"]: fs.get_object()["/AFRelationship"] for fs in root["/AF"]}
    assert set(associated) == set(attached) and set(associated.values()) == {"/Data", "/Source"}


@pytest.mark.slow
def test_a_report_of_synthetic_data_says_so_on_every_page_and_page_one_names_lab_item_data_and_verdict(run):
    """ISO/IEC 17025 7.8.2.1 on page 1: laboratory with address and accreditation, customer with address, the
    item, its receipt, sampling, the date of test given on the command line (not today), the data kind and the
    verdict; every page says SYNTHETIC DATA and DRAFT; the report ends with its end marker."""
    from pypdf import PdfReader
    pages = [p.extract_text() for p in PdfReader(str(run / "report.pdf")).pages]
    assert len(pages) > 3
    for i, text in enumerate(pages):
        assert "SYNTHETIC DATA" in text, f"page {i + 1} does not say the data are synthetic"
        assert "DRAFT" in text, f"page {i + 1} of an unsigned report does not say DRAFT"
    first = _squeezed(pages[0])                  # a line may break anywhere, also inside a serial
    for needed in ("Lab & Co <test>, 1 Calibration Road", "accreditation: not accredited",
                   "Example customer, 2 Assembly Hall", "maker rigval simulator, model synthetic 4-camera rig",
                   "serial SIM-RIG-0001", "4 cameras (cam0 (serial SIM-CAM-0), cam1 (serial SIM-CAM-1),",
                   "Item received 2026-11-20", "Sampling not applicable", "Date of test 2026-12-01",
                   "synthetic sessions (simulator)", "Overall statement of conformity: CONFORMS",
                   "The results relate only to the item tested", "PREDICTED, NOT MEASURED"):
        assert _squeezed(needed) in first, needed
    report_id = _report_id((run / "report.html").read_text())
    assert f"End of report {report_id} revision 1" in re.sub(r"\s+", " ", pages[-1])
    # the signatories: the operator performed, the others from the command line; not signed
    two = _squeezed(pages[0] + pages[1])
    assert _squeezed("Checked by B. Reviewer reviewer DRAFT: not signed") in two and _squeezed("Authorised by C. Head") in two
    # the environment and the instruments are marked simulated; no install path is printed
    text = _squeezed(" ".join(pages))
    assert _squeezed("laser tracker (simulated)") in text and _squeezed("simulated (scenario default)") in text
    assert "site-packages" not in text and _squeezed(str(ROOT)) not in text


def _copy_run(run, tmp_path):
    import shutil
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    return copy


@pytest.mark.slow
def test_signing_removes_the_draft_and_each_signature_verifies_with_openssl(run, tmp_path):
    """rigval sign renders the issue for signing (no DRAFT, signatories named, one field each) and signs it;
    the signatories sign in the plan's order, each with a certificate in the name the report prints, each
    later signature added incrementally; OpenSSL verifies them; the signed file is recorded in the history
    with its hash."""
    import hashlib
    from pypdf import PdfReader
    from helpers import openssl_verifies, signing_identity
    from rigval.history.store import History
    from rigval.report.signing import field_names
    import shutil
    copy = _copy_run(run, tmp_path)
    history = shutil.copy(run.parent / "history.sqlite", tmp_path / "history.sqlite")   # this test's reissue
    env = {**os.environ, "RIGVAL_HISTORY": str(history), "SIGNER_PASSPHRASE": "lab secret"}
    # the run names its operator with an injection test string: a reissue names who performed the test
    r = rigval("report", copy, "--force", "--reason", "performed-by name corrected", "--performed-by", "A. Tester",
               env=env)
    assert r.returncode == 0, r.stderr
    draft = (copy / "report.pdf").read_bytes()
    first = " ".join(PdfReader(str(copy / "report.pdf")).pages[0].extract_text().split())
    assert "performed-by name corrected (changed: performed by from" in first and "to “A. Tester”" in first
    key1, cert1 = signing_identity(tmp_path, "A. Tester", prefix="tester")
    key, cert = signing_identity(tmp_path, "C. Head", passphrase=b"lab secret", prefix="head")
    key2, cert2 = signing_identity(tmp_path, "B. Reviewer", prefix="reviewer")
    signed = copy / "report-signed.pdf"
    # the authoriser signs last; a certificate in another name than the printed one is refused
    r = rigval("sign", copy, "--role", "authorised_by", "--key", key, "--cert", cert, "--passphrase-env",
               "SIGNER_PASSPHRASE", env=env)
    assert r.returncode == 2 and "signs after 'Performed by', 'Checked by'" in r.stderr and not signed.exists()
    # the order is checked first, before the credentials and before the report is rendered for signing
    r = rigval("sign", copy, "--role", "checked_by", "--key", key2, "--cert", cert1, env=env)
    assert r.returncode == 2 and "signs after 'Performed by'" in r.stderr and not signed.exists()
    r = rigval("sign", copy, "--role", "performed_by", "--key", key2, "--cert", cert2, env=env)
    assert r.returncode == 2 and "'B. Reviewer''s, while the report names 'A. Tester'" in r.stderr
    assert not signed.exists() and "Traceback" not in r.stderr
    # a key that is not the certificate's, an EC certificate for an RSA key, an expired certificate: each exit 2
    key_ec, cert_ec = signing_identity(tmp_path, "A. Tester", kind="ec", prefix="tester-ec")
    key_old, cert_old = signing_identity(tmp_path, "A. Tester", valid_from=(2025, 1, 1), days=30, prefix="old")
    for k, c, words in ((key2, cert1, "is not the private key of the certificate"),
                        (key1, cert_ec, "(key: RSA 2048; certificate: EC secp256r1)"),
                        (key_old, cert_old, "the certificate expired on 2025-01-31")):
        r = rigval("sign", copy, "--role", "performed_by", "--key", k, "--cert", c, env=env)
        assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert not signed.exists() and not list(copy.glob("*.unsigned"))
    assert rigval("sign", copy, "--role", "performed_by", "--key", key1, "--cert", cert1, env=env).returncode == 0
    pdf = signed.read_bytes()
    pages = [p.extract_text() for p in PdfReader(str(signed)).pages]
    assert not any("DRAFT" in t for t in pages) and all("SYNTHETIC DATA" in t for t in pages)
    assert field_names(pdf) == {"Performed by": True, "Checked by": False, "Authorised by": False}
    assert openssl_verifies(pdf, "Performed by", cert1, tmp_path)
    assert rigval("sign", copy, "--role", "checked_by", "--key", key2, "--cert", cert2, env=env).returncode == 0
    r = rigval("sign", copy, "--role", "authorised_by", "--key", key, "--cert", cert, "--passphrase-env",
               "SIGNER_PASSPHRASE", env=env)
    assert r.returncode == 0, r.stderr
    both = signed.read_bytes()
    assert both.startswith(pdf) and openssl_verifies(both, "Checked by", cert2, tmp_path)
    assert openssl_verifies(both, "Authorised by", cert, tmp_path) and openssl_verifies(both, "Performed by", cert1,
                                                                                            tmp_path)
    r = rigval("sign", copy, "--role", "checked_by", "--key", key2, "--cert", cert2, env=env)
    assert r.returncode == 2 and "signed already" in r.stderr and "Traceback" not in r.stderr
    assert signed.read_bytes() == both
    rows = History(history).reports()
    mine = rows[rows["path"] == str(signed)]
    assert hashlib.sha256(both).hexdigest() in set(mine["sha256"]) and set(mine["state"]) == {"signed"}
    # the drafts are untouched and the archive parts survive the signatures
    assert (copy / "report.pdf").read_bytes() == draft
    assert (copy / "revisions" / "rev1" / "report.pdf").read_bytes() == (run / "report.pdf").read_bytes()
    reader = PdfReader(str(signed))
    assert 'pdfaid:part="3"' in reader.xmp_metadata.stream.get_data().decode() and reader.attachments


@pytest.mark.slow
def test_a_reissue_is_a_new_revision_that_names_what_it_supersedes(run, tmp_path):
    import hashlib
    import json
    from pypdf import PdfReader
    from rigval.history.store import History
    copy = _copy_run(run, tmp_path)
    history = run.parent / "history.sqlite"
    env = {**os.environ, "RIGVAL_HISTORY": str(history)}
    r = rigval("report", copy, "--force", env=env)
    assert r.returncode == 2 and "--reason" in r.stderr and "Traceback" not in r.stderr
    first_pdf = (copy / "report.pdf").read_bytes()
    r = rigval("report", copy, "--force", "--reason", "customer name corrected", "--customer", "ACME Robotics",
               "--html", tmp_path / "elsewhere.html", "--pdf", tmp_path / "elsewhere.pdf", env=env)
    assert r.returncode == 2 and "only a reissue may" in r.stderr and not (tmp_path / "elsewhere.pdf").exists()
    r = rigval("report", copy, "--force", "--reason", "customer address corrected", "--customer", "ACME Robotics",
               env=env)
    assert r.returncode == 0, r.stderr
    assert (copy / "revisions" / "rev1" / "report.pdf").read_bytes() == first_pdf
    info = json.loads((copy / "acceptance.json").read_text())["info"]
    assert info["revision"] == 2 and info["revisions"][-1]["supersedes"] == 1
    first = re.sub(r"\s+", " ", PdfReader(str(copy / "report.pdf")).pages[0].extract_text())
    assert "revision 2" in first and "supersedes revision 1: customer address corrected (changed: customer name" \
        in first and "ACME Robotics" in first
    assert info["customer"]["name"] == "ACME Robotics"
    assert info["revisions"][-1]["changes"] == [{"field": "customer.name", "label": "customer name",
                                                 "old": "Example customer", "new": "ACME Robotics"}]
    rows = History(history).reports(info["report_id"])
    rev2 = rows[rows["revision"] == 2].iloc[0]
    assert rev2["supersedes"] == 1 and rev2["reason"] == "customer address corrected"
    assert rev2["sha256"] == hashlib.sha256((copy / "report.pdf").read_bytes()).hexdigest()
    # a copy elsewhere is the current revision, with its issue date: the same HTML byte for byte
    r = rigval("report", copy, "--html", tmp_path / "copy.html", "--pdf", tmp_path / "copy.pdf", env=env)
    assert r.returncode == 0 and (tmp_path / "copy.html").read_text() == (copy / "report.html").read_text()
    # a second reissue named by its absolute path, and one by a relative path from the run's parent: the
    # history verifies from any working folder, the superseded revisions included
    r = rigval("report", copy.resolve(), "--force", "--reason", "absolute path", env=env)
    assert r.returncode == 0, r.stderr
    r = rigval("report", copy.name, "--force", "--reason", "relative path", env=env, cwd=copy.parent)
    assert r.returncode == 0, r.stderr
    for cwd in (tmp_path, "/"):
        r = rigval("history", "verify", env=env, cwd=cwd)
        assert r.returncode == 0, r.stdout + r.stderr
    # a result edited by hand is refused by a reissue, and found by verify
    result = copy / "results" / "distance" / "result.json"
    sealed = result.read_text()
    result.write_text(sealed.replace('"outcome"', '"outcome" ', 1))
    r = rigval("report", copy, "--force", "--reason", "numbers corrected", env=env)
    assert r.returncode == 2 and "changed since the run" in r.stderr and "a changed result needs a new run" in r.stderr
    assert json.loads((copy / "acceptance.json").read_text())["info"]["revision"] == 4
    result.write_text(sealed)
    # a report file replaced behind the history's back is found, and so is a superseded revision
    (copy / "revisions" / "rev2" / "report.pdf").unlink()
    r = rigval("history", "verify", env=env)
    assert r.returncode == 1 and f"{copy / 'revisions' / 'rev2' / 'report.pdf'} could not be found" in r.stdout
    (copy / "report.pdf").write_bytes(b"%PDF-1.7 not the issued report")
    r = rigval("history", "verify", env=env)
    assert r.returncode == 1 and f"{copy / 'report.pdf'} is not the file recorded" in r.stdout, r.stdout


@pytest.mark.slow
def test_every_statement_prints_its_specific_risk_and_a_test_is_shown_as_a_test(run):
    """Annex A1: each conforming or non-conforming verdict of a decision rule prints its risk as a percentage
    (recomputed here from result.json's risk); a consistency test prints no U and, where it passes, says why
    no risk is stated."""
    import html as html_lib
    import json
    page = (run / "report.html").read_text()
    table = page[page.index('id="verdict-table"'):]
    table = table[:table.index("</table>")]
    rows = [[html_lib.unescape(re.sub(r"<[^>]+>", " ", c)).split() for c in re.findall(r"<td[^>]*>(.*?)</td>", r, re.S)]
            for r in re.findall(r"<tr>(.*?)</tr>", table, re.S)]
    rows = [[" ".join(c) for c in r] for r in rows if r]
    order = json.loads((run / "acceptance.json").read_text())["protocols"]
    verdicts = [v for name in order for v in json.loads((run / "results" / name / "result.json").read_text())["verdicts"]]
    assert len(rows) == len(verdicts) > 10
    tests = 0
    for cells, v in zip(rows, verdicts):
        U, statement = cells[3], cells[5]
        assert statement.startswith(v["outcome"]) and "risk" in statement
        risk = statement[statement.index("risk"):]
        if v["rule"] == "test":
            tests += 1
            assert U.startswith("none: a test") and "chi-square test" in U and "alpha" in U
            assert risk.startswith("risk not stated (a test)" if v["outcome"] == "conforms" else "risk p = ")
        elif v["outcome"] == "inconclusive":
            assert statement.endswith("no risk: no statement made")
        elif v["U"] == 0 and v["risk"] == 0:
            assert risk == "risk 0 (an exact value)"
        elif risk == "risk < 0.0001 %":
            assert v["risk"] < 1e-6
        else:
            assert float(risk.split()[1]) == pytest.approx(100 * v["risk"], rel=0.05), (risk, v["risk"])
    assert tests >= 2
