"""What an acceptance report says, from the saved results: the template's variables (:func:`context`),
each verdict's value, uncertainty, limit and risk as stated (GUM 7.2.6 rounding), the sessions, inputs,
instruments, environment and signatories. :mod:`.render` turns them into HTML and PDF.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from .. import __version__
from ..metrology.decision import CONFORMS, CONSISTENCY_TEST, DOES_NOT_CONFORM, INCONCLUSIVE, RISK_TEXT, RULE_TEXT, Rule
from ..metrology.instruments import expired_on, instrument_name
from ..protocols import protocol_for
from .figures import figures_for, svg_text
from .numbers import with_uncertainty
from ..io.units import unit_text, units_in_text
from .tables import presented, readable_text


def fmt(v) -> str:
    """A table cell: 4 significant digits for floats, as is otherwise.

    Parameters
    ----------
    v : a cell's value.

    Returns
    -------
    str
    """
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return "inf" if np.isinf(v) else "-"
        if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
            return f"{v:.3e}"
        return f"{v:.4g}"
    return "" if v is None else str(v)


def _limit_text(v) -> str:
    parts = [fmt(x) for x in (v.lower_limit, v.upper_limit) if x is not None]
    return _with_unit(" .. ".join(parts) if len(parts) == 2 else ("≤ " if v.upper_limit is not None else "≥ ") + parts[0],
                      v.unit)


def _nearest_limit(verdicts):
    """The verdict whose result lies relatively closest to its limit (the worst outcome first)."""
    order = {DOES_NOT_CONFORM: 0, INCONCLUSIVE: 1}
    def key(v):
        scale = max((abs(x) for x in (v.lower_limit, v.upper_limit) if x is not None), default=1.0) or 1.0
        margin = v.margin / scale if v.margin is not None and np.isfinite(v.margin) else np.inf
        return order.get(v.outcome, 2), margin
    return min(verdicts, key=key) if verdicts else None


def _protocol_summary(r, predicted: bool) -> dict:
    v = _nearest_limit(r.verdicts)
    counts = {o: sum(x.outcome == o for x in r.verdicts) for o in (CONFORMS, INCONCLUSIVE, DOES_NOT_CONFORM)}
    return {"protocol": r.protocol, "title": r.title, "outcome": r.outcome, "predicted": predicted,
            "criteria": len(r.verdicts), "counts": ", ".join(f"{n} {o}" for o, n in counts.items() if n),
            "nearest": "no criterion could be judged (see the protocol's annex)" if v is None else f"{readable_text(v.criterion)}: {_with_unit(_value_text(v), v.unit)}, "
                                            f"U = {_uncertainty_text(v)}, limit {_limit_text(v)}"}


def _with_unit(text: str, unit: str) -> str:
    unit = unit_text(unit)
    return f"{text} {unit}" if unit else text


def _camera_label(name: str, serial: str | None, lens: str | None) -> str:
    """``cam0 (serial S, equidistant lens)``: a camera as the report's item names it."""
    said = [x for x in (serial and f"serial {serial}", lens and f"{lens} lens") if x]
    return f"{name} ({', '.join(said)})" if said else name


def _first(results, key, default=""):
    for r in results:
        for s in r.sessions:
            if s.get(key):
                return s[key]
    return default


def _merged(default: dict, *sources) -> dict:
    """``default`` updated by each source's non-empty values, in order."""
    out = dict(default)
    for src in sources:
        out.update({k: v for k, v in (src or {}).items() if v})
    return out


def signatories(plan: dict, info: dict) -> list[dict]:
    """Who performed, checked and authorised, with their functions: the plan's, then the command line's.

    Parameters
    ----------
    plan : dict, the acceptance plan (its ``report``: the signatories it names).
    info : dict, the run's information (its ``sign``: the command line's).

    Returns
    -------
    list of dict, one per signatory (``key``, ``role``, ``name``, ``function``), in the order they sign.
    """
    out = []
    for key, role in (("performed_by", "Performed by"), ("checked_by", "Checked by"),
                      ("authorised_by", "Authorised by")):
        entry = {"name": "", "function": ""}
        for source in ((plan.get("report") or {}).get(key), (info.get("sign") or {}).get(key)):
            if isinstance(source, str) and source:
                entry["name"] = source
            elif isinstance(source, dict):
                entry.update({k: v for k, v in source.items() if v})
        out.append({"key": key, "role": role, **entry})
    return out


