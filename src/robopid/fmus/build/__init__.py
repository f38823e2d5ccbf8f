"""Building robopid FMUs (never shipped inside one): the builder, the modelDescription rewrite,
the status shim's build side and C source, the Python record and ``robopid fmu-env``.
"""
