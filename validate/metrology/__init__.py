"""Metrology: statistics, uncertainty, decision rules, reference instruments, registration, time sync."""
