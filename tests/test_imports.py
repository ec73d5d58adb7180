"""The import policy: the package and its QD core load without ManiSkill/SAPIEN, the env registers
lazily, and a source checkout that is not installed imports too."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym

from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.registration import ENV_ID, MAX_EPISODE_STEPS
from support.paths import REPO


def run_python(code: str, cwd: Path = REPO) -> str:
    completed = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=600)
    assert completed.returncode == 0, completed.stderr[-3000:]
    return completed.stdout


def test_the_package_and_the_qd_core_import_without_the_simulator():
    out = run_python(
        "import sys, qdtraj_maniskill, qdtraj_maniskill.cli, qdtraj_maniskill.tasks, qdtraj_maniskill.partnet\n"
        "from qdtraj_maniskill.qd import archive, map_elites, selection, mutation, metrics, checkpoint\n"
        "from qdtraj_maniskill.experiments import run, batch, study, suite\n"
        "import gymnasium as gym\n"
        "print(sorted(m for m in ('mani_skill', 'sapien') if m in sys.modules), "
        "gym.spec('ArticulationActivation-v0').id)\n"
    )
    assert out.split() == ["[]", ENV_ID]


def test_building_the_cli_parser_and_every_help_loads_neither_torch_nor_the_simulator():
    out = run_python(
        "import sys\n"
        "from qdtraj_maniskill.cli import commands as cli\n"
        "parser = cli.build_parser()\n"
        "commands = parser._subparsers._group_actions[0].choices\n"
        "helps = {name: ' '.join(command.format_help().split()) for name, command in commands.items()}\n"
        "print(sorted(m for m in ('torch', 'mani_skill', 'sapien') if m in sys.modules))\n"
        "print(sorted(commands))\n"
        "print('feasible' in helps['deploy'], 'Table I' in helps['study'], helps['export'].split('fitness >= "
        "')[1].split()[0])\n"
    )
    loaded, commands, texts = out.splitlines()
    assert loaded == "[]"
    assert commands == str(
        sorted(["run", "bench", "study", "suite", "replay", "export", "dataset", "inspect", "deploy", "view"])
    )
    # The export help reads the success threshold from the module's source: the same value.
    assert texts.split() == ["True", "True", str(SUCCESS_THRESHOLD)]


def test_gym_make_after_import_builds_the_env_through_maniskill():
    out = run_python(
        "import warnings, gymnasium as gym, qdtraj_maniskill\n"
        "with warnings.catch_warnings(record=True) as caught:\n"
        "    warnings.simplefilter('always')\n"
        "    env = gym.make('ArticulationActivation-v0')\n"
        "from qdtraj_maniskill.envs import ArticulationActivationEnv, DEFAULT_SCHEDULE\n"
        "print(type(env.unwrapped).__name__, type(env).__name__, DEFAULT_SCHEDULE.total_steps,\n"
        "      sum('Overriding' in str(w.message) for w in caught))\n"
        "env.close()\n"
    )
    assert out.split() == ["ArticulationActivationEnv", "TimeLimitWrapper", str(MAX_EPISODE_STEPS), "0"]


def test_importing_the_env_package_replaces_the_lazy_entry_without_a_warning():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        import qdtraj_maniskill.envs  # noqa: F401
    assert not [w for w in caught if "Overriding" in str(w.message)]
    assert gym.spec(ENV_ID).max_episode_steps == MAX_EPISODE_STEPS


def test_a_source_checkout_that_is_not_installed_imports():
    # Drop the editable install's finder: the package is then the folder in the working directory.
    out = run_python(
        "import sys\n"
        "sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in type(f).__module__.lower()]\n"
        "import qdtraj_maniskill, qdtraj_maniskill.tasks as tasks\n"
        "from importlib.util import find_spec\n"
        "print(qdtraj_maniskill.__file__, find_spec('qdtraj_maniskill.envs').origin, tasks.available_suites())\n"
    )
    package, envs, suites = out.split(" ", 2)
    assert Path(package) == REPO / "qdtraj_maniskill" / "__init__.py"
    assert Path(envs) == REPO / "envs" / "__init__.py"
    assert "experimental_box" in suites
