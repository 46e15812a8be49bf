"""The report templates and stylesheet, installed as ``rigval.report_templates`` (data only)."""
