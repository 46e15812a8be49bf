"""The paper's result tables and the sample capture, installed as ``rigval.reference_data`` (data only)."""
