"""What the commands share: exit codes, argument types, the options most commands take, opening a
session and the history."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..io.errors import InputError

EXIT_OK, EXIT_FAILED, EXIT_INPUT, EXIT_INCONCLUSIVE, EXIT_INTERNAL = 0, 1, 2, 3, 4


def number_type(kind, low, high=None, low_open=False, high_open=False):
    """An argparse type: a finite ``kind`` within [low, high] (open ends where said), named in the error.

    Parameters
    ----------
    kind : int or float.
    low, high : the bounds (``high`` None: none).
    low_open, high_open : bool, whether the bound itself is refused.

    Returns
    -------
    callable, text -> the number, raising ``argparse.ArgumentTypeError``.
    """
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a{'n integer' if kind is int else ' number'}") from None
        ok = math.isfinite(v) and (v > low if low_open else v >= low) and \
            (high is None or (v < high if high_open else v <= high))
        if not ok:
            span = f"{'>' if low_open else '>='} {low:g}" + (f" and {'<' if high_open else '<='} {high:g}"
                                                              if high is not None else "")
            raise argparse.ArgumentTypeError(f"{text} is out of range; expected a number {span}")
        return v
    return parse


POSITIVE = number_type(float, 0, low_open=True)
NON_NEGATIVE = number_type(float, 0)
COUNT = number_type(int, 1)
NON_NEGATIVE_INT = number_type(int, 0)
RATIO = number_type(float, 0, 1, low_open=True)


def progress(total: int, desc: str):
    """A progress bar of frames on stderr, drawn only on a terminal.

    Parameters
    ----------
    total : int, the frames.
    desc : str, its label.

    Returns
    -------
    tqdm.tqdm
    """
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="frame", disable=not sys.stderr.isatty(), leave=False)


def session_args(parser, source: bool = True):
    """Options of commands that read a session: which data to trust, and where image work runs.

    Parameters
    ----------
    parser : argparse.ArgumentParser, the command's.
    source : bool, add ``--source`` (detections or images).
    """
    if source:
        parser.add_argument("--source", choices=("auto", "detections", "images"), default="auto",
                            help="auto (default): the detection file when there is one, else the images; "
                                 "images: extract the spots from the images even when a detection file exists")
    parser.add_argument("--workers", type=number_type(int, 1), default=None,
                        help="local processes for image work and Monte Carlo trials (default: one per core; 1: in "
                             "this process)")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                        help="run image work on a Dask cluster (see README, 'Image sessions, parallel and "
                             "distributed')")
    parser.add_argument("--bit-depth", type=number_type(int, 1, 16), default=None,
                        help="significant bits of the camera data (12-bit data in 16-bit files: 12); sets the "
                             "saturation level")
    parser.add_argument("--gain", type=POSITIVE, default=None, help="sensor gain, e-/DN (weights of the spot fit)")
    parser.add_argument("--read-noise", type=POSITIVE, default=None, help="read noise, DN (default: measured)")


def spot_config(args):
    """The spot extraction's settings of the command line (``--bit-depth``, ``--gain``, ``--read-noise``).

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    SpotConfig
    """
    from ..estimator.image.spots import SpotConfig
    return SpotConfig(bit_depth=getattr(args, "bit_depth", None), gain_e_per_dn=getattr(args, "gain", None),
                      read_noise_dn=getattr(args, "read_noise", None))


def open_session(path, args, label: bool = True, stream: bool = False, pool=None):
    """Read a session for a command. Without a detection file (or with ``--source images``) its spots
    come from its images (labelled by tracking when ``label``, station by station), through ``pool``
    (``(executor, ExecutorInfo)``, the command's) or a pool of ``--workers`` started for it; with ``stream``
    nothing is extracted or read in full here: the command streams the detection file or the images.

    Parameters
    ----------
    path : the session folder.
    args : argparse.Namespace, the command line (``--source`` and the spot options).
    label : bool
    stream : bool
    pool : optional ``(executor, ExecutorInfo)``.

    Returns
    -------
    Session
    """
    from ..estimator.image.detection import session_detections
    from ..io.session import read_session
    session = read_session(path, load_images=False, load_detections=not stream)
    source = getattr(args, "source", "auto")
    has_file = "detections" in session.files_read
    if source == "detections" and not has_file:
        raise InputError(path, "the session has no detections file", expected="detections.csv (or --source images)")
    if source == "images" or not has_file:
        if session.image_sequence is None:
            raise InputError(path, "the session has no images", expected="images/ and frames.csv")
        session.detections = None
        session.files_read.pop("detections", None)
        if not stream:
            with progress(len(session.image_sequence), "spots") as bar:
                session_detections(session, label=label, cfg=spot_config(args),
                                   workers=getattr(args, "workers", None), scheduler=getattr(args, "scheduler", None),
                                   progress=bar.update, pool=pool)
    return session


def loss_arg(parser):
    """Add ``--loss`` (the resection's loss) to a command.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    from ..estimator.pose.losses import LOSS_CHOICES
    parser.add_argument("--loss", choices=LOSS_CHOICES, default=LOSS_CHOICES[0],
                        help="robust (default): least squares with data snooping; every observation is tested, "
                             "outliers are removed and counted (n_outliers). linear, huber, cauchy: one fit with "
                             "that loss; outliers are only marked")


def refuse_existing(command: str, *paths) -> bool:
    """True (after saying so) when an output exists: results and reports are replaced only with --force.

    Parameters
    ----------
    command : str, the command's name, for the message.
    *paths : the outputs (None: not asked for).

    Returns
    -------
    bool
    """
    for p in paths:
        if p is not None and Path(p).exists():
            print(f"rigval {command}: {p} exists (use --force to replace it)", file=sys.stderr)
            return True
    return False


def named_sessions(items, allowed, flag="--session", args=None, pool=None) -> dict:
    """``NAME=FOLDER`` options to {name: session(s)}; NAME must be one of ``allowed``; images are read
    through ``pool`` (:func:`open_session`).

    Parameters
    ----------
    items : list of str or None, the options.
    allowed : the protocol names.
    flag : str, the option's name, for the error.
    args : argparse.Namespace, optional.
    pool : optional ``(executor, ExecutorInfo)``.

    Returns
    -------
    dict, name -> what the protocol loads from its folder.
    """
    return {name: load_protocol_session(name, path, args, pool) for name, path in session_folders(items, allowed, flag).items()}


def session_folders(items, allowed, flag="--session") -> dict:
    """``NAME=FOLDER`` options to {name: folder}, each NAME one of ``allowed``.

    Parameters
    ----------
    items : list of str or None.
    allowed : the names accepted.
    flag : str, the option's name, for the error.

    Returns
    -------
    dict, name -> folder (str).

    Raises
    ------
    InputError
        For an item that is not NAME=FOLDER with a NAME of ``allowed``.
    """
    out = {}
    for item in items or []:
        name, _, path = item.partition("=")
        if name not in allowed or not path:
            raise InputError(item, "not NAME=FOLDER", field=flag, expected=f"one of {list(allowed)} = a session folder")
        out[name] = path
    return out


def outcome_exit(outcome: str) -> int:
    """The exit code of a statement's outcome.

    Parameters
    ----------
    outcome : str, a :class:`rigval.metrology.decision.Outcome`.

    Returns
    -------
    int, 0 conforms, 1 does not conform, 3 otherwise (inconclusive).
    """
    from ..metrology.decision import CONFORMS, DOES_NOT_CONFORM
    return EXIT_OK if outcome == CONFORMS else EXIT_FAILED if outcome == DOES_NOT_CONFORM else EXIT_INCONCLUSIVE


def load_protocol_session(name: str, path, args=None, pool=None):
    """The session(s) protocol ``name`` runs on: None (its synthetic scenario), else what the protocol
    loads from the folder ``path`` (``Protocol.load_session``), its images read through ``pool``.

    Parameters
    ----------
    name : str, the protocol.
    path : the folder, or None.
    args : argparse.Namespace, optional.
    pool : optional ``(executor, ExecutorInfo)``.

    Returns
    -------
    the session(s), or None.
    """
    if path is None:
        return None
    from ..protocols import protocol_for
    return protocol_for(name).load_session(path, lambda folder: open_session(folder, args, pool=pool))


def signatories(args) -> dict:
    """The signatories named on the command line (the operator performs, unless --performed-by says otherwise).

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    dict, ``performed_by``, ``checked_by``, ``authorised_by`` -> name, those given.
    """
    names = {"performed_by": args.performed_by or getattr(args, "operator", None), "checked_by": args.checked_by,
             "authorised_by": args.authorised_by}
    return {k: v for k, v in names.items() if v}


def open_history(args, create: bool = True):
    """The run history of ``--history`` (default ``$RIGVAL_HISTORY`` or ``./rigval-history.sqlite``).

    Parameters
    ----------
    args : argparse.Namespace
    create : bool, make the database when it does not exist.

    Returns
    -------
    History
    """
    from ..history.store import History
    return History(args.history, create=create)


def check_period(args) -> None:
    """Refuse a ``--since`` or ``--until`` that is not a date, before anything is read.

    Parameters
    ----------
    args : argparse.Namespace
    """
    from ..io.dates import parse_when
    for option in ("since", "until"):
        if getattr(args, option):
            parse_when(getattr(args, option), f"--{option}")


def recording_history(args):
    """The history a report is recorded in: the one named or the default, when it exists (none is created).

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    History or None (after a note on stderr).
    """
    from ..history.store import History, default_path
    path = Path(args.history) if args.history else default_path()
    if not path.exists():
        print(f"note: no run history at {path}; the report is not recorded in one", file=sys.stderr)
        return None
    return History(path, create=False)


def output_args(p, force_help: str, json_help: str | None = "print a JSON summary"):
    """The options every command that writes or summarises shares: --force and --json.

    Parameters
    ----------
    p : argparse.ArgumentParser
    force_help : str, the help of --force (empty: no such option).
    json_help : str or None, the help of --json (None: no such option).
    """
    if force_help:
        p.add_argument("--force", action="store_true", help=force_help)
    if json_help:
        p.add_argument("--json", action="store_true", help=json_help)


def signatory_args(p):
    """Add the signatories' options (``--performed-by``, ``--checked-by``, ``--authorised-by``).

    Parameters
    ----------
    p : argparse.ArgumentParser
    """
    p.add_argument("--performed-by", help="who performed the test (signature block)")
    p.add_argument("--checked-by", help="who checked the results (signature block)")
    p.add_argument("--authorised-by", help="who authorises the report (signature block)")


def history_args(p):
    """Add ``--history`` (the run-history database).

    Parameters
    ----------
    p : argparse.ArgumentParser
    """
    p.add_argument("--history", default=None, metavar="DB",
                   help="run-history database (default $RIGVAL_HISTORY or ./rigval-history.sqlite)")
