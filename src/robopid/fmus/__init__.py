"""FMI 2.0 Co-Simulation FMUs of robopid (pythonfmu). See docs/fmus.md.

* :mod:`robopid.fmus.runtime`: what ships inside an FMU (the slaves, their variable tables).
* :mod:`robopid.fmus.build`: what builds one (the builder, ``python build_fmus.py``; the status
  shim's C source; ``fmu-env``); never inside an FMU.

Importing this package imports nothing heavy; the slaves import numpy/numba only after their
requirement check.
"""
