"""The acceptance plan: the protocols a newly built rig must pass, run together for one report.

A plan file (``protocols/acceptance_plan.yaml``) names the protocols in order and the
report's fixed fields (laboratory, customer, who performs, checks and authorises). The
:class:`Acceptance` result holds every protocol result and the identification of the
run; it saves as a folder (``acceptance.json`` + ``results/<protocol>/``) and reloads, so
the report can be rendered again without rerunning anything.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from ..io.errors import InputError
from ..io.rig_file import load_yaml
from ..io.schema import Field, check_mapping
from ..metrology.decision import overall
from ..metrology.instruments import expired_on, instrument_name
from .base import ProtocolResult, _jsonable, find_protocol_file
from . import load_spec, registry, run_protocol

PLAN_FORMAT_VERSION = 1
# the report's signatories: the plan's ``report:`` names each (a name, or {name, function})
SIGNATORIES = ("performed_by", "checked_by", "authorised_by")
EXPIRED_INSTRUMENTS = ("report", "refuse")     # the plan's laboratory.expired_instruments
_TEXT = Field("any", nullable=True)
PREDICTIONS = ("report", "decide")
PLAN_FIELDS = {
    "plan": Field("name", required=True, doc="the plan's name"),
    "format_version": Field("int", PLAN_FORMAT_VERSION, choices=(PLAN_FORMAT_VERSION,), doc="the format's version"),
    "version": Field("any", "1", doc="the plan's own version"),
    "title": Field("any", "Acceptance test", doc="the report's title"),
    "protocols": Field("list", required=True, doc="the protocols to run, in order, each once"),
    "laboratory": Field("mapping", nullable=True, doc="the testing laboratory (below)"),
    "customer": Field("mapping", nullable=True, doc="the customer (below)"),
    "item": Field("mapping", nullable=True, doc="the item tested (below)"),
    "sampling": Field("str", nullable=True, doc='e.g. "not applicable: the whole rig is the item tested"'),
    "report": Field("mapping", nullable=True, doc="the signatories: a name, or {name, function} each (below)"),
    "predictions": Field("str", "report", choices=PREDICTIONS,
                         doc="report: a prediction (the error simulation) is a design check reported apart, and the "
                             "statement of conformity rests on measurements alone (ISO/IEC 17025 7.8.6); decide: "
                             "it counts toward the statement, and the report says so on its first page")}
LABORATORY_FIELDS = {
    "name": _TEXT, "address": _TEXT, "accreditation": _TEXT,
    "expired_instruments": Field("str", "report", choices=EXPIRED_INSTRUMENTS,
                                 doc="an instrument whose calibration had expired at the test: state it in the "
                                     "report, or refuse the run")}
CUSTOMER_FIELDS = {"name": _TEXT, "address": _TEXT}
ITEM_FIELDS = {k: _TEXT for k in ("description", "maker", "model", "serial", "received", "condition")}
REPORT_FIELDS = {k: Field("any", nullable=True, doc="a name, or {name, function}") for k in SIGNATORIES}
SIGNATORY_FIELDS = {"name": _TEXT, "function": _TEXT}
# the plan's declared sections, as the docs print them: (fields, the key prefix)
PLAN_SECTIONS = ((PLAN_FIELDS, ""), (LABORATORY_FIELDS, "laboratory."), (CUSTOMER_FIELDS, "customer."),
                 (ITEM_FIELDS, "item."), (REPORT_FIELDS, "report."))


@dataclass
class Plan:
    name: str
    version: str
    title: str
    protocols: list
    laboratory: dict
    customer: dict
    report: dict
    path: str
    sha256: str
    item: dict = field(default_factory=dict)
    sampling: str = ""
    predictions: str = "report"


def load_plan(name_or_path: str = "acceptance_plan") -> Plan:
    """Read an acceptance plan: its protocols in order, the laboratory, customer, item and report's
    signatories.

    Parameters
    ----------
    name_or_path : str, a plan file's name (found among the protocol files) or its path.

    Returns
    -------
    Plan

    Raises
    ------
    InputError
        For a file that is no plan, of an unknown format version, or naming a protocol not installed.
    """
    path = find_protocol_file(name_or_path)
    data = load_yaml(path)
    if "plan" not in data:
        raise InputError(path, "not an acceptance plan", field="plan", expected="plan: <name>")
    version = data.get("format_version", PLAN_FORMAT_VERSION)
    if type(version) is not int or version != PLAN_FORMAT_VERSION:
        raise InputError(path, f"format_version {version!r} is not known", field="format_version",
                         expected=str(PLAN_FORMAT_VERSION), hint="a newer rigval may read it")
    checked = check_mapping(path, data, PLAN_FIELDS)
    for fields, where in PLAN_SECTIONS[1:]:
        if checked[where.rstrip(".")] is not None:
            check_mapping(path, data[where.rstrip(".")], fields, where)
    protocols = data["protocols"]
    if not protocols:
        raise InputError(path, "must list the protocols to run", field="protocols",
                         expected=f"names among {sorted(registry())}")
    for i, name in enumerate(protocols):
        if not isinstance(name, str) or name not in registry():
            raise InputError(path, f"unknown protocol {name!r}", field=f"protocols[{i}]",
                             expected=f"one of {sorted(registry())}")
        if name in protocols[:i]:
            raise InputError(path, f"protocol {name!r} is listed twice", field=f"protocols[{i}]",
                             expected="each protocol once")
    for key, value in (data.get("report") or {}).items():
        if isinstance(value, dict):
            check_mapping(path, value, SIGNATORY_FIELDS, f"report.{key}.")
        elif value is not None and not isinstance(value, str):
            raise InputError(path, f"{value!r} is not a signatory", field=f"report.{key}",
                             expected="a name, or a mapping {name: ..., function: ...}")
    return Plan(str(data["plan"]), str(data.get("version", "1")), str(data.get("title", "Acceptance test")),
                list(protocols), dict(data.get("laboratory") or {}), dict(data.get("customer") or {}),
                dict(data.get("report") or {}), str(path), hashlib.sha256(Path(path).read_bytes()).hexdigest(),
                dict(data.get("item") or {}), str(data.get("sampling") or ""), checked["predictions"])


SEALED_PLAN = "acceptance.json (plan and outcome, without the report information)"


def sealed_plan_sha256(folder) -> str:
    """SHA-256 of a run's ``acceptance.json`` without its ``info`` (which a reissue amends): the plan, the
    protocols, the outcome and what was not performed or simulated, as they were at the run.

    Parameters
    ----------
    folder : the run folder.

    Returns
    -------
    str, 64 hex digits.
    """
    doc = json.loads((Path(folder) / "acceptance.json").read_text(encoding="utf-8"))
    doc.pop("info", None)
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def seal(folder) -> dict:
    """What a run's results are sealed by in the history: ``{path relative to the run folder: SHA-256}`` for
    every file under ``results/``, and :data:`SEALED_PLAN` for ``acceptance.json`` without its ``info``.

    Parameters
    ----------
    folder : the run folder.

    Returns
    -------
    dict, path -> SHA-256 (hex).
    """
    folder = Path(folder)
    files = {f.relative_to(folder).as_posix(): hashlib.sha256(f.read_bytes()).hexdigest()
             for f in sorted((folder / "results").rglob("*")) if f.is_file()}
    return {**files, SEALED_PLAN: sealed_plan_sha256(folder)}


def changed_since_seal(folder, sealed: dict) -> list[str]:
    """The sealed files of a run folder that are missing or differ from ``sealed``, and files added under
    ``results/`` since: one line each.

    Parameters
    ----------
    folder : the run folder.
    sealed : dict, as :func:`seal` gave it at the run.

    Returns
    -------
    list of str, empty when nothing changed.
    """
    now = seal(folder)
    out = [f"{path}: {'missing' if path not in now else 'changed since the run'}"
           for path, sha in sorted(sealed.items()) if now.get(path) != sha]
    return out + [f"{path}: added since the run" for path in sorted(set(now) - set(sealed))]


@dataclass
class Acceptance:
    """Every protocol result of one acceptance run, with the run's identification.

    ``not_performed`` lists the plan's protocols that were not run, each ``{"protocol", "reason"}``
    (a plan with captured sessions runs only those, and the simulations the lab asks for by name);
    ``simulated`` names the protocols run on synthetic data in a run that also measured a rig."""

    plan: dict
    results: list
    info: dict = field(default_factory=dict)     # report id, dates, lab, customer, rig, command line, ...
    not_performed: list = field(default_factory=list)
    simulated: list = field(default_factory=list)

    @property
    def deciding(self) -> list:
        """The results the statement rests on: the protocols measured, without those simulated at the lab's
        request and, unless the plan says ``predictions: decide``, without predictions (the error simulation),
        which are reported apart as design checks."""
        count = self.plan.get("predictions", "report") == "decide"
        return [r for r in self.results if r.protocol not in self.simulated and (count or not is_prediction(r))]

    @property
    def outcome(self) -> str:
        """The statement over :attr:`deciding`: conforms only when every one conforms; one that does not
        conform makes it not conform; otherwise (one inconclusive, or none measured) inconclusive."""
        return overall(self.deciding)

    @property
    def prediction_check(self):
        """The error simulation's image-noise std beside the static repeatability's measured std, per DOF
        (:func:`rigval.metrology.prediction_check.compare_prediction`), where the plan ran both at one
        station: the prediction made for the static session's own first station, or both on the one synthetic
        scene at its default pose. None otherwise."""
        from ..metrology.prediction_check import compare_prediction
        pred = next((r for r in self.results if is_prediction(r)), None)
        static = next((r for r in self.results if r.protocol == "static_repeatability"), None)
        if pred is None or static is None:
            return None
        ps, ss = pred.provenance.get("session"), static.provenance.get("session")
        same = (ps is not None and ss is not None and ps.get("session_id") == ss.get("session_id")) or (
            ps is None and ss is not None and ss.get("synthetic") and (pred.spec.get("scenario") or {}).get("scene")
            == (static.spec.get("scenario") or {}).get("scene"))
        if not same:
            return None
        sources = pred.tables["sources"]
        rep = static.tables["repeatability"]
        return compare_prediction(sources[sources["source"] == "image noise"], rep[rep["mode"] == "rig"])

    @property
    def complete(self) -> bool:
        """Every protocol of the plan was measured on the one item (a run that can be its baseline)."""
        return not self.not_performed and not self.simulated

    def save(self, folder) -> Path:
        """Write ``acceptance.json`` and ``results/<protocol>/`` into an existing (temporary) folder."""
        folder = Path(folder)
        for r in self.results:
            r.save(folder / "results" / r.protocol)
        (folder / "acceptance.json").write_text(self.document())
        return folder

    def document(self) -> str:
        """``acceptance.json``: the plan, the run's identification (``info``: report id, revision, dates,
        laboratory, ...) and the protocols whose results sit in ``results/``."""
        doc = {"format": "rigval-acceptance", "format_version": 1, "plan": self.plan, "info": self.info,
               "protocols": [r.protocol for r in self.results], "outcome": self.outcome,
               "not_performed": self.not_performed, "simulated": self.simulated}
        return json.dumps(_jsonable(doc), indent=2, sort_keys=True)

    @classmethod
    def load(cls, folder) -> "Acceptance":
        from ..io.errors import read_json_document
        folder = Path(folder)
        doc = read_json_document(folder / "acceptance.json", "rigval-acceptance")
        results = [ProtocolResult.load(folder / "results" / name) for name in doc["protocols"]]
        return cls(doc["plan"], results, doc["info"], list(doc.get("not_performed", [])),
                   list(doc.get("simulated", [])))


def is_prediction(result) -> bool:
    """A result of a protocol that predicts (its class's ``prediction``) rather than measures.

    Parameters
    ----------
    result : ProtocolResult

    Returns
    -------
    bool
    """
    protocol = registry().get(result.protocol)
    return bool(getattr(protocol, "prediction", False))


def amended_info(info: dict, amendments: dict) -> tuple[dict, list]:
    """``info`` (an acceptance's report information) with the fields of ``amendments`` (``{"customer.name":
    value, ...}``, dotted paths) replaced, and the list of changes ``[{field, old, new}]`` a reissue records.

    Parameters
    ----------
    info : dict
    amendments : dict, dotted field -> new value.

    Returns
    -------
    info : dict, a copy with the changes.
    changes : list of dict.
    """
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in info.items()}
    changes = []
    for path, value in amendments.items():
        section, key = path.split(".")
        before = (out.get(section) or {}).get(key, "")
        if before != value:
            out[section] = {**(out.get(section) or {}), key: value}
            label = {"laboratory": "laboratory", "customer": "customer"}.get(section) or key.replace("_", " ")
            changes.append({"field": path, "label": label if section == "sign" else f"{label} {key}",
                            "old": before, "new": value})
    return out, changes


def session_dates(results) -> str | None:
    """The date (or 'first to last' dates) the captured sessions of ``results`` record in their session.yaml;
    None when none records one (synthetic sessions).

    Parameters
    ----------
    results : iterable of ProtocolResult.

    Returns
    -------
    str or None
    """
    dates = sorted({str(s["date"])[:10] for r in results for s in r.sessions if s.get("date")})
    if not dates:
        return None
    return dates[0] if len(dates) == 1 else f"{dates[0]} to {dates[-1]}"


def design_session(sessions: dict):
    """The captured session a prediction protocol (error simulation) is made for: the static repeatability
    session, else the first captured one; None when nothing was captured. Its rig file, control field and
    first station are the lab's, so the prediction is for the rig under test.

    Parameters
    ----------
    sessions : dict, protocol name -> what it loaded (:func:`captured_sessions`).

    Returns
    -------
    Session or None
    """
    ordered = {k: sessions[k] for k in ("static_repeatability",) if k in sessions} | sessions
    for candidate in captured_sessions(ordered):
        if getattr(candidate, "rig", None) is not None and getattr(candidate, "detections", None) is not None:
            return candidate
    return None


def captured_sessions(sessions: dict):
    """Every session object of ``sessions`` (protocol name -> a session, a list of them, or of
    ``(part, session)`` pairs), in order.

    Parameters
    ----------
    sessions : dict

    Yields
    ------
    Session
    """
    for s in sessions.values():
        for candidate in (s if isinstance(s, list) else [s]):
            yield candidate[1] if isinstance(candidate, tuple) else candidate


def refuse_expired_instruments(plan: Plan, sessions: dict) -> None:
    """Under the plan's ``laboratory.expired_instruments: refuse``, an :class:`InputError` naming the first
    instrument of a captured session whose calibration was due before the session's date (today's when the
    session states none). The default, ``report``, runs and states the deviation in the report.

    Parameters
    ----------
    plan : Plan
    sessions : dict, protocol name -> what it loaded.

    Raises
    ------
    InputError
    """
    if plan.laboratory.get("expired_instruments", "report") != "refuse":
        return
    today = dt.date.today().isoformat()
    for s in captured_sessions(sessions):
        meta = getattr(s, "metadata", None) or {}
        when = str(meta.get("date") or today)[:10]
        for i, inst in enumerate(meta.get("instruments") or []):
            due = expired_on(inst, when)
            if due is not None:
                raise InputError(Path(s.path or ".") / "session.yaml",
                                 f"the calibration of the {instrument_name(inst)} was due on {due.isoformat()}, "
                                 f"before the date of test {when}", field=f"instruments[{i}].due_date",
                                 expected="instruments in calibration on the date of test (the plan "
                                          f"{Path(plan.path).name} sets laboratory.expired_instruments: refuse)",
                                 hint="recalibrate the instrument and measure again, or set "
                                      "laboratory.expired_instruments: report to state the deviation in the report")


def _protocol_task(job) -> ProtocolResult:
    spec, session = job
    return run_protocol(spec, session)                # in a worker: its trials run there, one after another


def _with_figures(result: ProtocolResult) -> ProtocolResult:
    from .figures import drawn_figures
    result.drawn_figures = drawn_figures(result.as_saved(), registry()[result.protocol])   # as a report draws them
    return result


def _run_protocols(jobs, progress, executor, draw: bool = False) -> list:
    """Each ``(spec, session)``'s result, in order. The protocols are independent: with an executor of
    several workers they run side by side, one per task (``progress`` then counts protocols), except those
    that time the computer (:attr:`Protocol.measures_time`), run alone afterwards; in this process each
    spreads its own trials over ``executor``. ``draw``: each result's report figures drawn here as soon as it
    is made (:attr:`ProtocolResult.drawn_figures`), while the workers go on with the others."""
    from ..parallel import SerialExecutor, ordered_map
    finish = _with_figures if draw else (lambda result: result)
    alone = [getattr(registry()[spec.name], "measures_time", False) for spec, _ in jobs]
    if executor is None or isinstance(executor, SerialExecutor):
        done = iter([finish(run_protocol(*job, progress, executor=executor)) for job, a in zip(jobs, alone) if not a])
    else:
        done = []
        for result in ordered_map(executor, _protocol_task, [job for job, a in zip(jobs, alone) if not a]):
            done.append(finish(result))          # all of them, before anything is timed
            if progress is not None:
                progress(1)
        done = iter(done)
    out = []
    for job, a in zip(jobs, alone):
        if a:
            out.append(finish(run_protocol(*job, progress, executor=executor)))
            out[-1].provenance["timing"] = "run alone: no other protocol of the run beside it"
        else:
            out.append(next(done))
    return out


def run_acceptance(plan: Plan, sessions: dict | None = None, progress=None, simulate=None,
                   executor=None, draw_figures: bool = False) -> Acceptance:
    """Run the plan's protocols.

    Parameters
    ----------
    sessions : protocol name -> session (or what the protocol loads). None or empty: every protocol
        runs on the synthetic session of its scenario (a demonstration or planning run).
    simulate : protocol names to run on their synthetic scenario although other protocols have captured
        sessions; the rest of the plan without a session is *not performed*, except a prediction
        (error simulation), which is made for the captured rig (:func:`design_session`). Simulated protocols are
        marked, and the overall statement covers only what was measured.
    executor : where the protocols run (``concurrent.futures`` style, :mod:`rigval.parallel`): with several
        workers, side by side, one protocol per task; in this process (None, or one worker) one after another,
        each spreading its independent trials (the error simulation's Monte Carlo) over it. Results never
        depend on it.
    draw_figures : draw each result's report figures as soon as it is made, while the workers go on with the
        other protocols (:attr:`ProtocolResult.drawn_figures`; the report of the run uses them,
        :func:`rigval.report.issue.write_reports`).

    Returns
    -------
    Acceptance
    """
    sessions = sessions or {}
    simulate = list(simulate or [])
    for name in simulate:
        if name not in plan.protocols:
            raise InputError("--simulate", f"{name!r} is not a protocol of the plan", field="--simulate",
                             expected=f"one of {plan.protocols}")
        if name in sessions:
            raise InputError("--simulate", f"{name!r} has a captured session", field="--simulate",
                             expected="a protocol of the plan without --session")
    refuse_expired_instruments(plan, sessions)
    captured = bool(sessions)
    design = design_session(sessions)
    jobs, not_performed = [], []
    for name in plan.protocols:
        session = sessions.get(name)
        if captured and session is None and name not in simulate:
            if getattr(registry()[name], "prediction", False) and design is not None:
                session = design                 # a prediction for the lab's rig, from its own files
            else:
                not_performed.append({"protocol": name, "title": load_spec(name).title, "reason":
                                      f"no captured session was given (--session {name}=FOLDER), and no "
                                      "simulation was asked for"})
                continue
        jobs.append((load_spec(name), session))
    results = _run_protocols(jobs, progress, executor, draw_figures)
    plan_doc = {"name": plan.name, "version": plan.version, "title": plan.title, "protocols": plan.protocols,
                "laboratory": plan.laboratory, "customer": plan.customer, "item": plan.item,
                "predictions": plan.predictions,
                "sampling": plan.sampling, "report": plan.report,
                "path": plan.path, "sha256": plan.sha256}
    return Acceptance(plan_doc, results, not_performed=not_performed, simulated=simulate if captured else [])
