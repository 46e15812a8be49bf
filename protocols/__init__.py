"""The lab-editable protocol files, installed as ``rigval.protocol_files`` (data only)."""
