"""Regression tests for defects the hostile-user audit (`tools/hostile_audit.py`) found.

Most of the audit's cases run in the suite as they are (`tests/test_hostile.py`, one test
per case id). The ones that cannot (a case that needs a process of its own, or a tuning
run as its fixture) are restated here as small in-process tests named by their case id;
`tests/test_hostile.py` checks that every such case has one, here or in another test file.
"""
