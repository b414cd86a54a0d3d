"""Trajectory-tracking guidance (eqs 44-48) and reference differentiators."""
