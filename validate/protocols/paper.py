"""The paper's four result tables (Niu et al., Sensors 2019), shipped with the package."""

from __future__ import annotations

import pandas as pd

from ..resources import reference_data_dir

FILES = {"table1": "paper_table1_repeatability.csv", "table2": "paper_table2_distance.csv",
         "table3": "paper_table3_speed.csv", "table4": "paper_table4_dynamic.csv"}


def paper_table(name: str) -> pd.DataFrame:
    """One of the paper's tables, as ``reference_data/`` holds it.

    Parameters
    ----------
    name : str, ``table1`` (static repeatability), ``table2`` (distance), ``table3`` (speed) or ``table4``
        (dynamic).

    Returns
    -------
    pandas.DataFrame
    """
    return pd.read_csv(reference_data_dir() / FILES[name])
