"""Seeing the robots: frame sources, calibration, mark detection, the tracker, offline tools."""
