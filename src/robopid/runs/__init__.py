"""Running scenarios: jobs (a variant as plain data), executors (in this process, isolated in a
child process, on a pool of processes), the store (the output folder of a scenario file or an SSP archive:
results files, the manifest) and the runner (:func:`run_scenario`). See docs/architecture.md."""

from .executors import VariantFailed, default_workers, run_variants
from .jobs import build_system, job_from_system, system_from_job, variant_job
from .runner import (
           EXIT_INTERRUPTED,
           EXIT_TERMINATED,
           EXIT_UNSTABLE,
           RunReport,
           run_scenario,
)

__all__ = ["run_scenario", "RunReport", "EXIT_INTERRUPTED", "EXIT_TERMINATED", "EXIT_UNSTABLE", "VariantFailed", "build_system", "default_workers", "run_variants",
           "variant_job", "job_from_system", "system_from_job"]
