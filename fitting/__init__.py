"""The library (``cbm.fitting``): captures in, relightable models out, and their evaluation.

Knows nothing of GL, glfw or imgui.  ``io`` reads and writes files, ``models`` fits and renders
(in numpy) each model, ``numerics`` holds the shared solvers and kernels, ``text`` is thesis
chapter 4.  See docs/ARCHITECTURE.md.
"""
