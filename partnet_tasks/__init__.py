"""Packaged activation task suites: one YAML file per suite (see ``qdtraj_maniskill.tasks``)."""
