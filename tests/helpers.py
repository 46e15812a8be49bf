"""Helpers the tests share: the command line run in this process, a real headless Chromium, a laboratory's
signing identity, OpenSSL's verdict on a signature, a local time-stamping authority and the project's wheel."""

import contextlib
import io
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest


ROOT = Path(__file__).resolve().parents[1]


def build_wheel(folder: Path) -> Path:
    """The project's wheel built by pip into ``folder``. One build at a time on the machine: pip builds in the
    source tree (its ``build/`` and ``.egg-info``), and two builds side by side (two test workers) broke one."""
    import fcntl
    folder.mkdir(parents=True, exist_ok=True)
    with open(Path(tempfile.gettempdir()) / "rigval-wheel-build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(folder), str(ROOT)],
                       check=True, capture_output=True)
    return next(folder.glob("rigval-*.whl"))


def run_cli(*args, cwd=None, env=None):
    """The command line in this process, as ``python -m rigval ARGS`` would run it: its exit code (argparse's
    refusals included), stdout and stderr, from the folder ``cwd`` and with the environment ``env`` (the
    whole mapping; default: this one). Both are restored afterwards. A test that needs a process of its own
    (a kill, a fresh compile cache, two writers at once) starts one instead."""
    from types import SimpleNamespace
    from rigval.cli import main
    out, err, here, saved = io.StringIO(), io.StringIO(), os.getcwd(), dict(os.environ)
    if env is not None:
        os.environ.clear()
        os.environ.update({k: str(v) for k, v in env.items()})
    if cwd is not None:
        os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 2
    finally:
        os.chdir(here)
        os.environ.clear()
        os.environ.update(saved)
    return SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


@contextlib.contextmanager
def chromium(tmp_path):
    """A real headless Chromium (selenium WebDriver), closed afterwards."""
    if _chromium() is None or shutil.which("chromedriver") is None:
        if os.environ.get("CI"):
            pytest.fail("CI must install chromium and chromium-driver (see .ci/run)")
        pytest.skip("no Chromium on this machine")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    opts = webdriver.ChromeOptions()
    opts.binary_location = _chromium()
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
              "--disable-background-networking", "--disable-component-update", "--disable-sync",
              f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1280,900"):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts)
    try:
        yield driver
    finally:
        driver.quit()


def open_in_browser(html_path, tmp_path):
    """Open a file in real headless Chromium: images, broken images, console errors, scripts, screenshot spread."""
    with chromium(tmp_path) as driver:
        driver.get(html_path.resolve().as_uri())
        time.sleep(0.5)
        out = {"images": driver.execute_script("return document.images.length"),
               "broken": driver.execute_script(
                   "return Array.from(document.images).filter(i => !i.complete || i.naturalWidth === 0).length"),
               "errors": [e for e in driver.get_log("browser") if e["level"] == "SEVERE"],
               "scripts": driver.execute_script("return document.scripts.length")}
        png = driver.get_screenshot_as_png()
    import matplotlib.image as mpimg
    out["screen_std"] = float(mpimg.imread(io.BytesIO(png), format="png").std())
    return out


def signing_identity(folder, common_name="C. Head", passphrase: bytes | None = None, *, kind="rsa",
                     valid_from=(2026, 1, 1), days=3650, signing_usage=True, prefix="signer"):
    """A laboratory's signing key and self-signed certificate (RSA 2048 or EC P-256, SHA-256), written as PEM
    files ``<prefix>.key.pem`` and ``<prefix>.cert.pem``; ``signing_usage=False`` gives a certificate whose key
    usage is key encipherment only."""
    import datetime as dt
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec, rsa
    from cryptography.x509.oid import NameOID
    key = rsa.generate_private_key(public_exponent=65537, key_size=2048) if kind == "rsa" else \
        ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name),
                      x509.NameAttribute(NameOID.ORGANIZATION_NAME, "Example Metrology Laboratory")])
    start = dt.datetime(*valid_from, tzinfo=dt.timezone.utc)
    usage = (True, True) if signing_usage else (False, False)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(start)
            .not_valid_after(start + dt.timedelta(days=days))
            .add_extension(x509.KeyUsage(*usage, not signing_usage, False, False, False, False, False, False),
                           critical=True)
            .sign(key, hashes.SHA256()))
    enc = serialization.BestAvailableEncryption(passphrase) if passphrase else serialization.NoEncryption()
    key_path, cert_path = folder / f"{prefix}.key.pem", folder / f"{prefix}.cert.pem"
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, enc))
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return key_path, cert_path


