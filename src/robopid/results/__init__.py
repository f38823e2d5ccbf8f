"""Results of runs: the :class:`~robopid.cosim.recorders.Results` table (the master's) and the
results CSV file, one writer and one reader (:mod:`robopid.results.files`)."""

from .files import (
    Results,
    columns_of,
    format_block,
    read_results_csv,
    write_results_csv,
)

__all__ = ["Results", "columns_of", "format_block", "read_results_csv", "write_results_csv"]
