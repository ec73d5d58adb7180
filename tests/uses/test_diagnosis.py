"""qdtraj inspect: the verdict rules, the hull overlap, auto robot placement, the run preflight
and an end-to-end diagnosis of the box's door."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from qdtraj_maniskill.cli.commands import main
from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.envs.probes import FreeMotion, hull_overlap
from qdtraj_maniskill.evaluation import one_env
from qdtraj_maniskill.tasks import TaskError, load_suite, load_task
from qdtraj_maniskill.uses import diagnosis
from qdtraj_maniskill.uses.diagnosis import Diagnosis, JointBlockedError, verdict
from support.paths import FULL_TRAVEL_TOLERANCE, SAMPLE_DIR, needs_dev

_BUTTON = {"protrusion": 0.0027, "inward_stroke": 0.0019, "footprint": (0.018, 0.018)}
"""A push button's relief (metres): 2.7 mm proud, pressed 1.9 mm."""


def _diagnosis(**changes) -> Diagnosis:
    outcomes = dict.fromkeys(diagnosis.OUTCOMES, 0)
    outcomes.update(changes.pop("outcomes", {}))
    base = Diagnosis(
        task="s:t",
        robot="panda",
        evaluations=sum(outcomes.values()) or 1,
        outcomes=outcomes,
        detach_steps={},
        best_fitness=0.0,
        reach=0.7,
        start_collision_share=0.5,
        free_motion=1.0,
        free_motion_contacts={},
        overlap=0.0,
        overlap_by_link={},
        region_size=(0.3, 0.3, 0.3),
        moving_link_size=(0.2, 0.2, 0.2),
    )
    return replace(base, **changes)


@pytest.mark.parametrize(
    "changes, cause",
    [
        (dict(free_motion=0.0, free_motion_contacts={"ground <-> link_0": 3.0}), "joint_blocked"),
        (dict(free_motion=0.4), "joint_blocked_partway"),
        (dict(outcomes={"success": 2, "no_grasp": 10}), "ok"),
        (dict(reach=0.2, outcomes={"unreachable": 80, "no_grasp": 20}), "out_of_reach"),
        (dict(overlap=0.5, overlap_by_link={"link_5": 0.5}, outcomes={"start_collision": 50}), "hull_swallows_part"),
        (dict(outcomes={"grasp_fitness_0": 6, "no_grasp": 10}, detach_steps={4: 6}), "lost_at_first_move"),
        (dict(outcomes={"grasp_fitness_0": 6, "no_grasp": 10}, detach_steps={20: 6}), "zero_fitness_grasps"),
        (dict(outcomes={"partial": 3, "no_grasp": 10}, best_fitness=0.4), "partial_only"),
        (dict(start_collision_share=0.99, outcomes={"start_collision": 99, "unreachable": 1}), "start_collisions"),
        (dict(outcomes={"no_grasp": 50}), "no_grasp"),
        (dict(outcomes={"start_collision": 50}, start_collision_share=1.0, relief=_BUTTON), "too_shallow_to_pinch"),
    ],
)
def test_verdict_names_the_cause_and_a_remedy(changes, cause):
    found, line = verdict(_diagnosis(**changes))
    assert found == cause
    assert "remedy" in line or cause == "ok"


def test_a_remedy_never_names_the_decomposition_the_task_already_has():
    swallowed = dict(overlap=0.5, overlap_by_link={"link_5": 0.5}, outcomes={"start_collision": 50})
    crowded = dict(
        start_collision_share=0.99,
        outcomes={"start_collision": 99, "unreachable": 1},
        overlap=0.1,
        overlap_by_link={"link_5": 0.1},
    )
    for changes in (swallowed, crowded):
        assert "collision: coacd_overlap" in verdict(_diagnosis(**changes, collision="hull"))[1]
        line = verdict(_diagnosis(**changes, collision="coacd_overlap"))[1]
        assert "collision: coacd (every mesh" in line and "collision: coacd_overlap" not in line
        assert "finer decomposition" in verdict(_diagnosis(**changes, collision="coacd"))[1]