def _environment(results) -> list[dict]:
    """One row per protocol session: the conditions it recorded, when, and how long the capture took."""
    rows = []
    for r in results:
        for s in r.sessions:
            env = dict(s.get("environment") or {})
            span = s.get("capture_span_s")
            rows.append({"protocol": r.protocol, "session": s.get("session_id", ""),
                         "temperature": _env_value(env.pop("temperature_C", None), "°C"),
                         "humidity": _env_value(env.pop("humidity_percent", None), "%"),
                         "pressure": _env_value(env.pop("pressure_hPa", None), "hPa"),
                         "date": s.get("date") or "not recorded",
                         "span": f"{span:.1f} s" if span is not None else "not recorded",
                         "other": ", ".join(f"{k} = {v}" for k, v in sorted(env.items())),
                         "source": "simulated (scenario default)" if s.get("synthetic") else "recorded with the session"})
    return [r for i, r in enumerate(rows) if r not in rows[:i]]


def _env_value(v, unit: str) -> str:
    return "not recorded" if v is None else f"{v:g} {unit}"


def _file_name(path: str) -> str:
    """Where a protocol or plan file came from, without the machine's install path."""
    from pathlib import Path
    from ..resources import protocol_dir
    if not path:
        return ""
    inside = Path(path).resolve().is_relative_to(protocol_dir().resolve())
    return f"{Path(path).name} (built in)" if inside else Path(path).name


def _section(r, protocol, annex: str, fig_no: int, drawn=None) -> dict:
    drawn = drawn if drawn is not None else [(caption, svg_text(fig)) for caption, fig in figures_for(r)]
    figs = [{"number": fig_no + i + 1, "caption": caption, "svg": svg} for i, (caption, svg) in enumerate(drawn)]
    tables = [{"parts": presented(df, caption), "notes": [readable_text(n) for n in notes]}
              for caption, df, notes in (protocol.report_tables(r) if protocol else ())]
    return {"name": r.protocol, "version": r.version, "title": r.title, "outcome": r.outcome,
            "predicted": bool(protocol and protocol.prediction), "annex": annex, "figures": figs,
            "notes": [readable_text(n) for n in r.notes], "tables": tables}


def _method(r) -> dict:
    spec = r.spec
    seeds = {k: v["seed"] for k, v in (spec.get("scenario") or {}).items() if isinstance(v, dict) and "seed" in v}
    if "seed" in spec.get("parameters", {}):
        seeds["parameters"] = spec["parameters"]["seed"]
    return {"name": r.protocol, "version": r.version, "title": r.title, "file": _file_name(spec.get("path", "")),
            "sha256": spec.get("sha256", ""), "text": spec.get("text", ""),
            "parameters": ", ".join(f"{k} = {fmt(v) if not isinstance(v, list) else v}"
                                    for k, v in spec.get("parameters", {}).items()),
            "seeds": json.dumps(seeds, sort_keys=True) if seeds else "none"}


INSTRUMENT_FIELDS = ("role", "maker", "model", "serial", "certificate", "due_date", "calibration_date",
                     "calibrated_by", "calibration_accreditation", "traceability", "uncertainty")


def _expired(instrument: dict, test_date) -> str | None:
    """The deviation to state when ``instrument``'s calibration was due before the date of test."""
    due = expired_on(instrument, test_date)
    if due is None:
        return None
    return (f"The calibration of the {instrument_name(instrument)} was due on {due.isoformat()}, before the date "
            f"of test {str(test_date)[:10]}: its results rest on an instrument whose calibration had expired.")


