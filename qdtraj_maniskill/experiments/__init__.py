"""Experiments built on the QD core: ``qdtraj run`` (one run folder), batches of runs, the study
(Table I), the PartNet suite, plots and benchmarks. Depends on :mod:`qdtraj_maniskill.qd`, never
the other way round."""
