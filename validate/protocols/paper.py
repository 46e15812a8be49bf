"""The paper's four result tables (Niu et al., Sensors 2019), shipped with the package."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

DATA = Path(__file__).resolve().parents[1] / "data"
FILES = {"table1": "paper_table1_repeatability.csv", "table2": "paper_table2_distance.csv",
         "table3": "paper_table3_speed.csv", "table4": "paper_table4_dynamic.csv"}


def paper_table(name: str) -> pd.DataFrame:
    """One of ``table1`` (static repeatability), ``table2`` (distance), ``table3`` (speed), ``table4`` (dynamic)."""
    return pd.read_csv(DATA / FILES[name])