def context(acc, issued: str, final: bool = False, figures: dict | None = None) -> dict:
    """Everything the template shows, from an :class:`~rigval.protocols.acceptance.Acceptance`;
    ``final``: the issue to be signed (no DRAFT mark); ``figures``: protocol name -> its figures as
    ``(caption, svg_text)``, drawn already from the same result (drawn here otherwise).

    Parameters
    ----------
    acc : Acceptance
    issued : str, the issue's UTC date and time (ISO).
    final : bool
    figures : dict, optional.

    Returns
    -------
    dict, the template's variables.
    """
    info, plan, results = acc.info, acc.plan, acc.results
    simulated = set(getattr(acc, "simulated", []))
    measured = [r for r in results if r.protocol not in simulated] or results    # what describes the item
    verdicts, sections, summary, inputs, instruments, spot_stages = [], [], [], [], [], []
    deviations_found = []
    synthetic = any(s.get("synthetic") for r in results for s in r.sessions)
    for i, r in enumerate(results):
        protocol = protocol_for(r.protocol)
        section = _section(r, protocol, f"A{i + 3}", sum(len(s["figures"]) for s in sections),
                           (figures or {}).get(r.protocol))
        sections.append(section)
        summary.append(_protocol_summary(r, section["predicted"] or r.protocol in simulated))
        for v in r.verdicts:
            verdicts.append({"protocol": r.protocol, "criterion": readable_text(v.criterion),
                             "value": _with_unit(_value_text(v), v.unit),
                             "unit": unit_text(v.unit), "U": _uncertainty_text(v), "uncertainty": readable_text(v.uncertainty),
                             "limit": _limit_text(v), "outcome": v.outcome, "predicted": section["predicted"],
                             "risk": _risk_text(v)})
        for s in r.sessions:
            for name, h in sorted((s.get("files_sha256") or {}).items()):
                inputs.append({"protocol": r.protocol, "name": f"{s.get('session_id', '')}: {name}", "sha256": h})
            stage = (s.get("derived") or {}).get("detections")
            if stage:
                spot_stages.append(_spot_stage(r.protocol, s.get("session_id", ""), stage))
            for inst in s.get("instruments", []) or []:
                entry = {**{k: units_in_text(inst.get(k, "") or "not stated") for k in INSTRUMENT_FIELDS},
                         "simulated": bool(s.get("synthetic"))}
                if entry not in instruments:
                    instruments.append(entry)
                    expired = _expired(inst, s.get("date") or info.get("test_date"))
                    if expired:
                        deviations_found.append(expired)
    prediction_notes = _add_prediction_check(acc, sections)
    rules = sorted({v.rule for r in results for v in r.verdicts})
    # the rig and field are described by the result that holds their layout (and the session's file hashes)
    layout = next((r for r in measured if "layout_cameras" in r.tables), None)
    files = ((layout.provenance.get("session") or {}).get("files_sha256") or {}) if layout else {}
    rig_file = next((k for k in files if k.startswith("rig.yaml")), "")
    field_file = next((k for k in files if k.startswith("control_field")), "")
    leds = layout.tables.get("layout_leds") if layout else None
    cameras = list(layout.tables["layout_cameras"]["camera"]) if layout is not None else []
    serials = (_first(measured, "rig", {}) or {}).get("cameras") or {}
    lenses = (_first(measured, "rig", {}) or {}).get("lenses") or {}         # stated only where a fisheye is
    deviations = list(info.get("deviations", [])) + deviations_found
    for p in getattr(acc, "not_performed", []):
        summary.append({"protocol": p["protocol"], "title": p.get("title", p["protocol"]), "outcome": "not performed",
                        "predicted": False, "criteria": 0, "counts": "", "nearest": p["reason"]})
        deviations.append(f"Protocol {p['protocol']} of the plan was not performed: {p['reason']}. The overall "
                          "statement covers only the protocols performed.")
    for name in sorted(simulated):
        deviations.append(f"Protocol {name} was run on synthetic data at the laboratory's request; its result is "
                          "a simulation of the rig's design, not a measurement of the item, and is not part of "
                          "the overall statement.")
    if info.get("sessions_dated") and info.get("sessions_dated") != info.get("test_date"):
        deviations.append(f"The date of test stated ({info.get('test_date')}) is not the date the sessions record "
                          f"({info['sessions_dated']}).")
    if synthetic:
        deviations.insert(0, "Synthetic data: the sessions were generated by the suite's simulator from each "
                             "protocol's scenario (seeded); no physical measurement was made. The reference "
                             "instruments and the environmental conditions listed are simulated.")
    return {
        "title": plan.get("title", "Acceptance test"), "report_id": info["report_id"], "issued": issued,
        "revision": int(info.get("revision", 1)), "revisions": list(info.get("revisions", [])), "final": final,
        "history_head": info.get("history_head"),
        "outcome": acc.outcome, "predicted_any": any(v["predicted"] for v in verdicts),
        "predictions_decide": plan.get("predictions", "report") == "decide", "prediction_notes": prediction_notes,
        "verdicts": verdicts, "summary": summary,
        "rule_text": " ".join(RULE_TEXT[r] for r in rules if r != Rule.TEST),
        "annex_rule_text": " ".join([RULE_TEXT[r] for r in rules] + [RISK_TEXT]),
        # a plan may leave them out: the report says so rather than fail
        "lab": _merged({"name": "not stated", "address": "not stated", "accreditation": "not stated"},
                       plan.get("laboratory"), info.get("laboratory")),
        "customer": _merged({"name": "not stated", "address": "not stated"}, plan.get("customer"),
                            info.get("customer")),
        "item": _merged({"description": "multi-camera 6-DOF measurement rig", "maker": "not stated",
                         "model": "not stated", "received": "not stated", "condition": "not stated"},
                        _first(results, "rig", {}), plan.get("item"), info.get("item")),
        "sampling": plan.get("sampling") or "not applicable: the whole rig is the item tested",
        "rig": {"serial": info.get("rig_serial") or _first(results, "rig_serial"),
                "calibration_id": _first(results, "calibration_id"), "cameras": len(cameras),
                "camera_names": ", ".join(_camera_label(c, serials.get(c), lenses.get(c)) for c in cameras),
                "calibration_file": rig_file, "calibration_sha256": files.get(rig_file, "")},
        "field": {"n": len(leds) if leds is not None else "", "file": field_file,
                  "sha256": files.get(field_file, ""),
                  "survey": (f"standard uncertainty up to {leds['sigma_mm'].max():.3g} mm per coordinate"
                             if leds is not None else "")},
        "site": info.get("site") or _first(results, "site") or "not stated",
        "operator": info.get("operator") or _first(results, "operator"),
        "test_date": info.get("test_date", "") + (" (the date of the capture)" if info.get("sessions_dated") ==
                                                  info.get("test_date") and info.get("test_date") else ""),
        "data_kind": "synthetic sessions (simulator)" if synthetic else "captured sessions", "synthetic": synthetic,
        "methods": [_method(r) for r in results], "environment": _environment(results),
        "instruments": instruments, "deviations": deviations or ["none"], "sections": sections,
        "signatories": signatories(plan, info), "software": _software_text(results),
        "command_line": info.get("command_line", ""), "raw_results": info.get("raw_results", "results/"),
        "plan": {**plan, "file": _file_name(plan.get("path", ""))}, "inputs": inputs, "spot_stages": spot_stages,
        "last_annex": f"A{len(results) + 3}",
    }


