"""Fitting: the appearance models' parameters from photographs (Khungurn et al. 2015, supplementary Section 3)."""
