"""Surge and heading controllers (AITSMC, ASMC) and thrust allocation."""
