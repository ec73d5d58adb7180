"""Choosing a render backend that works on this machine."""

from __future__ import annotations

import functools
import logging

import sapien

logger = logging.getLogger("qdtraj_maniskill")


@functools.cache
def available_render_backend() -> str:
    """The first ManiSkill render backend that can create a SAPIEN render system here.

    Tries ``"gpu"`` (a CUDA device) then ``"cpu"`` (a Vulkan CPU device such as a recent
    lavapipe) and returns ``"none"`` when neither works: SAPIEN raises at render-system creation
    on machines without a usable Vulkan driver (Debian 12's lavapipe lacks an extension SAPIEN
    needs), which would otherwise fail inside ``gym.make``. The probe runs once per process.
    """
    for backend, device_name in (("gpu", "cuda"), ("cpu", "cpu")):
        try:
            device = sapien.Device(device_name)
            if not device.can_render():
                continue
            sapien.render.RenderSystem(device)
        except RuntimeError:
            continue
        return backend
    return "none"


def resolve_render_backend(requested: str | None) -> str:
    """``requested`` if given, else the available backend, logging once when falling back to ``"none"``."""
    if requested is not None:
        return requested
    backend = available_render_backend()
    if backend == "none":
        logger.warning(
            "qdtraj_maniskill: no render device found (no usable Vulkan driver), using render_backend='none' (physics "
            "only)"
        )
    return backend
