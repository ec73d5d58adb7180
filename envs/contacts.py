"""Batched pairwise contact forces between groups of links, one query per simulation step.

ManiSkill's ``scene.get_pairwise_contact_forces`` fetches every contact of the scene once per
pair on the CPU backend; the evaluation asks for several pairs every control step, so this
module gathers all pairs of interest in one pass (CPU) or one PhysX GPU pair query (GPU).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import sapien.physx as physx
import torch
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.utils.structs import Link


class PairwiseContactQuery:
    """Net contact force magnitude between pairs of link groups, per sub-scene.

    A *group* is a list of ManiSkill links (each spans every sub-scene). ``forces()`` returns a
    ``[num_envs, num_pairs]`` tensor: for every pair ``(group_a, group_b)`` the largest, over the
    link pairs of the two groups, of the norm of the summed contact impulse divided by the time
    step (Newtons), from the last simulation step.

    Args:
        scene: the ManiSkill scene.
        pairs: list of ``(group_a, group_b)``; each group a sequence of links.
    """

    def __init__(self, scene: ManiSkillScene, pairs: Sequence[tuple[Sequence[Link], Sequence[Link]]]):
        self.scene = scene
        self.num_pairs = len(pairs)
        self.num_envs = scene.num_envs
        # One entry per (pair, link_a, link_b): the bodies of every sub-scene for that link pair.
        body_pairs: list[tuple[physx.PhysxRigidBaseComponent, physx.PhysxRigidBaseComponent]] = []
        pair_of_entry: list[int] = []
        for pair_index, (group_a, group_b) in enumerate(pairs):
            for link_a in group_a:
                for link_b in group_b:
                    for body_a, body_b in zip(link_a._bodies, link_b._bodies):
                        body_pairs.append((body_a, body_b))
                        pair_of_entry.append(pair_index)
        self._pair_of_entry = torch.tensor(pair_of_entry, dtype=torch.long, device=scene.device)
        if scene.gpu_sim_enabled:
            self._gpu_query = scene.px.gpu_create_contact_pair_impulse_query(body_pairs)
        else:
            self._gpu_query = None
            # CPU: one sub-scene; map both orderings of a body pair to its entries (a body pair
            # may belong to several groups) with the sign of the impulse for that ordering.
            self._entry_of: dict = {}
            for entry, (body_a, body_b) in enumerate(body_pairs):
                self._entry_of.setdefault((body_a, body_b), []).append((entry, 1.0))
                self._entry_of.setdefault((body_b, body_a), []).append((entry, -1.0))
            self._num_entries = len(body_pairs)
            self._pair_of_entry_np = np.asarray(pair_of_entry, dtype=np.int64)

    def forces(self) -> torch.Tensor:
        """``[num_envs, num_pairs]`` contact force magnitudes (N) of the last simulation step."""
        dt = self.scene.px.timestep
        if self._gpu_query is not None:
            self.scene.px.gpu_query_contact_pair_impulses(self._gpu_query)
            # The query returns one impulse per body pair, ordered as built: link pair major,
            # sub-scene minor (zip over the per-scene bodies above).
            impulses = self._gpu_query.cuda_impulses.torch().clone().reshape(-1, self.num_envs, 3)
            magnitudes = impulses.norm(dim=-1).T / dt  # [num_envs, num_link_pairs]
            pair_of_link_pair = self._pair_of_entry.reshape(-1, self.num_envs)[:, 0]
            out = torch.zeros(self.num_envs, self.num_pairs, device=self.scene.device)
            return out.scatter_reduce(1, pair_of_link_pair.expand(self.num_envs, -1), magnitudes, reduce="amax")
        impulses = np.zeros((self._num_entries, 3))
        entry_of = self._entry_of
        for contact in self.scene.px.get_contacts():
            body_a, body_b = contact.bodies  # each .bodies access builds new wrappers
            hits = entry_of.get((body_a, body_b))
            if hits is None:
                continue
            impulse = sum(point.impulse for point in contact.points)
            for entry, sign in hits:
                impulses[entry] += sign * impulse
        # numpy throughout: on a few rows, torch's and numpy's norm and scatter cost ~50 us a call.
        magnitudes = np.sqrt(np.einsum("ij,ij->i", impulses, impulses)) / dt
        out = np.zeros(self.num_pairs)
        np.maximum.at(out, self._pair_of_entry_np, magnitudes)
        return torch.from_numpy(out).float()[None].to(self.scene.device)
