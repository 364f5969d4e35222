"""Numerical building blocks shared by the fits: per-pixel least squares, order statistics,
compiled kernels (numba), row bands on a thread pool."""
