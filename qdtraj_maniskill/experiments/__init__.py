"""The jobs of the ``qdtraj`` command that run searches: one run folder (``qdtraj run``), batches
of runs, the study (Table I), the PartNet suite, their plots, and ``qdtraj bench``."""
