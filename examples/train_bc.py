"""Behaviour cloning on a QDTraj archive: does a policy learn from the data, and does diversity help?

    python examples/train_bc.py RUN_DIR [--out DIR] [--steps 4000] [--held-out 0.25] [--seed 0]

1. Exports the run's successful elites whose robot-driven replay succeeds (`qdtraj export
   --obs-mode state --only-replay-successes`: flat state observations, `pd_joint_pos` actions)
   into OUT/dataset, unless it is there already.
2. Holds out a random share of the episodes; their start states (genotype and first robot
   configuration) are the test set.
3. Trains the same small MLP (torch only) twice on equally many episodes: a *diverse* set drawn
   at random from the rest, and a *narrow* set, the episodes whose start positions are nearest
   to one start cell (the best remaining elite's).
4. Rolls each policy out in the replay env (`interaction="replay"`, the object passive) from
   every held-out start state and reports the success rate (the env's `success`: the joint
   travelled >= 65 % of the task's range) and the QDTraj fitness rate (>= 0.65 with finger
   contact), into OUT/bc_results.json.

The policy maps a state observation (robot qpos and qvel, TCP pose in the object frame, the
task joint's position and target) and the episode's phase t / T to the next joint-position
targets, predicted as an offset from the current arm joints (the gripper target absolute). The
phase is there because every episode follows the same fixed-length schedule and the state alone
does not say how far along it the push is (docs/results/design_measurements.md has the held-out
success with and without it).
"""

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import torch
from torch import nn

from qdtraj_maniskill.uses.export import export_run

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("run_dir")
parser.add_argument("--out", default=None, help="output folder (default: RUN_DIR/bc)")
parser.add_argument("--steps", type=int, default=4000, help="gradient steps per policy")
parser.add_argument("--held-out", type=float, default=0.25, help="share of the episodes held out for testing")
parser.add_argument("--max-test", type=int, default=None, help="test on at most this many held-out start states")
parser.add_argument(
    "--limit", type=int, default=None, help="export only the K best successful elites (a quicker, smaller dataset)"
)
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()
out = Path(args.out or Path(args.run_dir) / "bc")
dataset = out / "dataset"
if not (dataset / "trajectory.h5").is_file():
    report = export_run(
        args.run_dir,
        dataset,
        control_mode="pd_joint_pos",
        obs_mode="state",
        only_replay_successes=True,
        limit=args.limit,
    )
    print(
        f"exported {report.exported} episodes ({report.replay_successes}/{report.replayed} replays succeed) -> "
        f"{dataset}"
    )

# ---------------------------------------------------------------- the dataset
meta = json.loads((dataset / "trajectory.json").read_text())
episodes = meta["episodes"]
with h5py.File(dataset / "trajectory.h5", "r") as h5:
    observations = [h5[f"traj_{e['episode_id']}"]["obs"][:] for e in episodes]  # [T + 1, D] each
    actions = [h5[f"traj_{e['episode_id']}"]["actions"][:] for e in episodes]  # [T, A] each
starts = np.array([e["qdtraj"]["genotype"][:3] for e in episodes])  # start positions, object frame
fitness = np.array([e["qdtraj"]["archive_fitness"] for e in episodes])
arm = actions[0].shape[1] - 1  # pd_joint_pos: arm (or floating root) targets, then the gripper
start_qpos = np.array(episodes[0]["reset_kwargs"]["options"]["start_qpos"][0])
assert np.allclose(observations[0][0, : len(start_qpos)], start_qpos, atol=1e-4), (
    "state observations start with the robot qpos"
)

rng = np.random.default_rng(args.seed)
order = rng.permutation(len(episodes))
num_test = max(1, int(round(args.held_out * len(episodes))))
test, pool = order[:num_test], order[num_test:]
if args.max_test is not None:
    test = test[: args.max_test]
