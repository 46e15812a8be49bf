"""The suite as a lab installs it: a built wheel in a fresh virtual environment, beside configobj
(whose top-level ``validate`` module was the suite's old import name), with site-packages read-only
and the current directory elsewhere."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import build_wheel

ROOT = Path(__file__).resolve().parents[1]
IMPORTS = "import configobj, validate; import rigval; assert validate.__file__ != rigval.__file__"


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A fresh venv with the wheel installed first and configobj second; returns helpers."""
    base = tmp_path_factory.mktemp("lab")
    wheel = build_wheel(base / "wheels")
    env_dir = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(env_dir)], check=True)
    bin_dir = env_dir / "bin"
    home = base / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items()
           if k not in ("VIRTUAL_ENV", "PYTHONPATH", "NUMBA_CACHE_DIR", "MPLCONFIGDIR", "XDG_CACHE_HOME")}
    env.update(PATH=f"{bin_dir}{os.pathsep}{env['PATH']}", HOME=str(home), PIP_DISABLE_PIP_VERSION_CHECK="1")
    workdir = base / "elsewhere"
    workdir.mkdir()

    def run(*cmd, check=True):
        r = subprocess.run(list(map(str, cmd)), cwd=workdir, env=env, capture_output=True, text=True)
        if check and r.returncode != 0:
            raise AssertionError(f"{cmd} exited {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
        return r

    run(bin_dir / "pip", "install", "-q", wheel)
    run(bin_dir / "pip", "install", "-q", "configobj==5.0.9")
    site = Path(run(bin_dir / "python", "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])")
                .stdout.strip())
    return {"run": run, "bin": bin_dir, "wheel": wheel, "site": site, "home": home, "workdir": workdir}


def _read_only(site: Path, cmd: list) -> list:
    """``cmd`` run with ``site`` read-only: a read-only bind mount for root (who ignores file modes)."""
    if os.geteuid() != 0:
        return cmd
    if shutil.which("unshare") is None:
        pytest.skip("root without unshare(1): cannot make site-packages read-only")
    script = f'mount --bind "{site}" "{site}" && mount -o remount,bind,ro "{site}" && exec "$@"'
    return ["unshare", "-m", "sh", "-c", script, "sh", *map(str, cmd)]


def _acceptance_conforms(lab, out: Path, read_only: bool):
    cmd = [lab["bin"] / "rigval", "acceptance", "--out", out, "--history", lab["workdir"] / f"{out.name}.sqlite"]
    if read_only and os.geteuid() != 0:
        subprocess.run(["chmod", "-R", "a-w", str(lab["site"])], check=True)
    try:
        r = lab["run"](*(_read_only(lab["site"], cmd) if read_only else cmd), check=False)
    finally:
        if read_only and os.geteuid() != 0:
            subprocess.run(["chmod", "-R", "u+w", str(lab["site"])], check=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "CONFORMS" in r.stdout and "DOES NOT CONFORM" not in r.stdout
    assert (out / "report.pdf").read_bytes()[:5] == b"%PDF-" and (out / "report.html").is_file()


@pytest.mark.slow
def test_wheel_installed_before_configobj_runs_read_only_from_elsewhere(lab):
    run = lab["run"]
    run(lab["bin"] / "python", "-c", IMPORTS)
    assert "No broken requirements" in run(lab["bin"] / "pip", "check").stdout
    # nothing of the suite's own is installed as a top-level `validate`
    # (configobj's own `validate` may stand there; none of the suite's folders does)
    assert not [d for d in ("cli", "estimator", "protocols", "metrology") if (lab["site"] / "validate" / d).exists()]
    _acceptance_conforms(lab, lab["workdir"] / "acceptance-ro", read_only=True)
    # numba could not write beside the read-only package and used the user's cache folder instead
    cached = list((lab["home"] / ".cache" / "numba").rglob("*.nbi"))
    assert cached, "numba's compile cache did not fall back to ~/.cache/numba"
    assert not list(lab["site"].joinpath("rigval").rglob("*.nbi"))
    # the version recorded in the results is the package metadata's
    version = run(lab["bin"] / "python", "-c", "import importlib.metadata as m; print(m.version('rigval'))").stdout
    result = json.loads((lab["workdir"] / "acceptance-ro" / "results" / "distance" / "result.json").read_text())
    assert result["provenance"]["software"]["rigval"] == version.strip()


@pytest.mark.slow
def test_configobj_installed_before_wheel(lab):
    run = lab["run"]
    run(lab["bin"] / "pip", "uninstall", "-q", "-y", "rigval", "configobj")
    run(lab["bin"] / "pip", "install", "-q", "configobj==5.0.9")
    run(lab["bin"] / "pip", "install", "-q", "--no-deps", lab["wheel"])
    run(lab["bin"] / "python", "-c", IMPORTS)
    run(lab["bin"] / "python", "-m", "rigval", "protocols")
    sample = run(lab["bin"] / "python", "-c", "import rigval.resources as r; print(r.sample_session_dir())").stdout
    assert Path(sample.strip()).is_relative_to(lab["site"])          # the installed copy, not the working tree
    assert "converged" in run(lab["bin"] / "rigval", "resect", sample.strip(), "--json").stdout
    assert "No broken requirements" in run(lab["bin"] / "pip", "check").stdout
    _acceptance_conforms(lab, lab["workdir"] / "acceptance-rw", read_only=False)


LAYERS = ["geometry", "io", "estimator", "simulate", "metrology", "protocols", "report", "history"]

#: the packages and modules whose public functions are documented as SciPy's are (the audit of #42 goes on
#: package by package)


#: the two functions of every command module, documented once in ``rigval.cli``'s docstring
COMMAND_FUNCTIONS = {"add_parser", "run", "run_rig", "run_stream"}


def _a_contract(path, name: str) -> bool:
    """Whether a function is one whose interface is documented once for all: a command module's
    :data:`COMMAND_FUNCTIONS` (``rigval.cli``), a built-in protocol's ``run``, ``synthetic_session`` and
    figures ``figure_*`` (``rigval.protocols.builtin``)."""
    if path.parent.name == "cli" and path.stem not in ("__init__", "common"):
        return name in COMMAND_FUNCTIONS
    if "builtin" in path.parts:
        return name in ("run", "synthetic_session") or name.startswith("figure_")
    return False


def test_every_public_function_states_its_parameters_and_returns():
    """Every public module-level function of the package has a NumPy-style docstring: a ``Parameters``
    section when it takes arguments, and a ``Returns`` section when it returns a value; functions of an
    interface documented once (:func:`_a_contract`) excepted."""
    import ast
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "validate"
    missing = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if not isinstance(node, ast.FunctionDef) or node.name.startswith("_") or _a_contract(path, node.name):
                continue
            doc = ast.get_docstring(node) or ""
            returns = any(isinstance(n, ast.Return) and n.value is not None for n in ast.walk(node))
            for section, needed in (("Parameters", bool(node.args.args)), ("Returns", returns)):
                if needed and f"{section}\n{'-' * len(section)}" not in doc:
                    missing.append(f"{path.relative_to(root)}:{node.lineno} {node.name}: no {section}")
    assert not missing, missing


def test_imports_point_one_way_as_the_readme_states():
    """Every import inside a layer's package (geometry <- io <- estimator <- simulate <- metrology <- protocols
    <- report <- history) reaches only its own layer or those below it, also those inside functions."""
    import ast
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "validate"
    wrong = []
    for level, layer in enumerate(LAYERS):
        for path in sorted((root / layer).rglob("*.py")):
            package = path.relative_to(root).with_suffix("").parts[:-1]
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.ImportFrom) and node.level:
                    target = (package[:len(package) - node.level + 1] + tuple((node.module or "").split(".")))
                    target = [t for t in target if t]
                elif isinstance(node, (ast.Import, ast.ImportFrom)):
                    names = [node.module] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
                    target = next((n.split(".")[1:] for n in names if n and n.startswith("rigval.")), [])
                else:
                    continue
                if target and target[0] in LAYERS and LAYERS.index(target[0]) > level:
                    wrong.append(f"{path.relative_to(root)}:{node.lineno} imports {'.'.join(target)}")
    assert not wrong, wrong
