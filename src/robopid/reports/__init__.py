"""Reports of a run: the summary (summary.md); figures are in robopid.plots."""
