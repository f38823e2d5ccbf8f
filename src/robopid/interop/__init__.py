"""Other tools' formats: SSP 1.0 archives (:mod:`robopid.interop.ssp`)."""
