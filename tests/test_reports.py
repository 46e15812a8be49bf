import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import open_in_browser

ROOT = Path(__file__).resolve().parents[1]
EVIL = "<script>alert(1)</script>"
ISSUED = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00")


def rigval(*args, cwd=None, **kw):
    return subprocess.run([sys.executable, "-m", "rigval", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, **kw)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("acc") / "run"
    env = {**os.environ, "RIGVAL_HISTORY": str(out.parent / "history.sqlite")}   # never the working folder's
    r = rigval("acceptance", "--out", out, "--operator", EVIL, "--lab", "Lab & Co <test>", env=env)
    assert r.returncode == 0 and "CONFORMS" in r.stdout, r.stdout + r.stderr
    return out


@pytest.mark.slow
def test_html_renders_in_a_real_headless_browser_without_errors(run, tmp_path):
    page = open_in_browser(run / "report.html", tmp_path)
    assert page["images"] >= 8 and page["broken"] == 0 and page["errors"] == [], page
    assert page["scripts"] == 0 and page["screen_std"] > 0.05, "the first screen is blank"


@pytest.mark.slow
def test_pdf_has_id_and_page_numbers_on_every_page_verdicts_first_and_every_figure(run):
    from pypdf import PdfReader
    html = (run / "report.html").read_text()
    report_id = re.search(r'class="report-id">([^<]+)<', html).group(1)
    n_figures = html.count("data:image/png;base64,")
    reader = PdfReader(str(run / "report.pdf"))
    n = len(reader.pages)
    drawn = set()
    for i, page in enumerate(reader.pages, start=1):
        text = page.extract_text()
        assert report_id in text, i
        assert f"Page {i} of {n}" in text, i
        # WeasyPrint shares one resource dictionary between pages: count the images a page really draws
        xobjects = page["/Resources"].get("/XObject", {})
        names = {k for k, v in xobjects.items() if v.get_object().get("/Subtype") == "/Image"}
        content = page.get_contents().get_data().decode("latin-1")
        drawn |= {(k, xobjects[k].get_object().get("/Width"), xobjects[k].get_object().get("/Height"))
                  for k in names if re.search(re.escape(k) + r"\s+Do", content)}
    images = len(drawn)
    first = reader.pages[0].extract_text()
    assert "Overall statement of conformity" in first and "Criterion" in first and "Statement" in first
    assert re.search(r"CONFORMS|DOES NOT CONFORM|INCONCLUSIVE", first)
    assert n_figures >= 8 and images == n_figures


@pytest.mark.slow
def test_user_text_is_escaped(run):
    html = (run / "report.html").read_text()
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "<script" not in html and "Lab &amp; Co &lt;test&gt;" in html


@pytest.mark.slow
def test_report_command_reproduces_the_html_from_saved_results(run, tmp_path):
    r = rigval("report", run, "--html", tmp_path / "again.html", "--pdf", tmp_path / "again.pdf")
    assert r.returncode == 0, r.stderr
    a = ISSUED.sub("ISSUED", (run / "report.html").read_text())
    b = ISSUED.sub("ISSUED", (tmp_path / "again.html").read_text())
    assert a == b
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
    time.sleep(8.0)                              # well into the protocols, before the report is written
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert not out.exists() and not (out / "report.html").exists()


@pytest.mark.slow
def test_readme_main_command_produces_both_reports(tmp_path):
    block = (ROOT / "README.md").read_text().split("```")[1]
    lines = [l for l in block.strip().splitlines() if l.strip()]
    main = lines[0].split("&&")[-1].strip()
    args = shlex.split(main)
    assert args[0] == "rigval"
    # a first run on a new machine: nothing compiled yet
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "fresh-numba-cache")}
    r = rigval(*args[1:], cwd=tmp_path, env=env)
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
    from pypdf import PdfReader
    pages = [p.extract_text() for p in PdfReader(str(run / "report.pdf")).pages]
    assert len(pages) > 3
    for i, text in enumerate(pages):
        assert "SYNTHETIC DATA" in text, f"page {i + 1} does not say the data are synthetic"
    first = pages[0].replace("\n", " ")
    for needed in ("Lab & Co <test>", "Example customer", "serial SIM-RIG-0001", "synthetic sessions (simulator)",
                   "Overall statement of conformity: CONFORMS"):
        assert needed in first, needed