def test_a_reach_remedy_never_proposes_the_placement_the_task_already_has():
    far = dict(reach=0.2, outcomes={"unreachable": 80, "no_grasp": 20})
    assert "robot_pose: auto" in verdict(_diagnosis(**far, robot_placement="given"))[1]
    line = verdict(_diagnosis(**far, robot_placement="auto"))[1]
    assert "already stands where robot_pose: auto puts it" in line and "robot_base_height" in line


def test_robot_placement_tells_an_auto_placed_base_from_a_given_one():
    fixed = load_task("experimental_box:hinge_close")
    placed = load_task(_auto_inline())
    assert diagnosis.robot_placement(fixed) == "given"
    assert diagnosis.robot_placement(placed) == "auto"
    assert (
        diagnosis.robot_placement(load_task(_auto_inline(robot_base_height=0.3))) == "auto"
    )  # another pedestal, same spot


def test_crowded_starts_on_a_tiny_part_say_it_may_not_be_graspable():
    crowded = dict(start_collision_share=0.99, outcomes={"start_collision": 99, "unreachable": 1})
    assert "push button" in verdict(_diagnosis(**crowded, moving_link_size=(0.004, 0.02, 0.01)))[1]
    assert "push button" not in verdict(_diagnosis(**crowded, moving_link_size=(0.02, 0.35, 0.5)))[1]


def test_a_press_too_shallow_to_pinch_is_named_before_any_collision_remedy():
    crowded = dict(outcomes={"start_collision": 50}, start_collision_share=1.0)
    swallowed = dict(crowded, overlap=1.0, overlap_by_link={"link_5": 1.0}, collision="coacd_overlap")
    for changes in (crowded, swallowed):
        cause, line = verdict(_diagnosis(**changes, relief=_BUTTON))
        assert cause == "too_shallow_to_pinch" and "2.7 mm proud" in line and "0.5 mm once pressed" not in line
        assert "1.5 mm once pressed 65%" in line and "coacd" not in line
    recessed = dict(_BUTTON, protrusion=-0.0002)
    assert "0.2 mm below the body's surface" in verdict(_diagnosis(**crowded, relief=recessed))[1]
    deep = dict(_BUTTON, protrusion=0.02)
    assert verdict(_diagnosis(**crowded, relief=deep))[0] == "start_collisions"
    grasped = dict(outcomes={"partial": 3, "start_collision": 47}, best_fitness=0.4)
    assert verdict(_diagnosis(**grasped, relief=_BUTTON))[0] == "partial_only"
    assert "relief: the moving link stands 2.7 mm proud of the body around it, 1.5 mm at least until 65%" in (
        _diagnosis(**crowded, relief=_BUTTON).report()
    )
    assert "relief:" not in _diagnosis(**crowded).report()


def test_a_partial_grasp_that_presses_on_the_body_says_so():
    plain = _diagnosis(outcomes={"partial": 3, "no_grasp": 10}, best_fitness=0.6)
    assert "more generations" in verdict(plain)[1] and "release" not in plain.report()
    pressed = replace(plain, release_contacts={"panda_leftfinger <-> link_2": 28.0, "panda_hand <-> link_2": 9.0})
    cause, line = verdict(pressed)
    assert (
        cause == "partial_only"
        and "panda_leftfinger <-> link_2" in line
        and "nearer s_target" in line
        and "60%" in line
    )
    assert (
        "release: the best partial grasp pressed on other links before letting go: panda_leftfinger <-> link_2 28 N"
        in replace(pressed, verdict=line).report()
    )