size = max(1, len(pool) // 2)  # both training sets have this many episodes
diverse = rng.choice(pool, size=size, replace=False)
centre = starts[pool[np.argmax(fitness[pool])]]
narrow = pool[np.argsort(np.linalg.norm(starts[pool] - centre, axis=1), kind="stable")[:size]]


def spread(rows):
    """Mean distance of the rows' start positions to their centroid (metres)."""
    return float(np.linalg.norm(starts[rows] - starts[rows].mean(axis=0), axis=1).mean())


# ---------------------------------------------------------------- the policy
class Policy(nn.Module):
    def __init__(self, obs_mean, obs_std, target_mean, target_std):
        super().__init__()
        self.register_buffer("obs_mean", obs_mean)
        self.register_buffer("obs_std", obs_std)
        self.register_buffer("target_mean", target_mean)
        self.register_buffer("target_std", target_std)
        width = obs_mean.shape[0] + 1  # the observation and the phase
        self.net = nn.Sequential(
            nn.Linear(width, 256), nn.SiLU(), nn.Linear(256, 256), nn.SiLU(), nn.Linear(256, target_mean.shape[0])
        )

    def forward(self, obs, phase):
        """``obs [B, D]`` state observations, ``phase [B]`` control step / T -> ``[B, A]`` actions."""
        features = torch.cat([(obs - self.obs_mean) / self.obs_std, phase[:, None]], dim=1)
        target = self.net(features) * self.target_std + self.target_mean
        return torch.cat([obs[:, :arm] + target[:, :arm], target[:, arm:]], dim=1)  # arm: offset; gripper: absolute


def train(rows) -> tuple[Policy, float]:
    obs = torch.from_numpy(np.concatenate([observations[i][:-1] for i in rows])).float()
    act = torch.from_numpy(np.concatenate([actions[i] for i in rows])).float()
    phase = torch.from_numpy(np.concatenate([np.arange(len(actions[i])) / len(actions[i]) for i in rows])).float()
    target = torch.cat([act[:, :arm] - obs[:, :arm], act[:, arm:]], dim=1)
    torch.manual_seed(args.seed)  # the same initial weights for both datasets
    policy = Policy(obs.mean(0), obs.std(0).clamp(min=1e-3), target.mean(0), target.std(0).clamp(min=1e-3))
    optimiser = torch.optim.AdamW(policy.net.parameters(), lr=1e-3, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, args.steps)
    generator = torch.Generator().manual_seed(args.seed)
    started = time.perf_counter()
    for _ in range(args.steps):
        batch = torch.randint(len(obs), (min(256, len(obs)),), generator=generator)
        loss = nn.functional.mse_loss(policy(obs[batch], phase[batch]), act[batch])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
    return policy.eval(), time.perf_counter() - started


def evaluate(policy: Policy) -> dict:
    """Rolls ``policy`` out from every held-out episode's start state."""
    env = gym.make(meta["env_info"]["env_id"], **meta["env_info"]["env_kwargs"])
    steps = env.unwrapped.schedule.total_steps
    success = qdtraj_success = 0
    try:
        for i in test:
            obs, _ = env.reset(**episodes[i]["reset_kwargs"])
            for t in range(steps):
                with torch.no_grad():
                    action = policy(torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1), torch.tensor([t / steps]))
                obs, _, _, _, info = env.step(action)
            success += bool(info["success"][0])
            qdtraj_success += float(env.unwrapped.result().fitness[0]) >= 0.65
    finally:
        env.close()
    return dict(success_rate=success / len(test), qdtraj_fitness_rate=qdtraj_success / len(test))


results = dict(
    run_dir=str(Path(args.run_dir).resolve()),
    task=meta["qdtraj"]["task"]["name"],
    episodes=len(episodes),
    transitions=int(sum(len(a) for a in actions)),
    held_out=len(test),
    train_episodes=size,
    train_transitions=int(sum(len(actions[i]) for i in diverse)),
    steps=args.steps,
)
for name, rows in (("diverse", diverse), ("narrow", narrow)):
    policy, seconds = train(rows)
    results[name] = dict(start_spread_m=spread(rows), train_seconds=seconds, **evaluate(policy))
    print(
        f"{name}: {size} episodes (start spread {100 * spread(rows):.1f} cm), trained in {seconds:.1f} s; "
        f"held-out success {100 * results[name]['success_rate']:.0f}% "
        f"(QDTraj fitness >= 0.65: {100 * results[name]['qdtraj_fitness_rate']:.0f}%) over {len(test)} start states"
    )
out.mkdir(parents=True, exist_ok=True)
(out / "bc_results.json").write_text(json.dumps(results, indent=2) + "\n")
print(f"-> {out / 'bc_results.json'}")
