"""One training set over many runs and suites (``qdtraj dataset``): :func:`build_dataset`.

* :mod:`.sources`: run and suite folders -> the runs, the task's text;
* :mod:`.selection`: which elites, in which order (spread over the start poses under a cap);
* :mod:`.episodes`: robot-driven replays into episode parts, in worker processes, resumable;
* :mod:`.writers`: ManiSkill h5 + json and LeRobot v3.0 files from the parts;
* :mod:`.card`: the dataset card;
* :mod:`.build`: the whole build.
"""

from qdtraj_maniskill.uses.dataset.build import FORMATS, MANISKILL_LAYOUTS, DatasetReport, build_dataset
from qdtraj_maniskill.uses.dataset.sources import DatasetInputError, task_text

__all__ = ["FORMATS", "MANISKILL_LAYOUTS", "DatasetInputError", "DatasetReport", "build_dataset", "task_text"]