def test_grasp_release_runs_the_evaluation_unchanged_and_reads_what_the_robot_presses_on():
    import gymnasium as gym
    import torch

    import qdtraj_maniskill  # noqa: F401
    from qdtraj_maniskill.assets.box_handles import handle_genotype
    from qdtraj_maniskill.envs.probes import grasp_release

    env = gym.make(
        "ArticulationActivation-v0",
        task="experimental_box:hinge_close",
        robot_uids="panda",
        render_backend="none",
        obs_mode="none",
    ).unwrapped
    try:
        genotype = handle_genotype("hinge_close")[0]
        expected = env.evaluate_genotypes(genotype[None], seed=0)
        release = grasp_release(env, genotype, seed=0)
        assert release.fitness == float(expected.fitness[0]) and release.detach_step == int(expected.detach_step[0])
        assert release.fitness == pytest.approx(1.0, abs=FULL_TRAVEL_TOLERANCE)
        assert release.detach_step > env.schedule.close_steps
        assert all(" <-> " in pair and force > 0 for pair, force in release.contacts.items())
        assert not any(pair.endswith("<-> door") for pair in release.contacts)  # the moving part is not an "other" link
        assert isinstance(release.joint_limits, tuple) and all(" (" in name for name in release.joint_limits)
        assert all(pair.count("panda") == 2 for pair in release.self_contacts)
        again = env.evaluate_genotypes(torch.as_tensor(genotype)[None], seed=0)
        assert float(again.fitness[0]) == release.fitness  # the probe left nothing behind
    finally:
        env.close()


def test_no_collision_remedy_when_no_hull_swallows_the_part():
    crowded = dict(start_collision_share=0.99, outcomes={"start_collision": 99, "unreachable": 1})
    cause, line = verdict(_diagnosis(**crowded))
    assert cause == "start_collisions" and "collision:" not in line and "overlap 0%" in line
    # A fingerless robot link on the moving part: the arm stands in the part's way.
    assert diagnosis.contact_kinds(
        {"panda_link5 <-> door", "panda_link6 <-> door", "panda_hand <-> body"}, ("door",)
    ) == {"arm_on_part", "hand_on_object"}
    assert diagnosis.contact_kinds({"panda_leftfinger <-> ground", "panda_hand <-> door"}, ("door",)) == {
        "ground",
        "hand_on_part",
    }
    arm = dict(
        start_contacts={"panda_link5 <-> door": 20, "panda_link6 <-> door": 12},
        start_contacts_probed=24,
        start_contact_kinds={"arm_on_part": 20},
    )
    cause, line = verdict(_diagnosis(**crowded, **arm))
    assert (
        cause == "arm_in_sweep"
        and "in 20 of 24 probed" in line
        and "the arm stands in the part's way" in line
        and "collision:" not in line
    )
    ground = dict(
        start_contacts={"panda_hand <-> ground": 18}, start_contacts_probed=20, start_contact_kinds={"ground": 18}
    )
    assert verdict(_diagnosis(**crowded, **ground))[0] == "ground_contact"


def test_a_base_in_the_part_s_sweep_is_named_before_collisions():
    line = verdict(_diagnosis(base_in_sweep=True, start_collision_share=1.0, outcomes={"start_collision": 60}))
    assert line[0] == "base_in_sweep" and "leave robot_pose out" in line[1]
    report = _diagnosis(base_in_sweep=True, robot_pose=(-0.8, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0), held_reach=0.12).report()
    base = "robot base: (-0.80, 0.00, 0.00) m, heading 0 deg, the part's sweep passes within 25 cm of it"
    assert f"{base}: given in the task" in report
    assert "reach held over the motion 12%" in report


def test_the_report_names_the_base_position_once():
    note = "robot_pose: auto: base at (-0.72, -0.07, 0.00) m, reach held over the motion 45% (start 52%)"
    report = _diagnosis(robot_pose=(-0.72, -0.07, 0.0, 1.0, 0.0, 0.0, 0.0), placement_note=note).report()
    line = next(line for line in report.splitlines() if line.startswith("robot base:"))
    assert line.count("-0.72") == 1 and "robot_pose: auto: reach held over the motion 45% (start 52%)" in line