def openssl_verifies(pdf: bytes, field: str, cert_path, folder) -> bool:
    """Check one signature of a PDF with OpenSSL alone (not pyHanko): the CMS over the bytes its /ByteRange
    names, against the signer's certificate. The bytes it leaves out, within its revision of the file, must be
    exactly its /Contents (a later signature's revision follows it)."""
    import subprocess
    from pypdf import PdfReader
    if shutil.which("openssl") is None:
        if os.environ.get("CI"):
            pytest.fail("CI must install openssl (see .ci/run)")
        pytest.skip("no openssl on this machine")
    sig = PdfReader(io.BytesIO(pdf)).get_fields()[field]["/V"]
    a, l1, c, l2 = (int(x) for x in sig["/ByteRange"])
    contents = bytes(sig["/Contents"])
    assert a == 0 and c + l2 <= len(pdf) and pdf[l1:l1 + 1] == b"<" and pdf[c - 1:c] == b">"
    assert bytes.fromhex(pdf[l1 + 1:c - 1].decode()) == contents
    n = contents[1]
    der = contents[:2 + n] if not n & 0x80 else contents[:2 + (n & 0x7F) + int.from_bytes(contents[2:2 + (n & 0x7F)], "big")]
    (folder / "sig.der").write_bytes(der)
    (folder / "signed.bin").write_bytes(pdf[a:a + l1] + pdf[c:c + l2])
    r = subprocess.run(["openssl", "cms", "-verify", "-binary", "-inform", "DER", "-in", str(folder / "sig.der"),
                        "-content", str(folder / "signed.bin"), "-CAfile", str(cert_path), "-purpose", "any",
                        "-out", str(folder / "content.out")], capture_output=True, text=True)
    return r.returncode == 0 and "Verification successful" in r.stderr


@contextlib.contextmanager
def openssl_tsa(folder):
    """A time-stamping authority on 127.0.0.1 (RFC 3161 over HTTP) whose tokens OpenSSL's ``ts -reply`` makes,
    with its own self-signed certificate (extended key usage timeStamping); yields ``(url, tsa certificate
    path)``."""
    import datetime as dt
    import subprocess
    import threading
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import rsa
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    if shutil.which("openssl") is None:
        pytest.skip("no openssl on this machine")
    folder = Path(folder) / "tsa"
    folder.mkdir()
    key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "Example Time-Stamping Authority")])
    start = dt.datetime(2026, 1, 1, tzinfo=dt.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(start)
            .not_valid_after(start + dt.timedelta(days=3650))
            .add_extension(x509.KeyUsage(True, True, False, False, False, False, False, False, False), critical=True)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.TIME_STAMPING]), critical=True)
            .sign(key, hashes.SHA256()))
    (folder / "tsa.key").write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                                       serialization.PrivateFormat.PKCS8,
                                                       serialization.NoEncryption()))
    (folder / "tsa.crt").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    (folder / "serial").write_text("01\n")
    (folder / "ts.cnf").write_text(f"""[ tsa ]
default_tsa = this_tsa
[ this_tsa ]
dir = {folder}
serial = $dir/serial
signer_cert = $dir/tsa.crt
signer_key = $dir/tsa.key
signer_digest = sha256
default_policy = 1.3.6.1.4.1.99999.1
digests = sha256
accuracy = secs:1
ess_cert_id_alg = sha256
""")
    lock = threading.Lock()

    class Handler(BaseHTTPRequestHandler):
        def do_POST(self):
            query = self.rfile.read(int(self.headers["Content-Length"]))
            with lock:
                (folder / "query.tsq").write_bytes(query)
                subprocess.run(["openssl", "ts", "-reply", "-config", str(folder / "ts.cnf"), "-queryfile",
                                str(folder / "query.tsq"), "-out", str(folder / "reply.tsr")], check=True,
                               capture_output=True)
                reply = (folder / "reply.tsr").read_bytes()
            self.send_response(200)
            self.send_header("Content-Type", "application/timestamp-reply")
            self.send_header("Content-Length", str(len(reply)))
            self.end_headers()
            self.wfile.write(reply)

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/tsa", folder / "tsa.crt"
    finally:
        server.shutdown()
        server.server_close()
