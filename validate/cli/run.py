"""``rigval run``: run one protocol (on its synthetic scenario, or on a session)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .common import EXIT_INPUT, load_protocol_session, outcome_exit, output_args, refuse_existing, session_args


def _print_result(result, as_json: bool):
    if as_json:
        print(json.dumps({"protocol": result.protocol, "version": result.version, "outcome": result.outcome,
                          "verdicts": [{"criterion": v.criterion, "outcome": v.outcome, "value": v.value,
                                        "U": v.U, "unit": v.unit} for v in result.verdicts],
                          "notes": result.notes}))
        return
    print(f"{result.title} ({result.protocol} {result.version}): {result.outcome.upper()}")
    for v in result.verdicts:
        lim = " .. ".join(f"{x:g}" for x in (v.lower_limit, v.upper_limit) if x is not None)
        print(f"  {v.outcome:17s} {v.criterion}: {v.value:.4g} +- {v.U:.2g} {v.unit} (limit {lim})")
    for note in result.notes:
        print(f"  note: {note}")


def add_parser(sub) -> None:
    rn = sub.add_parser("run", help="run one protocol (on its synthetic scenario, or on a session)",
                        description="Run one protocol by name or protocol file. Without --session the protocol "
                                    "makes the synthetic session of its scenario. Prints each criterion's verdict; "
                                    "the exit code is the overall outcome (0 conforms, 1 does not conform, "
                                    "3 inconclusive).",
                        epilog="Example: rigval run <protocol> --out results/<protocol> (the names: rigval protocols)")
    rn.add_argument("protocol", help="protocol name (see 'rigval protocols') or a protocol file")
    rn.add_argument("--session", help="the captured session: a session folder, or what the protocol's file says "
                                      "(a sweep: a folder of session folders)")
    rn.add_argument("--out", help="save the result (result.json + CSV tables) in this folder")
    output_args(rn, "replace an existing result folder")
    session_args(rn)
    rn.set_defaults(func=run)


def run(args) -> int:
    """Run one protocol, on its synthetic scenario or on a session (``rigval run``)."""
    from ..protocols import load_spec, run_protocol
    spec = load_spec(args.protocol)
    out = Path(args.out) if args.out else None
    if not args.force and refuse_existing("run", out):
        return EXIT_INPUT
    session = load_protocol_session(spec.name, args.session, args)
    from tqdm import tqdm
    from ..parallel import executor
    with tqdm(desc=spec.name, unit="step", disable=not sys.stderr.isatty(), leave=False) as bar, \
            executor(args.workers, args.scheduler) as (ex, info):
        result = run_protocol(spec, session, progress=bar.update, executor=ex)
    result.provenance["command_line"] = "rigval " + " ".join(sys.argv[1:]) if sys.argv else ""
    result.provenance["executor"] = info.to_dict()
    if out is not None:
        result.save(out, overwrite=args.force)
    _print_result(result, args.json)
    return outcome_exit(result.outcome)
