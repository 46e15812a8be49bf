"""Every long command on a terminal: it runs to its end and draws its progress (stderr a pseudo-terminal)."""

import fcntl
import os
import pty
import select
import shutil
import struct
import subprocess
import sys
import termios

import pytest


def in_terminal(*args, cwd, timeout=900):
    """Run ``python -m rigval ARGS`` with stdin, stdout and stderr on a pseudo-terminal; (exit code, screen)."""
    master, slave = pty.openpty()
    # a new pseudo-terminal is 0 x 0: give it a terminal's size (tqdm fits its bar to the width)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    env = {**os.environ, "COLUMNS": "120", "LINES": "40", "TERM": "xterm"}
    proc = subprocess.Popen([sys.executable, "-m", "rigval", *map(str, args)], stdin=slave, stdout=slave,
                            stderr=slave, cwd=cwd, env=env, close_fds=True)
    os.close(slave)
    out = bytearray()
    while True:                       # drain the terminal while the command runs (a full pty blocks it)
        ready, _, _ = select.select([master], [], [], 1.0)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:           # the other side closed: the command ended
                break
            if not chunk:
                break
            out += chunk
        elif proc.poll() is not None:
            break
    os.close(master)
    return proc.wait(timeout=timeout), out.decode("utf-8", "replace")


@pytest.fixture(scope="module")
def image_session(tmp_path_factory):
    root = tmp_path_factory.mktemp("terminal")
    folder = root / "still"
    r = subprocess.run([sys.executable, "-m", "rigval", "simulate", str(folder), "--frames", "6", "--render", "100",
                        "--unlabelled", "--seed", "5"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    (folder / "detections.csv").unlink()
    return folder


@pytest.mark.slow
def test_image_commands_draw_progress_on_a_terminal_and_succeed(image_session, tmp_path):
    folder = tmp_path / "s"
    shutil.copytree(image_session, folder)
    code, screen = in_terminal("detect", folder, "--label", "--workers", 1, cwd=tmp_path)
    assert code == 0, screen
    assert "spots:" in screen and ("frame/s" in screen or "s/frame" in screen), screen      # tqdm's bar
    assert (folder / "detections.csv").is_file()
    # 6 still frames cannot decide every std limit either way: the protocol is inconclusive (exit 3)
    for args, bar, expected in ((["resect", folder, "--out", tmp_path / "poses.csv"], "resection", 0),
                                (["resect", image_session, "--source", "images", "--workers", 1], "spots", 0),
                                (["track", folder, "--out", tmp_path / "track.csv"], "tracking", 0),
                                (["run", "static_repeatability", "--session", image_session, "--workers", 1], "spots",
                                 3)):
        code, screen = in_terminal(*args, cwd=tmp_path)
        assert code == expected, (args, screen)
        assert "Traceback" not in screen and f"{bar}:" in screen, (args, screen)


@pytest.mark.slow
def test_the_acceptance_draws_progress_on_a_terminal(tmp_path):
    code, screen = in_terminal("acceptance", "--out", tmp_path / "acc", "--no-history", cwd=tmp_path)
    assert code == 0, screen
    assert "acceptance:" in screen and "Traceback" not in screen
    assert (tmp_path / "acc" / "report.pdf").is_file()