def test_what_ended_a_partial_grasp_is_named():
    partial = dict(outcomes={"partial": 3, "no_grasp": 10}, best_fitness=0.5)
    limit = verdict(_diagnosis(**partial, release_joint_limits=("panda_joint4 (lower)",)))
    assert limit[0] == "partial_joint_limit" and "panda_joint4 (lower)" in limit[1]
    reach = verdict(_diagnosis(**partial, release_reach_lost_at=0.55))
    assert reach[0] == "partial_end_of_reach" and "end of the arm's reach" in reach[1] and "55%" in reach[1]
    assert verdict(_diagnosis(**partial, release_reach_lost_at=0.9))[0] == "partial_only"  # lost well after it let go
    folded = verdict(_diagnosis(**partial, release_self_contacts={"panda_link2 <-> panda_link6": 30.0}))
    assert folded[0] == "partial_self_collision" and "panda_link2 <-> panda_link6" in folded[1]
    pushes = {"link_1 <-> door": 12.0}
    pushed = _diagnosis(**partial, release_arm_pushes=pushes, release_joint_limits=("joint_3 (lower)",))
    assert verdict(pushed)[0] == "partial_arm_push" and "link_1 <-> door" in verdict(pushed)[1], "named first"
    assert "release: the part pushed the arm's own links, which ends the carry: link_1 <-> door 12 N" in pushed.report()


def test_a_search_that_found_nothing_is_never_ok():
    line = verdict(
        _diagnosis(outcomes={"success": 1, "no_grasp": 127}, search={"evaluations": 1024, "grasps": 0, "successes": 0})
    )
    assert line[0] == "search_missed" and not line[1].startswith("ok") and "1024 evaluations" in line[1]
    assert verdict(_diagnosis(outcomes={"success": 1, "no_grasp": 127}))[0] == "ok"  # inspect's own, no search


def test_start_contacts_and_reach_along_the_motion_on_the_box():
    import gymnasium as gym
    import torch

    import qdtraj_maniskill  # noqa: F401
    from qdtraj_maniskill.assets.box_handles import handle_genotype
    from qdtraj_maniskill.envs.probes import reach_along_motion, start_contacts

    env = gym.make(
        "ArticulationActivation-v0",
        task="experimental_box:hinge_close",
        robot_uids="panda",
        render_backend="none",
        obs_mode="none",
    ).unwrapped
    try:
        handle = handle_genotype("hinge_close")[0]
        # The handle's orientation 8 cm inside the cabinet's front face: every IK candidate puts the hand in it.
        inside = handle.clone()
        inside[:3] = torch.tensor([-0.12, 0.0, 0.35])
        result = env.evaluate_genotypes(inside[None], seed=0)
        assert bool(result.ik_success[0]) and bool(result.start_collision[0])
        touching = start_contacts(env, inside, seed=0)
        assert touching and all(" <-> " in pair and force >= 1.0 for pair, force in touching.items())
        assert any(pair.startswith("panda_") and pair.endswith("cabinet") for pair in touching)
        reach = reach_along_motion(env, torch.stack([handle, handle]), count=3)
        assert reach.reached.shape == (2, 3) and reach.reached[:, 0].all()
        assert np.isnan(reach.lost_at()).all() == reach.held.all()
        expected = env.evaluate_genotypes(handle[None], seed=0)
        again = env.evaluate_genotypes(handle[None], seed=0)
        assert float(again.fitness[0]) == float(expected.fitness[0])  # the probes left nothing behind
    finally:
        env.close()


def test_a_blocked_joint_outranks_everything_else():
    found, _ = verdict(_diagnosis(free_motion=0.01, reach=0.0, overlap=0.9, outcomes={"success": 3}))
    assert found == "joint_blocked"


def _cube(centre, half):
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    return np.asarray(centre, dtype=float) + half * signs


