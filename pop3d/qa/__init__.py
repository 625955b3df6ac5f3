"""Quality assurance: GESD outlier flags, detector-free flags, gaps and gap filling,
pose variation and accuracy metrics (see docs/qa.md).

Modules are imported on use; the most used entry points::

    from pop3d.qa.gesd import gesd
    from pop3d.qa.predictions import load_predictions
    from pop3d.qa.report import run_qa
    from pop3d.qa.step import step_qa      # the one QA step: run_qa + write_qa_outputs
"""

from .gesd import GesdResult, gesd

__all__ = ["gesd", "GesdResult"]
