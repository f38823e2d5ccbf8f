"""FMI 2.0 Co-Simulation FMUs of robopid (pythonfmu): the plant and controller slaves, their
variable tables and the builder (``python build_fmus.py``). See docs/fmus.md.

Importing this package imports nothing heavy; the slaves import numpy/numba only after their
requirement check.
"""