def test_hull_overlap_counts_vertices_inside_other_links():
    shapes = {"button": [_cube((0, 0, 0), 0.01)], "body": [_cube((0, 0, 0), 0.1)], "far": [_cube((1, 0, 0), 0.1)]}
    overlap = hull_overlap(shapes, "button")
    assert overlap.inside_fraction == 1.0
    assert overlap.by_link == {"body": 1.0}
    touching = {"button": [_cube((0.11, 0, 0), 0.01)], "body": [_cube((0, 0, 0), 0.1)]}
    assert hull_overlap(touching, "button").inside_fraction == 0.0  # on the face: not 1 mm deep
    assert (
        hull_overlap(
            {"button": [_cube((0.095, 0, 0), 0.01)], "body": [_cube((0, 0, 0), 0.1)]}, "button"
        ).inside_fraction
        == 0.5
    )


def test_hull_overlap_of_a_part_with_a_carried_handle():
    # A handle overlapping its door is part of the moving part: not an obstacle, and its own
    # vertices count (4 of its 8 corners are inside the body's hull; the door only touches it).
    shapes = {
        "door": [_cube((0, 0, 0), 0.01)],
        "handle": [_cube((0.005, 0, 0), 0.012)],
        "body": [_cube((0.05, 0, 0), 0.04)],
    }
    assert hull_overlap(shapes, "door").by_link == {"handle": 0.5}
    overlap = hull_overlap(shapes, ["door", "handle"])
    assert overlap.by_link == {"body": 0.25} and overlap.inside_fraction == 0.25


def _auto_inline(**overrides) -> dict:
    return {
        "urdf": "builtin:experimental_box",
        "name": "t",
        "joint": "door_hinge",
        "s_init": "90deg",
        "s_target": "0deg",
        "robot_pose": "auto",
        **overrides,
    }


def test_robot_base_height_needs_auto_placement():
    with pytest.raises(TaskError, match="robot_base_height.*needs robot_pose: auto"):
        load_task(_auto_inline(robot_pose=[-0.8, 0, 0, 1, 0, 0, 0], robot_base_height=0.2))
    with pytest.raises(TaskError, match="robot_pose"):
        load_task(_auto_inline(robot_pose="automatic"))


def test_check_joint_moves_raises_before_a_search(monkeypatch):
    from qdtraj_maniskill.envs import probes

    monkeypatch.setattr(probes, "free_motion", lambda env: FreeMotion(0.0, 0.01, 1.57, {("ground", "door"): 2.0}))
    with pytest.raises(JointBlockedError, match="only 0.0% of the way.*ground <-> door") as error:
        diagnosis.check_joint_moves("experimental_box:hinge_close")
    assert isinstance(error.value, QDTrajError)


def test_run_reports_a_blocked_joint_before_writing_anything(monkeypatch, tmp_path, capsys):
    from qdtraj_maniskill.envs import probes

    monkeypatch.setattr(probes, "free_motion", lambda env: FreeMotion(0.0, 0.0, 1.57, {}))
    out = tmp_path / "run"
    assert main(["run", "--generations", "1", "--batch-size", "2", "--out", str(out), "--no-progress"]) == 2
    assert "no search can succeed" in capsys.readouterr().err
    assert not out.exists()


def test_inspect_gives_the_errors_of_run(capsys):
    assert main(["inspect", "experimental_box:no_such_task"]) == 2
    inspect_error = capsys.readouterr().err
    assert "qdtraj inspect: error:" in inspect_error and "no_such_task" in inspect_error
    assert main(["run", "--task", "experimental_box:no_such_task", "--no-progress"]) == 2
    run_error = capsys.readouterr().err
    assert inspect_error.split("error: ", 1)[1] == run_error.split("error: ", 1)[1]


