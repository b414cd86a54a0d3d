"""Hydrodynamic coefficient formulas shared by the plant and the controllers' nominal model."""
