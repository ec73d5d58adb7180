"""One behaviour-cloning policy over many tasks, against one policy per task at equal data.

    python examples/train_multitask_bc.py DATASET [--out DIR] [--steps 4000] [--held-out 0.25] [--tasks T ...]

DATASET is a `qdtraj dataset` folder with ManiSkill files per task (the default layout) and
`pd_joint_pos` actions (the default), e.g. `qdtraj dataset runs/dev_suite --out runs/dev_dataset
--per-task 32`.

1. Reads every task's episodes from DATASET/maniskill/TASK.h5 (state observations flattened in the
   env's order: robot qpos and qvel, TCP pose in the object frame, the task joint's position and
   target) and holds out a random share of each task's episodes; their start states (genotype
   and first robot configuration) are that task's test set.
2. Trains one *multi-task* policy on the training episodes of every task, conditioned on the
   task: a one-hot task index, beside the state that holds the joint's target.
3. Trains one *single-task* policy per task on that task's training episodes alone: each sees
   exactly the episodes of its task the multi-task policy saw, for as many gradient steps.
4. Rolls each policy out in its task's replay env (`interaction="replay"`, the object passive)
   from every held-out start state of every task and reports the success rates (the env's
   `success`: the joint travelled >= 65 % of the way) per task and their mean, into
   OUT/multitask_bc_results.json.

The policy is examples/train_bc.py's: a small MLP (torch only) from the normalised state, the
task code and the phase t / T to the next joint-position targets, an offset from the current
arm joints (the gripper target absolute).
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

parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
parser.add_argument("dataset")
parser.add_argument("--out", default=None, help="output folder (default: DATASET/multitask_bc)")
parser.add_argument("--steps", type=int, default=4000, help="gradient steps per policy")
parser.add_argument("--held-out", type=float, default=0.25, help="share of each task's episodes held out for testing")
parser.add_argument("--max-test", type=int, default=None, help="test on at most this many start states per task")
parser.add_argument("--tasks", nargs="+", default=None, metavar="TASK", help="only these tasks (default: every one)")
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()
# One thread: this small MLP gains little from more, and on a loaded machine torch's spinning threads lose a lot.
torch.set_num_threads(1)
dataset = Path(args.dataset)
out = Path(args.out or dataset / "multitask_bc")


def flatten(node) -> np.ndarray:
    """An h5 observation (group or array) as ``[T + 1, D]`` float32, in the group's order (the env's)."""
    if isinstance(node, h5py.Dataset):
        array = node[()].astype(np.float32)
        return array.reshape(len(array), -1)
    return np.concatenate([flatten(node[key]) for key in node], axis=1)


# ---------------------------------------------------------------- the dataset
tasks = []
for json_path in sorted((dataset / "maniskill").glob("*.json")):
    if args.tasks is not None and json_path.stem not in args.tasks:
        continue
    meta = json.loads(json_path.read_text())
    if meta["episodes"][0]["control_mode"] != "pd_joint_pos":
        raise SystemExit(
            f"{json_path}: actions in {meta['episodes'][0]['control_mode']}; this example needs pd_joint_pos"
        )
    with h5py.File(json_path.with_suffix(".h5"), "r") as h5:
        observations = [flatten(h5[f"traj_{e['episode_id']}"]["obs"]) for e in meta["episodes"]]
        actions = [h5[f"traj_{e['episode_id']}"]["actions"][()].astype(np.float32) for e in meta["episodes"]]
    tasks.append(dict(name=json_path.stem, meta=meta, observations=observations, actions=actions))
missing = sorted(set(args.tasks or ()) - {t["name"] for t in tasks})
if missing:
    raise SystemExit(f"{dataset}: no task file for {', '.join(missing)} in maniskill/")
if len(tasks) < 2:
    raise SystemExit(f"{dataset}: {len(tasks)} task file(s) in maniskill/: a multi-task policy needs two or more")
arm = tasks[0]["actions"][0].shape[1] - 1  # pd_joint_pos: arm (or floating root) targets, then the gripper
num_tasks = len(tasks)

rng = np.random.default_rng(args.seed)
for task in tasks:
    order = rng.permutation(len(task["actions"]))
    num_test = max(1, int(round(args.held_out * len(order))))
    if num_test >= len(order):
        raise SystemExit(f"{task['name']}: {len(order)} episode(s): nothing left to train on after holding out one")
    task["test"], task["train"] = order[:num_test][: args.max_test], order[num_test:]


# ---------------------------------------------------------------- the policy
class Policy(nn.Module):
    def __init__(self, obs_mean, obs_std, target_mean, target_std, task_width):
        super().__init__()
        self.register_buffer("obs_mean", obs_mean)
        self.register_buffer("obs_std", obs_std)
        self.register_buffer("target_mean", target_mean)
        self.register_buffer("target_std", target_std)
        width = obs_mean.shape[0] + task_width + 1  # the state, the task code, the phase
        self.net = nn.Sequential(
            nn.Linear(width, 256), nn.SiLU(), nn.Linear(256, 256), nn.SiLU(), nn.Linear(256, target_mean.shape[0])
        )

    def forward(self, obs, code, phase):
        """``obs [B, D]`` states, ``code [B, K]`` task codes, ``phase [B]`` step / T -> ``[B, A]`` actions."""
        features = torch.cat([(obs - self.obs_mean) / self.obs_std, code, phase[:, None]], dim=1)
        target = self.net(features) * self.target_std + self.target_mean
        return torch.cat([obs[:, :arm] + target[:, :arm], target[:, arm:]], dim=1)


def task_code(k: int, conditioned: bool) -> np.ndarray:
    return np.eye(num_tasks, dtype=np.float32)[k] if conditioned else np.zeros(0, dtype=np.float32)


def train(rows: list[tuple[int, int]], conditioned: bool) -> tuple[Policy, float]:
    """A policy trained on ``rows`` = (task, episode) pairs; ``conditioned``: it takes the task code."""
    obs = np.concatenate([tasks[k]["observations"][e][:-1] for k, e in rows])
    act = np.concatenate([tasks[k]["actions"][e] for k, e in rows])
    code = np.concatenate([np.repeat(task_code(k, conditioned)[None], len(tasks[k]["actions"][e]), 0) for k, e in rows])
    phase = np.concatenate([np.arange(len(tasks[k]["actions"][e])) / len(tasks[k]["actions"][e]) for k, e in rows])
    obs, act, code, phase = (torch.from_numpy(np.asarray(a, dtype=np.float32)) for a in (obs, act, code, phase))
    target = torch.cat([act[:, :arm] - obs[:, :arm], act[:, arm:]], dim=1)
    torch.manual_seed(args.seed)
    policy = Policy(obs.mean(0), obs.std(0).clamp(min=1e-3), target.mean(0), target.std(0).clamp(min=1e-3),
                    code.shape[1])  # fmt: skip
    optimiser = torch.optim.AdamW(policy.net.parameters(), lr=1e-3, weight_decay=1e-4)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, args.steps)
    generator = torch.Generator().manual_seed(args.seed)
    started = time.perf_counter()
    for _ in range(args.steps):
        batch = torch.randint(len(obs), (min(256, len(obs)),), generator=generator)
        loss = nn.functional.mse_loss(policy(obs[batch], code[batch], phase[batch]), act[batch])
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
    return policy.eval(), time.perf_counter() - started


def evaluate(policies: dict[str, tuple[Policy, bool]], k: int) -> dict[str, float]:
    """Success rate of each ``name -> (policy, conditioned)`` from every held-out start state of task ``k``
    (one env for them all: building a PartNet object's env is the slow part)."""
    info = tasks[k]["meta"]["env_info"]
    env = gym.make(info["env_id"], **{**info["env_kwargs"], "obs_mode": "state"})
    steps = env.unwrapped.schedule.total_steps
    rates = {}
    try:
        for name, (policy, conditioned) in policies.items():
            code = torch.from_numpy(task_code(k, conditioned))[None]
            successes = 0
            for e in tasks[k]["test"]:
                obs, _ = env.reset(**tasks[k]["meta"]["episodes"][e]["reset_kwargs"])
                for t in range(steps):
                    with torch.no_grad():
                        state = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1)
                        action = policy(state, code, torch.tensor([t / steps]))
                    obs, _, _, _, step_info = env.step(action)
                successes += bool(step_info["success"][0])
            rates[name] = successes / len(tasks[k]["test"])
    finally:
        env.close()
    return rates