def _add_prediction_check(acc, sections) -> list[str]:
    """The prediction set beside the measurement (:attr:`Acceptance.prediction_check`) as a table of the
    prediction's section; for page 1, a disagreement in one sentence (none when they agree)."""
    from ..metrology.prediction_check import AGREES, check_notes
    check = getattr(acc, "prediction_check", None)
    section = next((s for s in sections if s["predicted"]), None)
    if check is None or section is None or not len(check):
        return []
    section["tables"].append({"parts": presented(check, "Prediction against measurement: the std of image noise "
                                                        "alone, predicted from the stated sources, beside the static "
                                                        "repeatability measured at the same station"),
                              "notes": [readable_text(n) for n in check_notes(check)]})
    if (check["outcome"] == AGREES).all():
        return []
    return [f"the prediction's image noise disagrees with the measured static repeatability in "
            f"{', '.join(check.loc[check['outcome'] != AGREES, 'dof'])}: the lab's stated uncertainties do not "
            f"describe the rig (Annex {section['annex']})."]


def _spot_stage(protocol: str, session_id: str, stage: dict) -> dict:
    """The spot-extraction stage of an image session, for the report: what ran and per-camera quality."""
    q = pd.DataFrame(stage.get("quality") or {})
    first = [c for c in ("camera", "frames", "spots_per_frame", "min_spots", "clipped_spots") if c in q]
    q = q[first + sorted(c for c in q.columns if c not in first)]
    ex = stage.get("executor") or {}
    params = stage.get("spot_extraction") or {}
    bag = stage.get("bag") or {}
    return {"protocol": protocol, "session": session_id, "frames": stage.get("frames", ""),
            "images": len(stage.get("images_sha256") or {}),
            "bag": (f"ROS bag {bag['bag']}: " + "; ".join(
                f"{cam} from {topic} ({bag['messages'].get(topic, '?')} {bag['message_types'].get(topic, '').rsplit('/', 1)[-1]} "
                f"messages{', JPEG: lossy' if topic in bag.get('lossy_topics', []) else ''})"
                for cam, topic in bag["topics"].items())) if bag else "",
            "executor": f"{ex.get('kind', '?')} x {ex.get('workers', '?')}" + (f" at {ex['address']}"
                                                                              if ex.get("address") else ""),
            "parameters": ", ".join(f"{k} = {v}" for k, v in params.items()),
            "table": presented(q.rename(columns=lambda c: c.replace("rejected_", "rejected: ")),
                               f"Spot extraction quality per camera, session {session_id}")}