def test_inspect_the_box_door(tmp_path, capsys):
    picture, report = tmp_path / "door.png", tmp_path / "door.json"
    assert (
        main(
            [
                "inspect",
                "experimental_box:hinge_close",
                "--evaluations",
                "24",
                "--picture",
                str(picture),
                "--json",
                str(report),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "free motion: the drive alone reaches 100% of the travel" in printed
    assert "verdict:" in printed
    data = json.loads(report.read_text())
    assert sum(data["outcomes"].values()) == 24
    assert data["free_motion"] == pytest.approx(1.0, abs=1e-3)
    assert 0.0 < data["reach"] <= 1.0
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_inspect_draws_with_the_surface_sampler_and_a_run_diagnoses_with_its_own(tmp_path, capsys, monkeypatch):
    report = tmp_path / "door.json"
    argv = [
        "inspect",
        "experimental_box:hinge_close",
        "--evaluations",
        "16",
        "--picture",
        "none",
        "--json",
        str(report),
        "--num-workers",
        "0",
    ]
    assert main([*argv, "--sampler", "surface"]) == 0
    assert "of 16 surface samples reachable" in capsys.readouterr().out
    data = json.loads(report.read_text())
    assert data["sampler"] == "surface" and sum(data["outcomes"].values()) == 16
    grasps = sum(data["outcomes"][name] for name in ("grasp_fitness_0", "partial", "success"))
    assert grasps >= 2, data["outcomes"]  # a third of the surface sampler's starts grasp the door
    # The uniform sampler's no-grasp verdict points at the surface sampler; the surface one does not.
    assert "--sampler surface" in verdict(_diagnosis(outcomes={"no_grasp": 50}, sampler="uniform"))[1]
    assert "--sampler" not in verdict(_diagnosis(outcomes={"no_grasp": 50}, sampler="surface"))[1]

    from qdtraj_maniskill.experiments import run

    asked = []
    monkeypatch.setattr(diagnosis, "diagnose_task", lambda task, **kwargs: asked.append(kwargs) or _diagnosis())
    run.make_evaluator.diagnose(run.RunConfig(sampler="surface"))
    assert asked[0]["sampler"] == "surface"


def test_inspect_stops_once_enough_evaluations_succeed(monkeypatch):
    monkeypatch.setattr(diagnosis, "FIRST_ROUND", 8)
    classify = diagnosis.classify
    rows: list[tuple[str, float]] = []
    monkeypatch.setattr(
        diagnosis, "classify", lambda r: rows.append((classify(r)[0], float(r.fitness[0]))) or classify(r)
    )
    kwargs = dict(evaluations=24, sampler="surface", seed=0, picture=None, num_workers=0)
    full = diagnosis.diagnose_task("experimental_box:hinge_close", enough_successes=0, **kwargs)
    assert full.evaluations == full.evaluations_asked == 24 and "stopped" not in full.report()
    full_rows, rows[:] = list(rows), []
    successes = [i for i, (name, _) in enumerate(full_rows) if name == "success"]
    assert len(successes) >= 2, "the box's door: the surface sampler's start poses succeed often"
    # Enough successes within the first round: the whole first round still runs.
    stopped = diagnosis.diagnose_task("experimental_box:hinge_close", enough_successes=1, **kwargs)
    assert stopped.outcomes["success"] >= 1 and stopped.evaluations == 8 and stopped.evaluations_asked == 24
    assert "stopped after 8 of 24" in stopped.report() and stopped.cause == "ok"
    # The evaluations it ran are the first ones of the diagnosis that runs them all.
    assert rows == full_rows[:8]
    # After the first round it stops at the evaluation that brings the successes to K.
    rows[:] = []
    monkeypatch.setattr(diagnosis, "FIRST_ROUND", 1)
    enough = len(successes)
    exact = diagnosis.diagnose_task("experimental_box:hinge_close", enough_successes=enough, **kwargs)
    assert exact.evaluations == max(successes) + 1 and exact.outcomes["success"] == enough
    assert rows == full_rows[: max(successes) + 1]
    # A worker takes a few rows at a time from the last ones backwards while this process
    # evaluates from the first: the rows past the stop are dropped, and the diagnosis is the one
    # of this process alone, whether the stop falls in this process's rows or the worker's.
    start_workers = diagnosis._start_workers

    def built_before_the_first_row(*args):  # so that the worker takes some rows
        workers = start_workers(*args)
        while not workers.workers_ready():
            time.sleep(0.05)
        return workers

    monkeypatch.setattr(diagnosis, "_start_workers", built_before_the_first_row)
    evaluate_rows, in_process = one_env.evaluate_rows, []
    monkeypatch.setattr(one_env, "evaluate_rows", lambda *a: in_process.append(1) or evaluate_rows(*a))
    for k, expected, reference in ((0, full_rows, full), (enough, full_rows[: max(successes) + 1], exact)):
        rows[:], in_process[:] = [], []
        parallel = diagnosis.diagnose_task(
            "experimental_box:hinge_close", enough_successes=k, **{**kwargs, "num_workers": 1}
        )
        assert rows == expected
        assert (parallel.evaluations, parallel.outcomes, parallel.detach_steps, parallel.best_fitness) == (
            reference.evaluations, reference.outcomes, reference.detach_steps, reference.best_fitness,
        )  # fmt: skip
        if k == 0:
            assert 0 < len(in_process) < len(expected), "this process and the worker each evaluate some rows"
    with pytest.raises(ValueError, match="num_workers"):
        diagnosis.diagnose_task("experimental_box:hinge_close", evaluations=8, num_workers=-1)
    with pytest.raises(ValueError, match="enough_successes"):
        diagnosis.diagnose_task("experimental_box:hinge_close", evaluations=8, enough_successes=-1)


@pytest.mark.slow  # loads and places all 73 dev tasks (about 1.5 minutes on two cores)
@needs_dev
def test_dev_suite_covers_every_object():
    tasks = load_suite("partnet_dev", partnet_dir=SAMPLE_DIR)
    objects = {task.object_name for task in tasks.values()}
    assert len(objects) == 24 == len([p for p in SAMPLE_DIR.iterdir() if (p / "mobility.urdf").is_file()])
    assert all(task.description for task in tasks.values())
    sample = load_suite("partnet_sample", partnet_dir=SAMPLE_DIR)
    assert set(sample) <= set(tasks)


def test_runs_without_grasps_carry_the_verdict_into_summary_and_suite_table(tmp_path):
    from qdtraj_maniskill.experiments.suite import SUITE_RESULTS_FILE, run_suite
    from support.fake_evaluator import FakeEvaluator
    from support.suites import table_rows, tiny_config

    class NoGraspEvaluator(FakeEvaluator):
        def evaluate(self, genotypes):
            result = super().evaluate(genotypes)
            result.grasp_success[:] = False
            result.fitness[:] = 0.0
            result.success[:] = False
            result.detach_step[:] = 0
            return result

    checked = []

    def factory(config):
        return NoGraspEvaluator(task_ref=config.task)

    factory.preflight = lambda config: checked.append(config.task)
    factory.diagnose = lambda config: f"no grasp on {config.task}; remedy: more budget"
    config = tiny_config(tmp_path)
    result = run_suite(config, evaluator_factory=factory, progress=False)
    ran = result.results[result.results.status == "ok"]
    assert len(ran) > 0 and len(checked) == len(ran)
    assert all(v.startswith("no grasp on") for v in ran.verdict)
    rows = table_rows(Path(config.out))
    assert all(rows[name]["verdict"].startswith("no grasp on") for name in ran.task)
    assert "verdict" in (Path(config.out) / SUITE_RESULTS_FILE).read_text().splitlines()[0]


def test_runs_with_partial_grasps_and_no_success_get_a_verdict_with_the_search_counts(tmp_path):
    from qdtraj_maniskill.experiments.run import RunConfig, run_qd
    from support.fake_evaluator import FakeEvaluator

    class PartialEvaluator(FakeEvaluator):
        def evaluate(self, genotypes):
            result = super().evaluate(genotypes)
            result.fitness[:] = result.fitness.clamp(max=0.4)
            result.success[:] = False
            return result

    asked = []

    def factory(config):
        return PartialEvaluator(task_ref=config.task)

    factory.diagnose = lambda config, search: asked.append(search) or "partial grasps; remedy: more generations"
    result = run_qd(
        RunConfig(generations=2, batch_size=8, out=str(tmp_path / "run"), num_workers=0),
        evaluator_factory=factory,
        progress=False,
    )
    assert result.stats.num_grasps > 0 and result.stats.num_successes == 0
    assert result.summary["verdict"] == "partial grasps; remedy: more generations"
    assert asked == [
        {"evaluations": 16, "grasps": result.stats.num_grasps, "successes": 0, "best_fitness": result.stats.obj_max}
    ]


@needs_dev
def test_a_flap_that_would_sweep_through_the_floor_lifts_its_placed_object():
    from qdtraj_maniskill.partnet import describe_object
    from qdtraj_maniskill.tasks.robot_placement import GROUND_CLEARANCE, _box_corners, _world

    flap, upper = (
        load_task(f"partnet_dev:{name}", partnet_dir=SAMPLE_DIR)
        for name in ("cabinet_46108_lower_door0_open", "cabinet_46108_upper_door2_open")
    )
    assert flap.object_pose[2] > upper.object_pose[2]  # only the task whose part dips is lifted
    description = describe_object(flap.urdf_path)
    low, high = description.bounds({flap.joint: flap.s_target}, flap.scale)
    assert _world(_box_corners(low, high), flap.object_pose)[:, 2].min() >= GROUND_CLEARANCE - 1e-9
    given = load_task({**_auto_inline(), "robot_pose": [-0.8, 0, 0, 1, 0, 0, 0]})
    assert given.object_pose == (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)  # a given pose is never moved


@needs_dev
def test_coacd_overlap_picks_the_body_piece_that_swallows_a_button():
    from qdtraj_maniskill.tasks.collision_overlap import overlapping_mesh_files

    button = load_task("partnet_dev:microwave_7128_button_press", partnet_dir=SAMPLE_DIR)
    assert [p.name for p in overlapping_mesh_files(button)] == ["original-36.obj"]  # README: the button's hull
    assert button.collision == "coacd_overlap"  # what the default collision: auto resolves to
    assert load_task({**_auto_inline(), "collision": "coacd_overlap"}).collision == "coacd_overlap"
    door = load_task("experimental_box:hinge_close")
    assert overlapping_mesh_files(door) == set()  # the box's door is in no other piece's hull
    assert door.collision == "hull"


def test_a_pressed_button_gets_the_press_verdicts_not_the_grasp_ones():
    pressed = dict(relief=_BUTTON, interaction="press", interaction_note="interaction: press (too shallow)")
    cause, line = verdict(_diagnosis(outcomes={"no_grasp": 40}, press_face_covered=0.0, **pressed))
    assert cause == "press_no_contact" and "interaction: press" in line and "remedy: none" not in line
    cause, line = verdict(_diagnosis(outcomes={"no_grasp": 40}, press_face_covered=1.0, collision="hull", **pressed))
    assert cause == "press_face_covered" and "cover 100% of its face" in line and "collision: coacd_overlap" in line
    assert verdict(_diagnosis(outcomes={"success": 3, "no_grasp": 40}, **pressed))[0] == "ok"
    cause, line = verdict(_diagnosis(outcomes={"no_grasp": 40}, press_face_covered=0.0, press_candidates=0, **pressed))
    assert cause == "press_no_room" and "the hand and the wrist" in line
    report = _diagnosis(outcomes={"no_grasp": 40}, press_face_covered=0.0, **pressed).report()
    assert "interaction: press: interaction: press (too shallow); the other links' collision shapes cover 0%" in report
    assert "interaction:" not in _diagnosis(outcomes={"no_grasp": 40}).report()
    cause, line = verdict(_diagnosis(outcomes={"no_grasp": 40}, relief=_BUTTON))
    assert cause == "too_shallow_to_pinch" and "remedy: interaction: press" in line
