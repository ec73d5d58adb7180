"""Silences SAPIEN's import-time "Failed to find system libvulkan" warning.

SAPIEN warns at import, in every process that imports it (each evaluation worker: three lines
for the default ``qdtraj run``), that it falls back to its builtin libvulkan, although searches
never render. Imported first by the package, before anything imports SAPIEN. Where rendering is
actually asked for and no device works, :func:`qdtraj_maniskill.envs.rendering.resolve_render_backend`
says so in one line of its own.
"""

import warnings

warnings.filterwarnings("ignore", message="Failed to find system libvulkan", category=UserWarning)