every_row = [(k, int(e)) for k in range(num_tasks) for e in tasks[k]["train"]]
multi, multi_seconds = train(every_row, conditioned=True)
results = dict(
    dataset=str(dataset.resolve()),
    steps=args.steps,
    tasks={},
    multi_task=dict(train_episodes=len(every_row), train_seconds=multi_seconds),
    single_task=dict(train_seconds=0.0),
)
for k, task in enumerate(tasks):
    single, seconds = train([(k, int(e)) for e in task["train"]], conditioned=False)
    results["single_task"]["train_seconds"] += seconds
    rates = evaluate({"multi_task": (multi, True), "single_task": (single, False)}, k)
    entry = dict(
        text=task["meta"]["episodes"][0]["qdtraj"]["task_text"],
        object_id=task["meta"]["episodes"][0]["qdtraj"]["object_id"],
        episodes=len(task["actions"]),
        train_episodes=len(task["train"]),
        held_out=len(task["test"]),
        multi_task_success=rates["multi_task"],
        single_task_success=rates["single_task"],
    )
    results["tasks"][task["name"]] = entry
    print(
        f"{task['name']}: {entry['train_episodes']} training episodes, {entry['held_out']} held out; success "
        f"multi-task {100 * entry['multi_task_success']:.0f}%, single-task {100 * entry['single_task_success']:.0f}%"
    )
for name in ("multi_task", "single_task"):
    results[name]["mean_success"] = float(np.mean([t[f"{name}_success"] for t in results["tasks"].values()]))
objects = {t["object_id"] for t in results["tasks"].values()}
print(
    f"{num_tasks} tasks of {len(objects)} objects: mean held-out success multi-task "
    f"{100 * results['multi_task']['mean_success']:.0f}% (one policy), single-task "
    f"{100 * results['single_task']['mean_success']:.0f}% ({num_tasks} policies, the same episodes)"
)
out.mkdir(parents=True, exist_ok=True)
(out / "multitask_bc_results.json").write_text(json.dumps(results, indent=2) + "\n")
print(f"-> {out / 'multitask_bc_results.json'}")