def _value_text(v) -> str:
    """A verdict's result rounded to the decimal place of its uncertainty (GUM 7.2.6)."""
    return with_uncertainty(v.value, v.U, _asymmetric_low(v))[0]


def _asymmetric_low(v):
    return v.U_low if v.U_low is not None and np.isfinite(v.U_low) and not np.isclose(v.U_low, v.U) else None


def _is_test(v) -> bool:
    """A consistency test's verdict (results before 0.4.0 recorded it under the guarded rule)."""
    return v.rule == Rule.TEST or (v.U == 0 and v.uncertainty.startswith(CONSISTENCY_TEST))


def _risk_text(v) -> str:
    """The specific risk of a verdict's statement, as the rule promises it (the rule text says what it is)."""
    if v.outcome == INCONCLUSIVE:
        return "no risk: no statement made"
    if _is_test(v):
        return f"risk p = {v.risk:.2g} (the test's p-value)" if v.outcome == DOES_NOT_CONFORM else \
            "risk not stated (a test)"
    if not np.isfinite(v.risk):
        return "risk not evaluated"
    if v.risk == 0 and v.U == 0:
        return "risk 0 (an exact value)"
    return f"risk {100 * v.risk:.2g} %" if v.risk >= 1e-6 else "risk < 0.0001 %"


def _uncertainty_text(v) -> str:
    """A verdict's uncertainty as stated: U, or -U_low / +U where it is not symmetric, at most two significant
    digits (rounded up), with its unit; a consistency test has none."""
    if _is_test(v):
        return "none: a test"
    _, U, U_low = with_uncertainty(v.value, v.U, _asymmetric_low(v))
    return _with_unit(f"−{U_low} / +{U}" if U_low is not None else U, v.unit)


def _software_text(results) -> str:
    """The software the results were computed with, as they recorded it (not the rendering environment's)."""
    env = next((r.provenance["software"] for r in results if "software" in r.provenance), None)
    if env is None:                         # results saved before 0.2.0 recorded nothing
        return f"not recorded in the results (rendered with rigval {__version__})"
    libs = "; ".join(f"{k} {v}" for k, v in env.get("libraries", {}).items())
    return f"rigval {env['rigval']}; Python {env['python']}; {libs}; {env['platform']}; computer {env['computer']}"
