"""Reference instruments: identity and uncertainty statement (their simulation: ``rigval.simulate.reference``).

A laser tracker measures a spherically mounted retroreflector (SMR) on the rig. Its
accuracy statement has the form of ISO 10360-10 / ASME B89.4.19 MPEs, A + L/K written
here as ``a_mm + b_um_per_m * L``, separately for the ranging (along the beam) and the
transverse (across the beam) direction; the standard uncertainty of a coordinate is
MPE / sqrt(3) (a rectangular bound) unless a certificate gives a standard uncertainty.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np



@dataclass
class Identity:
    """Who the instrument is, for the report and the audit trail."""

    role: str = "laser tracker"
    maker: str = ""
    model: str = ""
    serial: str = ""
    certificate: str = ""
    due_date: str = ""
    # traceability (ISO/IEC 17025 7.8.4.1 a): who calibrated it, when, under which accreditation, and the
    # chain of calibrations to the SI
    calibration_date: str = ""
    calibrated_by: str = ""
    calibration_accreditation: str = ""
    traceability: str = ""

    def to_dict(self) -> dict:
        return asdict(self)


def expired_on(instrument: dict, test_date):
    """The date an instrument's calibration was due, when that is before the test.

    Parameters
    ----------
    instrument : dict, the instrument's identity (its ``due_date``, an ISO date or text starting with one).
    test_date : str, the test's ISO date (or text starting with one).

    Returns
    -------
    datetime.date or None: None when the calibration was not due before the test, or either date is not stated
    or not a date.
    """
    import datetime as dt
    due, when = instrument.get("due_date"), test_date
    if not due or not when:
        return None
    try:
        due_d = dt.date.fromisoformat(str(due)[:10])
        when_d = dt.date.fromisoformat(str(when)[:10])
    except ValueError:
        return None
    return due_d if due_d < when_d else None


def instrument_name(instrument: dict) -> str:
    """``"laser tracker (serial LT-1)"``: the instrument's role and serial, for a message.

    Parameters
    ----------
    instrument : dict, the instrument's identity (``role``, ``serial``).

    Returns
    -------
    str
    """
    return instrument.get("role", "instrument") + (f" (serial {instrument['serial']})"
                                                   if instrument.get("serial") else "")


def example_identity(role: str, model: str, serial: str, certificate: str) -> Identity:
    """The identity of a simulated instrument: example maker, calibration and chain, never a real one.

    Parameters
    ----------
    role, model, serial, certificate : str, what the simulated instrument is called.

    Returns
    -------
    Identity
    """
    return Identity(role, "Example", model, serial, certificate, "2027-12-31", calibration_date="2026-06-30",
                    calibrated_by="Example Calibration Laboratory", calibration_accreditation="example accreditation",
                    traceability="SI metre and radian through the calibrating laboratory's national standards")


@dataclass
class MPE:
    """A maximum permissible error ``a_um + b_um_per_m * L`` (L in m), micrometres."""

    a_um: float
    b_um_per_m: float = 0.0

    def at(self, length_mm) -> np.ndarray:
        """The bound in mm at distance(s) ``length_mm``."""
        return (self.a_um + self.b_um_per_m * np.asarray(length_mm, float) / 1000.0) / 1000.0

    def text(self) -> str:
        return f"{self.a_um:g} um + {self.b_um_per_m:g} um/m"


@dataclass
class LaserTracker:
    """A laser tracker with ranging and transverse accuracy statements.

    ``certificate_u_mm`` (a standard uncertainty per coordinate from a calibration
    certificate) replaces the MPE-derived uncertainty when given.
    """

    identity: Identity = field(default_factory=lambda: example_identity("laser tracker", "LT-1", "LT0001", "CAL-LT-0001"))
    ranging: MPE = field(default_factory=lambda: MPE(10.0, 0.3))
    transverse: MPE = field(default_factory=lambda: MPE(15.0, 6.0))
    certificate_u_mm: float | None = None

    def statement(self) -> str:
        if self.certificate_u_mm is not None:
            return f"standard uncertainty {self.certificate_u_mm * 1000:g} um per coordinate (certificate)"
        return (f"MPE ranging {self.ranging.text()}, transverse {self.transverse.text()}; "
                "taken as rectangular bounds (u = MPE / sqrt(3))")

    def point_covariance(self, points_tracker: np.ndarray) -> np.ndarray:
        """(n, 3, 3) covariance (mm^2) of measured points given in the tracker frame (origin at the tracker)."""
        p = np.atleast_2d(np.asarray(points_tracker, float))
        L = np.linalg.norm(p, axis=1)
        d = p / L[:, None]
        if self.certificate_u_mm is not None:
            return np.broadcast_to(np.eye(3) * self.certificate_u_mm**2, (p.shape[0], 3, 3)).copy()
        ur = self.ranging.at(L) / np.sqrt(3.0)
        ut = self.transverse.at(L) / np.sqrt(3.0)
        ddT = d[:, :, None] * d[:, None, :]
        return ur[:, None, None] ** 2 * ddT + ut[:, None, None] ** 2 * (np.eye(3) - ddT)

    def length_uncertainty(self, p1_tracker: np.ndarray, p2_tracker: np.ndarray) -> np.ndarray:
        """Standard uncertainty (mm) of the distance between two measured points (independent errors)."""
        p1 = np.atleast_2d(p1_tracker)
        p2 = np.atleast_2d(p2_tracker)
        e = (p2 - p1) / np.linalg.norm(p2 - p1, axis=1, keepdims=True)
        C = self.point_covariance(p1) + self.point_covariance(p2)
        return np.sqrt(np.einsum("ni,nij,nj->n", e, C, e))


@dataclass
class SixDofProbe:
    """A 6-DOF tracker probe: pose reference with standard uncertainties per axis."""

    identity: Identity = field(default_factory=lambda: example_identity("6-DOF probe", "P-6", "P0001", "CAL-P-0001"))
    u_position_mm: float = 0.03
    u_rotation_deg: float = 0.003

    def statement(self) -> str:
        return f"standard uncertainty {self.u_position_mm * 1000:g} um per axis, {self.u_rotation_deg:g} deg per axis"


@dataclass
class RotaryEncoder:
    """A rotary table's angle encoder: angle reference with a stated MPE (deg)."""

    identity: Identity = field(default_factory=lambda: example_identity("rotary table", "RT-1", "RT0001", "CAL-RT-0001"))
    mpe_deg: float = 0.002

    def statement(self) -> str:
        return f"MPE {self.mpe_deg:g} deg (u = MPE / sqrt(3))"
