"""Evaluate a few gripper start poses (genotypes) on the box door with gym.make.

A genotype is a TCP pose (x, y, z, qw, qx, qy, qz) in the object's frame. One call runs the whole
QDTraj evaluation: place the robot, close the gripper, let the door guide the compliant arm.

    python examples/evaluate_genotypes.py
"""

import gymnasium as gym
import torch

import qdtraj_maniskill  # noqa: F401  (registers ArticulationActivation-v0)
from qdtraj_maniskill.assets.box_handles import handle_genotype

env = gym.make(
    "ArticulationActivation-v0", task="experimental_box:hinge_close", robot_uids="panda", render_backend="none"
)
base = env.unwrapped

# The door handle's own grasp pose, a copy 2 cm lower, and two random poses in the search region.
low, high = base.search_region()
generator = torch.Generator().manual_seed(0)
random_positions = low + torch.rand(2, 3, generator=generator) * (high - low)
random_quaternions = torch.nn.functional.normalize(torch.randn(2, 4, generator=generator), dim=1)
genotypes = torch.cat(
    [
        handle_genotype("hinge_close"),
        handle_genotype("hinge_close"),
        torch.cat([random_positions, random_quaternions], dim=1),
    ]
)
genotypes[1, 2] -= 0.02

# The env has one sub-scene on the CPU: evaluate the rows one at a time.
for genotype in genotypes:
    result = base.evaluate_genotypes(genotype[None])
    print(
        f"genotype {[round(v, 3) for v in genotype.tolist()]}: reached {bool(result.ik_success[0])}, "
        f"start collision {bool(result.start_collision[0])}, grasp {bool(result.grasp_success[0])}, "
        f"fitness {float(result.fitness[0]):.2f}, success {bool(result.success[0])}, "
        f"trajectory {tuple(result.trajectory.shape[1:])}"  # [T + 1, 7] TCP poses, object frame
    )
env.close()
