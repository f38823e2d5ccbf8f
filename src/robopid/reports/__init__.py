"""Reports of a run: the summary (summary.md) and the figures (plots)."""
