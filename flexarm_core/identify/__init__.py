"""Identifying omega0.

The estimators (algebraic, SVF least squares) and the filter they share, the acceptance rule of an
identification (supervisor) with its judge and precision, the running link fit and the residual monitor.
"""
