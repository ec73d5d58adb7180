"""The package's structure: the import-linter contracts in pyproject.toml hold, no module import
circle exists, and the developer tools stay out of the installed package."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import tomllib

from support.paths import REPO

PACKAGE = "qdtraj_maniskill"

# The package as an install lays it out: envs/ and partnet_tasks/ sit at the repository root and
# are mapped into it, which import-linter (it walks folders) does not see through an editable install.
ASSEMBLE = f"""
import os, sys
from pathlib import Path
repo, out = Path(sys.argv[1]), Path(sys.argv[2])
package = out / "{PACKAGE}"
package.mkdir(parents=True)
for entry in (repo / "{PACKAGE}").iterdir():
    (package / entry.name).symlink_to(entry)
(package / "envs").symlink_to(repo / "envs")
(package / "partnet_tasks").symlink_to(repo / "partnet_tasks")
"""

# Run where only the assembled package is importable (the editable finder dropped).
ISOLATED = """
import sys
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in type(f).__module__.lower()]
sys.path.insert(0, sys.argv.pop(1))
"""


def assembled_package(tmp_path: Path) -> Path:
    subprocess.run([sys.executable, "-c", ASSEMBLE, str(REPO), str(tmp_path)], check=True)
    return tmp_path


def run_isolated(code: str, root: Path, *args: str) -> subprocess.CompletedProcess:
    # cwd=root: import-linter puts the working directory first on sys.path.
    return subprocess.run(
        [sys.executable, "-c", ISOLATED + code, str(root), *args], cwd=root, capture_output=True, text=True, timeout=300
    )


def test_the_import_linter_contracts_hold(tmp_path):
    root = assembled_package(tmp_path)
    code = (
        "from importlinter.cli import lint_imports_command\n"
        "sys.argv = ['lint-imports', '--config', sys.argv[1]]\n"
        "lint_imports_command()\n"
    )
    completed = run_isolated(code, root, str(REPO / "pyproject.toml"))
    assert completed.returncode == 0, completed.stdout[-4000:] + completed.stderr[-2000:]
    assert "0 broken" in completed.stdout


def test_the_contracts_cover_every_subpackage():
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    layers = config["tool"]["importlinter"]["contracts"][0]["layers"]
    named = {name.strip() for layer in layers for name in layer.split("|")}
    subpackages = {f"{PACKAGE}.{p.name}" for p in (REPO / PACKAGE).iterdir() if (p / "__init__.py").is_file()}
    subpackages.add(f"{PACKAGE}.envs")
    assert subpackages - {f"{PACKAGE}.partnet_tasks"} == named


def test_no_module_import_circle(tmp_path):
    root = assembled_package(tmp_path)
    code = f"""
import grimp
graph = grimp.build_graph("{PACKAGE}", cache_dir=None)
modules = sorted(graph.modules)
edges = {{m: sorted(graph.find_modules_directly_imported_by(m)) for m in modules}}
index, low, stack, on_stack, circles, counter = {{}}, {{}}, [], set(), [], [0]
def visit(m):
    index[m] = low[m] = counter[0]; counter[0] += 1; stack.append(m); on_stack.add(m)
    for n in edges[m]:
        if n not in index:
            visit(n); low[m] = min(low[m], low[n])
        elif n in on_stack:
            low[m] = min(low[m], index[n])
    if low[m] == index[m]:
        component = []
        while True:
            n = stack.pop(); on_stack.discard(n); component.append(n)
            if n == m:
                break
        if len(component) > 1:
            circles.append(sorted(component))
sys.setrecursionlimit(10000)
for m in modules:
    if m not in index:
        visit(m)
print(len(modules), circles)
"""
    completed = run_isolated(code, root)
    assert completed.returncode == 0, completed.stderr[-3000:]
    count, circles = completed.stdout.split(" ", 1)
    assert int(count) > 90
    assert circles.strip() == "[]"


def test_the_developer_tools_are_not_installed():
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    packages = config["tool"]["setuptools"]["packages"]
    assert all(p == PACKAGE or p.startswith(f"{PACKAGE}.") for p in packages)
    assert not (REPO / PACKAGE / "experiments" / "identity_check.py").exists()
    assert (REPO / "benchmarks" / "identity_check.py").is_file()


def test_every_package_folder_is_installed():
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    listed = set(config["tool"]["setuptools"]["packages"])
    folders = {".".join(init.parent.relative_to(REPO).parts) for init in (REPO / PACKAGE).rglob("__init__.py")}
    folders |= {f"{PACKAGE}.envs", f"{PACKAGE}.partnet_tasks"}
    assert folders == listed
