"""Mechanism diagnostics (issue: synthetic calibration and diagnostics). ``python -m rawslam_exp.diagnose``."""
