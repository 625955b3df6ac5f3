"""Batch processing of a whole dataset root on Dask distributed (``pop3d batch``).

- :mod:`.plan`: the tasks (sequence x step, x camera for the video steps) and their dependencies;
- :mod:`.tasks`: what a worker runs for one task (never raises; returns a status record);
- :mod:`.records`: resumption records (inputs' fingerprints, parameters, pop3d version, outputs);
- :mod:`.cluster`: a private LocalCluster or an existing scheduler, and the pre-flight check;
- :mod:`.runner`: submit, follow with a progress bar, exit code.

``dask.distributed`` is imported only when a batch starts (it costs about 0.8 s).
"""

from .plan import STEPS, parse_steps, plan_tasks

__all__ = ["STEPS", "parse_steps", "plan_tasks"]
