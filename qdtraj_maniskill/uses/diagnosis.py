"""``qdtraj inspect TASK``: why a task does or does not yield trajectories, in seconds, no search.

:func:`diagnose_task` builds the task's env once (CPU, in this process) and measures

* **free motion**: the object drive alone, robot parked away, from ``s_init`` towards
  ``s_target`` (:func:`~qdtraj_maniskill.envs.probes.free_motion`): the travel fraction reached
  and the contacts that block it;
* **overlap**: the share of the moving part's collision vertices (the moving link and the links
  it carries) inside other links' shapes at ``s_init``
  (:func:`~qdtraj_maniskill.envs.probes.hull_overlap`), the part a convex hull swallowed;
* **random evaluations** (default 256) drawn like a search's first population (``sampler``
  ``uniform``: positions uniform in ``search_region()``, orientations uniform on SO(3);
  ``surface``: the surface sampler's varied grasp candidates), split into unreachable, start
  collision, no grasp, grasp with fitness 0, partial and success, with the detach-step
  histogram of the grasps; **reach** is the share of them the arm's IK places, and of those the
  share that start touching the object. The first ``FIRST_ROUND`` always run; after them the
  diagnosis stops at the evaluation that brings the successes to ``enough_successes``: the
  verdict is then "ok", and successful evaluations, which run the whole schedule, are what made
  a diagnosis of an easy task slow. With ``num_workers`` (``qdtraj inspect``'s default: one
  fewer than the cores), worker processes (the
  :class:`~qdtraj_maniskill.evaluation.evaluator.Evaluator` of a run, started first: they import
  the simulator while this process loads the task and builds its own env) take the last rows
  while this process evaluates the first ones, with the results this process alone gives;
* **placement**: the base pose and how it was chosen (given, or placed from the geometry), and
  the placement model's view of it (:func:`~qdtraj_maniskill.tasks.robot_placement.assess_base`): the
  reach it holds over the part's motion, and whether the part's sweep passes within
  ``BASE_CLEARANCE`` of it;
* **relief**: for a press (a part that slides into the body by less than its smallest side: a
  push button, a key), how far it stands proud of the body's surface around it, at ``s_init``
  and at the share of its stroke a success needs
  (:func:`~qdtraj_maniskill.tasks.part_relief.part_relief`, from the collision meshes' triangles,
  so a hull that fills the recess a button sits in does not hide it);
* **start contacts**: for the start-collision outcomes, what touches what
  (:func:`~qdtraj_maniskill.envs.probes.start_contacts`): which robot link against which object
  link, the moving part or the ground, so that an arm in the part's way is told from a gripper
  in a hull;
* **release**: with partial grasps and no success, the best partial grasp is evaluated again
  with the robot's contacts read at every step
  (:func:`~qdtraj_maniskill.envs.probes.grasp_release`), and carried along the motion by the
  arm's IK (:func:`~qdtraj_maniskill.envs.probes.reach_along_motion`): what ended the contact:
  an arm joint at its limit, the end of the arm's reach, the arm folding onto itself, or the
  object's other links (a stapler arm lowered onto its base carries the fingers into the base);

and condenses them into one :attr:`Diagnosis.verdict` line: the most likely cause and its
remedy (a task setting, a collision option, a robot placement). A collision remedy is offered
only where a hull swallows part of the moving link (the overlap above 0 %); given the run's own
search counts (``search``), a task whose random evaluations succeed but whose search found
none is never "ok". :func:`~qdtraj_maniskill.uses.diagnosis_picture.plot_diagnosis` draws the
collision geometry at ``s_init`` and ``s_target`` (moving link highlighted), the search region,
the robot base and its reach (matplotlib Agg, no render device).
"""

from __future__ import annotations

import collections
import re
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from qdtraj_maniskill.core.errors import QDTrajError
from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD
from qdtraj_maniskill.qd.settings import DEFAULT_SAMPLER
from qdtraj_maniskill.tasks.part_relief import PINCH_RELIEF
from qdtraj_maniskill.tasks.robot_placement import BASE_CLEARANCE
from qdtraj_maniskill.uses.diagnosis_picture import plot_diagnosis
from qdtraj_maniskill.uses.settings import (
    DEFAULT_INSPECT_ENOUGH_SUCCESSES,
    DEFAULT_INSPECT_EVALUATIONS,
    INSPECT_FIRST_ROUND,
)

DEFAULT_EVALUATIONS = DEFAULT_INSPECT_EVALUATIONS
FIRST_ROUND = INSPECT_FIRST_ROUND
WORKER_CHUNK = 8
"""Rows a worker of the random evaluations takes at a time (from the last rows backwards)."""
BLOCKED_FRACTION = 0.05
"""Free motion below this share of the travel: the drive cannot move the joint at all."""
SWALLOWED_FRACTION = 0.3
"""An overlap at least this large (moving link's vertices inside other links' shapes) hides the part."""
LOW_REACH = 0.4
"""Below this share of reachable region samples the placement, not the search, is at fault: with
orientations uniform on SO(3), a region well inside the panda's workspace is 60-80 % reachable,
and a task reached far less often finds successes once the robot is placed by
``robot_pose: auto`` (docs/results/design_measurements.md)."""
SMALL_PART = 0.03
"""Metres: a moving part whose largest side is below this (a push button) and whose
starts all touch the body may leave no room for two open fingers at all: QDTraj's evaluation
holds the part in a grasp, it does not press it."""
COVERED_FACE = 0.5
"""A press whose part's face the other links' collision shapes cover this much or more cannot reach it."""
OUTCOMES = ("unreachable", "start_collision", "no_grasp", "grasp_fitness_0", "partial", "success")
START_PROBES = 24
"""Start-collision outcomes whose contacts are read (:func:`~qdtraj_maniskill.envs.probes.start_contacts`)."""
HAND_LINKS = ("hand", "finger", "tcp", "gripper", "jaw")
"""A robot link whose name holds one of these (in any case) is the gripper; the others are the
arm (the panda's hand and fingers, Fetch's gripper and fingers, SO-100's jaws, Koch's moving jaw;
Koch's fixed jaw, ``link_6``, counts as the arm)."""
REACH_POSITIONS = 9
"""Positions from s_init to s_target at which the best partial grasp's pose is carried and solved."""
REACH_LOST_SLACK = 0.15
"""Travel fraction: the IK losing a grasp's pose at most this far past where its contact ended
names the end of reach as the cause."""


class JointBlockedError(QDTrajError):
    """The object drive alone cannot move the task joint: no search can succeed."""


@dataclass(frozen=True)
class Diagnosis:
    """What :func:`diagnose_task` measured on one task.

    Attributes:
        task: the task reference (``suite:name``).
        robot: the robot uid.
        evaluations: random evaluations run.
        evaluations_asked: random evaluations asked for; more than ``evaluations`` when the
            diagnosis stopped early, ``enough_successes`` having succeeded.
        outcomes: :data:`OUTCOMES` -> count (they sum to ``evaluations``).
        detach_steps: detach step -> count, over the grasps.
        best_fitness: the largest fitness among the random evaluations.
        reach: share of the evaluations whose start pose the robot reaches.
        start_collision_share: of the reached ones, the share that touch the object at the start.
        free_motion: joint travel fraction the drive alone reaches.
        free_motion_contacts: ``"a <-> b"`` -> largest contact impulse (N s) during the free motion.
        overlap: share of the moving link's vertices inside other links' shapes at ``s_init``.
        overlap_by_link: other link -> its share.
        region_size: ``[3]`` metres, the search region's sides.
        moving_link_size: ``[3]`` metres, the moving link's box at ``s_init``.
        cause: a short key for the verdict (``ok``, ``joint_blocked``, ``out_of_reach``, ...).
        verdict: one line: the most likely cause and the remedy.
        seconds: wall time of the diagnosis (build included).
        picture: the figure's path, if one was written.
        sampler: what drew the random evaluations (``uniform``, or ``surface``; ``uniform`` too
            when ``surface`` was asked for a moving link with no grasp candidate).
        collision: the task's collision mode as loaded (``collision: auto`` resolved), so a
            remedy never names the decomposition the task already has.
        release_contacts: ``"robot link <-> object link"`` -> largest force (N) the best partial
            grasp pressed with on a link outside the moving part before letting go (only with
            partial grasps and no success; empty otherwise).
        robot_placement: ``auto`` when the robot base stands where ``robot_pose: auto`` puts it
            (its position across the floor and its heading; the pedestal may differ), else
            ``given``: a remedy never proposes the placement the task already has.
        robot_pose: the base pose the task evaluates with.
        placement_note: how it was chosen (the loader's line for ``robot_pose: auto``, else
            that the task gives it).
        held_reach: the placement model's reach held over the motion from this base (0 to 1).
        base_in_sweep: the volume the moving part sweeps passes within ``BASE_CLEARANCE`` of the
            base's vertical axis (the placement model's keep-out column).
        start_contacts: ``"robot link <-> object link"`` (or ``<-> ground``) -> the number of the
            probed start-collision outcomes (``start_contacts_probed``) where it touches.
        start_contact_kinds: :func:`contact_kinds` -> the number of probed starts with one.
        release_self_contacts, release_joint_limits: the best partial grasp's contacts between
            the robot's own links, and the arm joints at a limit when it let go.
        release_reach_lost_at: the travel fraction at which the arm's IK loses that grasp's pose
            carried along the motion; None when it never does.
        release_arm_pushes: ``"arm link <-> moving link"`` -> largest force (N) with which the
            moving part pushed a link of the arm outside the hand while the best partial grasp
            carried it (``probes.GraspRelease.arm_pushes``): what ends the carry.
        search: the run's final counts (``evaluations``, ``grasps``, ``successes``), when a run
            asks after its search.
        relief: for a press (:func:`is_press`), :class:`~qdtraj_maniskill.tasks.part_relief.PartRelief`'s
            ``protrusion``, ``inward_stroke`` and ``footprint`` in metres; None otherwise.
        interaction: the interaction the random evaluations ran in (the task's: ``press`` for a
            part too shallow to pinch, else ``adaptive``).
        interaction_note: the loader's line for an ``interaction`` remedy, else "".
        press_face_covered: with ``interaction`` ``press``, the share of the part's outer face that
            the object's other collision shapes cover (no press reaches it there); else None.
        press_candidates: with ``interaction`` ``press``, the distinct press start candidates
            (``link_surface.press_candidates``); else None.
    """

    task: str
    robot: str
    evaluations: int
    outcomes: dict[str, int]
    detach_steps: dict[int, int]
    best_fitness: float
    reach: float
    start_collision_share: float
    free_motion: float
    free_motion_contacts: dict[str, float]
    overlap: float
    overlap_by_link: dict[str, float]
    region_size: tuple[float, float, float]
    moving_link_size: tuple[float, float, float]
    cause: str = ""
    verdict: str = ""
    seconds: float = 0.0
    picture: str | None = field(default=None)
    sampler: str = DEFAULT_SAMPLER
    collision: str = "hull"
    robot_placement: str = "given"
    evaluations_asked: int = 0
    release_contacts: dict[str, float] = field(default_factory=dict)
    robot_pose: tuple[float, ...] = ()
    placement_note: str = ""
    held_reach: float | None = None
    base_in_sweep: bool = False
    start_contacts: dict[str, int] = field(default_factory=dict)
    start_contacts_probed: int = 0
    start_contact_kinds: dict[str, int] = field(default_factory=dict)
    release_self_contacts: dict[str, float] = field(default_factory=dict)
    release_joint_limits: tuple[str, ...] = ()
    release_reach_lost_at: float | None = None
    release_arm_pushes: dict[str, float] = field(default_factory=dict)
    search: dict | None = None
    relief: dict | None = None
    interaction: str = "adaptive"
    interaction_note: str = ""
    press_face_covered: float | None = None
    press_candidates: int | None = None

    def to_dict(self) -> dict:
        """JSON-serialisable (detach-step keys become strings)."""
        d = asdict(self)
        d["detach_steps"] = {str(k): v for k, v in self.detach_steps.items()}
        return d

    def _placement_how(self) -> str:
        """How the base was chosen: the loader's placement line without the position the report
        prints just before it, or "given in the task"."""
        if not self.placement_note:
            return "given in the task"
        return re.sub(r"base at \([^)]*\) m, ", "", self.placement_note, count=1)

    def _stop_note(self) -> str:
        if self.evaluations_asked <= self.evaluations:
            return ""
        return f" (stopped after {self.evaluations} of {self.evaluations_asked}: enough successes for the verdict)"

    def report(self) -> str:
        """The multi-line text ``qdtraj inspect`` prints."""
        n = max(self.evaluations, 1)
        shares = ", ".join(
            f"{name.replace('_', ' ')} {count} ({100 * count / n:.0f}%)" for name, count in self.outcomes.items()
        )
        contacts = (
            "; ".join(f"{pair} {impulse:.2g} N s" for pair, impulse in list(self.free_motion_contacts.items())[:4])
            or "none"
        )
        overlap = (
            ", ".join(f"{link} {100 * share:.0f}%" for link, share in list(self.overlap_by_link.items())[:3]) or "none"
        )
        detach = ", ".join(f"{step}: {count}" for step, count in sorted(self.detach_steps.items())) or "no grasp"
        cm = lambda v: " x ".join(f"{100 * x:.0f}" for x in v) + " cm"  # noqa: E731
        samples = "region samples" if self.sampler == "uniform" else f"{self.sampler} samples"
        base = ", ".join(f"{v:.2f}" for v in self.robot_pose[:3])
        yaw = 2 * np.degrees(np.arctan2(self.robot_pose[6], self.robot_pose[3])) if len(self.robot_pose) == 7 else 0.0
        held = (
            f"; the placement model: reach held over the motion {100 * self.held_reach:.0f}%"
            if self.held_reach is not None
            else ""
        )
        sweep = f", the part's sweep passes within {100 * BASE_CLEARANCE:.0f} cm of it" if self.base_in_sweep else ""
        lines = [
            f"task {self.task} ({self.robot}); region {cm(self.region_size)}, moving link {cm(self.moving_link_size)}",
            f"robot base: ({base}) m, heading {yaw:.0f} deg{sweep}: {self._placement_how()}{held}",
            f"free motion: the drive alone reaches {100 * self.free_motion:.0f}% of the travel; contacts: {contacts}",
            f"overlap: {100 * self.overlap:.0f}% of the moving link's collision vertices lie inside other links' "
            f"shapes ({overlap})",
            f"reach: {100 * self.reach:.0f}% of {self.evaluations} {samples} reachable; of those "
            f"{100 * self.start_collision_share:.0f}% start in collision",
            f"outcomes: {shares}; best fitness {self.best_fitness:.2f}{self._stop_note()}",
            f"detach steps of the grasps: {detach}",
        ]
        if self.interaction != "adaptive":
            how = self.interaction_note or "given in the task"
            covered = (
                f"; the other links' collision shapes cover {100 * self.press_face_covered:.0f}% of the part's face"
                if self.press_face_covered is not None
                else ""
            )
            if self.press_candidates is not None:
                covered += f"; {self.press_candidates} press start candidates"
            lines.insert(2, f"interaction: {self.interaction}: {how}{covered} (a grasp below: a press's contact)")
        if self.relief is not None:
            least = _least_relief(self.relief)
            lines.append(
                f"relief: the moving link stands {_mm(self.relief['protrusion'])} proud of the body around it, "
                f"{_mm(least)} at least until {100 * SUCCESS_THRESHOLD:.0f}% of its "
                f"{_mm(self.relief['inward_stroke'])} press (negative: recessed)"
            )
        if self.start_contacts:
            touching = ", ".join(f"{pair} {count}" for pair, count in list(self.start_contacts.items())[:4])
            lines.append(f"start contacts (of {self.start_contacts_probed} start collisions probed): {touching}")
        if self.release_contacts:
            pressed = "; ".join(f"{pair} {force:.0f} N" for pair, force in list(self.release_contacts.items())[:3])
            lines.append(f"release: the best partial grasp pressed on other links before letting go: {pressed}")
        if self.release_arm_pushes:
            pushed = "; ".join(f"{pair} {force:.0f} N" for pair, force in list(self.release_arm_pushes.items())[:3])
            lines.append(f"release: the part pushed the arm's own links, which ends the carry: {pushed}")
        if self.release_joint_limits or self.release_self_contacts or self.release_reach_lost_at is not None:
            parts = []
            if self.release_joint_limits:
                parts.append("arm joints at a limit " + ", ".join(self.release_joint_limits))
            if self.release_self_contacts:
                parts.append("the arm touching itself " + ", ".join(list(self.release_self_contacts)[:2]))
            if self.release_reach_lost_at is not None:
                parts.append(f"the arm's IK loses the grasp at {100 * self.release_reach_lost_at:.0f}% of the travel")
            lines.append("release: when the best partial grasp let go: " + "; ".join(parts))
        lines += [
            f"verdict: {self.verdict}",
        ]
        if self.picture:
            lines.append(f"picture: {self.picture}")
        return "\n".join(lines)


def _mm(metres: float) -> str:
    return f"{1000 * metres:.1f} mm"


def _least_relief(relief: dict) -> float:
    """Metres the part stands proud at least from s_init until the share of its press a success needs."""
    return min(relief["protrusion"], relief["protrusion"] - SUCCESS_THRESHOLD * relief["inward_stroke"])


def is_press(relief) -> bool:
    """A part that slides into the body by less than its smallest side (a push button, a key):
    ``relief`` is a :class:`~qdtraj_maniskill.tasks.part_relief.PartRelief` or None."""
    return relief is not None and relief.is_press


def classify(result) -> list[str]:
    """One :data:`OUTCOMES` name per row of an ``EvaluationResult``."""
    names = []
    for i in range(len(result)):
        if not bool(result.ik_success[i]):
            names.append("unreachable")
        elif bool(result.start_collision[i]):
            names.append("start_collision")
        elif not bool(result.grasp_success[i]):
            names.append("no_grasp")
        elif float(result.fitness[i]) <= 0.0:
            names.append("grasp_fitness_0")
        elif float(result.fitness[i]) < SUCCESS_THRESHOLD:
            names.append("partial")
        else:
            names.append("success")
    return names


def _finer_collision(collision: str) -> str:
    """The next finer collision geometry than the task's ``collision`` mode, as a remedy."""
    if collision == "hull":
        return (
            "collision: coacd_overlap (decompose the body pieces around the part; what collision: auto picks when a "
            "hull swallows it) or coacd"
        )
    if collision in ("coacd_overlap", "coacd_moving_link"):
        return f"collision: coacd (every mesh decomposed; the task has {collision})"
    return (
        "a finer decomposition than CoACD's default concavity threshold (the task's parts still cover the moving part)"
    )


def _is_hand(link: str) -> bool:
    name = link.lower()
    return any(word in name for word in HAND_LINKS)


def contact_kinds(pairs, moving_part: tuple[str, ...] = ()) -> set[str]:
    """The kinds of one start's contacts (``"robot link <-> other"`` pairs): ``arm_on_part`` (an
    arm link on the moving part), ``arm_on_object`` (an arm link on another link),
    ``hand_on_part`` / ``hand_on_object`` (the gripper), ``ground`` (any robot link on the ground)."""
    kinds = set()
    for pair in pairs:
        robot_link, _, other = pair.partition(" <-> ")
        if other.endswith("ground"):
            kinds.add("ground")
        elif _is_hand(robot_link):
            kinds.add("hand_on_part" if other in moving_part else "hand_on_object")
        else:
            kinds.add("arm_on_part" if other in moving_part else "arm_on_object")
    return kinds


def _placement_remedy(d: Diagnosis) -> str:
    if d.robot_placement == "auto":
        return (
            "the base already stands where robot_pose: auto puts it: another pedestal (robot_base_height), "
            "or a shorter travel"
        )
    return (
        "leave robot_pose out (robot_pose: auto places the base clear of the sweep, within reach over the whole motion)"
    )


def verdict(d: Diagnosis, *, close_steps: int = 4) -> tuple[str, str]:
    """``(cause, line)``: the most likely reason the task yields no (or few) successes, and the remedy."""
    o = d.outcomes
    grasps = o["grasp_fitness_0"] + o["partial"] + o["success"]
    blockers = ", ".join(list(d.free_motion_contacts)[:2]) or "no contact: the drive or a joint limit"
    if d.free_motion < BLOCKED_FRACTION:
        return "joint_blocked", (
            f"joint blocked: the object drive alone moves it {100 * d.free_motion:.0f}% of the way (touching: "
            f"{blockers}); "
            "remedy: hold the blocking joints elsewhere (hold:), another s_init/s_target, or lighter parts (mass_cap)"
        )
    if d.free_motion < SUCCESS_THRESHOLD:
        return "joint_blocked_partway", (
            f"joint stops at {100 * d.free_motion:.0f}% of the travel under the drive alone (touching: {blockers}), "
            f"below the {100 * SUCCESS_THRESHOLD:.0f}% a success needs; remedy: a nearer s_target or free the blocking "
            "part (hold:)"
        )
    searched = d.search or {}
    if o["success"] > 0 and searched.get("successes", 1) == 0:
        return "search_missed", (
            f"the search found no success in {searched.get('evaluations', '?')} evaluations "
            f"({searched.get('grasps', 0)} grasping cells), "
            f"yet {o['success']} of {d.evaluations} random evaluations succeed: the task is feasible; "
            "remedy: more generations or a larger batch, or --sampler surface"
        )
    if o["success"] > 0:
        return "ok", f"ok: {o['success']} of {d.evaluations} random evaluations succeed; the search will find more"
    split = d.start_contact_kinds
    probed = max(d.start_contacts_probed, 1)
    if grasps == 0 and d.relief is not None and _least_relief(d.relief) < PINCH_RELIEF:
        protrusion, least = d.relief["protrusion"], _least_relief(d.relief)
        shape = (
            f"lies {_mm(-protrusion)} below the body's surface around it (recessed)"
            if protrusion <= 0
            else f"stands only {_mm(protrusion)} proud of the body around it, {_mm(least)} once pressed "
            f"{100 * SUCCESS_THRESHOLD:.0f}% of its {_mm(d.relief['inward_stroke'])} stroke"
        )
        if d.interaction == "press" and (d.press_face_covered or 0.0) >= COVERED_FACE:
            return "press_face_covered", (
                f"pressed, not pinched, but covered: the moving link {shape}, and the body's collision shapes cover "
                f"{100 * d.press_face_covered:.0f}% of its face a millimetre in front of it (a hull or a decomposition "
                f"that fills the part's recess), so no press reaches it; remedy: {_finer_collision(d.collision)}"
            )
        if d.interaction == "press" and d.press_candidates == 0:
            return "press_no_room", (
                f"pressed, not pinched, but no room: the moving link {shape}, and no start pose facing it along its "
                "axis leaves room for the closed fingers, the hand and the wrist (the body stands in the way of a "
                "straight push); remedy: another robot or a task whose part faces open space"
            )
        if d.interaction == "press":
            return "press_no_contact", (
                f"pressed, not pinched: the moving link {shape}, so the closed gripper pushes it (interaction: press), "
                f"yet no press of {d.evaluations} random evaluations touched it in time; remedy: more budget, or "
                "robot_pose: auto if the reach is low"
            )
        return "too_shallow_to_pinch", (
            f"too shallow to pinch: the moving link {shape}; two fingers need about {_mm(PINCH_RELIEF)} of side to "
            "hold (their tips slide over the part or meet the body); remedy: interaction: press (the closed gripper "
            "pushes the part; what a task without an interaction gets unless --remedies off)"
        )
    if d.base_in_sweep:
        return "base_in_sweep", (
            f"placement: the robot base stands within {100 * BASE_CLEARANCE:.0f} cm of the volume the moving part "
            "sweeps from s_init to s_target "
            f"({100 * d.start_collision_share:.0f}% of the reachable starts touch the object); "
            f"remedy: {_placement_remedy(d)}"
        )
    if d.reach < LOW_REACH:
        if d.robot_placement == "auto":
            remedy = (
                "the base already stands where robot_pose: auto puts it, so the part is larger than one base reaches: "
                "another pedestal (robot_base_height, or the object's pedestal_height), or a task whose part stays "
                "within reach"
            )
        else:
            remedy = (
                "place the robot from the geometry (leave robot_pose out, or robot_pose: auto) "
                "or set the object's pedestal_height"
            )
        return "out_of_reach", (
            f"out of reach: the arm reaches only {100 * d.reach:.0f}% of the region samples (60-80% when well placed); "
            f"remedy: {remedy}"
        )
    if grasps == 0 and d.overlap >= SWALLOWED_FRACTION:
        inside = next(iter(d.overlap_by_link), "the body")
        return "hull_swallows_part", (
            f"the moving link lies {100 * d.overlap:.0f}% inside the collision hull of {inside}, so no finger reaches "
            "it; "
            f"remedy: {_finer_collision(d.collision)}"
        )
    if grasps > 0 and o["partial"] == 0:
        early = sum(c for s, c in d.detach_steps.items() if s <= close_steps + 1)
        collision = ", or collision: coacd for the moving link" if d.overlap > 0 else ""
        if early >= 0.5 * grasps:
            return "lost_at_first_move", (
                f"{grasps} grasps, all fitness 0, {early} lost at the first moving step: the part slips out of the "
                "fingers as it starts (a flush or thin part); remedy: start further from the closed "
                f"end (s_init){collision}"
            )
        return "zero_fitness_grasps", (
            f"{grasps} grasps, all fitness 0: the fingers touch the part but do not move with it; "
            f"remedy: more budget{collision}"
        )
    if grasps > 0:
        head = f"{o['partial']} partial grasps (best fitness {d.best_fitness:.2f}), no success yet"
        held = f"it held the part for {100 * d.best_fitness:.0f}% of the travel"
        if d.release_arm_pushes:
            return "partial_arm_push", (
                f"{head}; the best one stops counting where the part pushes the arm's own links "
                f"({', '.join(list(d.release_arm_pushes)[:2])}): the motion swings the part into the arm, and "
                f"only the travel the grasp carries counts ({held}); remedy: a robot_pose on the side the part "
                "moves away from (for a door: beside its hinge, on the side its outer face turns to)"
            )
        if d.release_joint_limits:
            return "partial_joint_limit", (
                f"{head}; the best one lets go with an arm joint at its limit "
                f"({', '.join(d.release_joint_limits[:2])}): the motion "
                f"carries the arm past its range ({held}); remedy: {_placement_remedy(d)}, or a nearer s_target"
            )
        if d.release_reach_lost_at is not None and d.release_reach_lost_at <= d.best_fitness + REACH_LOST_SLACK:
            return "partial_end_of_reach", (
                f"{head}; the best one lets go at the end of the arm's reach: its grasp, carried "
                "along the motion, has no IK "
                f"solution past {100 * d.release_reach_lost_at:.0f}% of the travel; remedy: "
                f"{_placement_remedy(d)}, or a nearer s_target"
            )
        if d.release_self_contacts:
            return "partial_self_collision", (
                f"{head}; the best one lets go as the arm folds onto itself "
                f"({', '.join(list(d.release_self_contacts)[:2])}); "
                f"remedy: {_placement_remedy(d)}, or a nearer s_target ({held})"
            )
        pressed = ", ".join(list(d.release_contacts)[:2])
        if pressed:
            return "partial_only", (
                f"{head}; the best one lets go after pressing on the object's other links "
                f"({pressed}): the part carries the "
                f"gripper into them; remedy: a nearer s_target ({held}), or more generations for a "
                "grasp that stays clear of them"
            )
        return "partial_only", f"{head}: the search should climb from them; remedy: more generations"
    if d.start_collision_share > 0.95:
        small = max(d.moving_link_size) < SMALL_PART
        note = (
            f"; a part this small ({100 * max(d.moving_link_size):.1f} cm) and this close to the body may admit no "
            "two-finger grasp "
            "at all (a push button): the evaluation holds a grasped part, it does not press one"
            if small
            else ""
        )
        head = f"{100 * d.start_collision_share:.0f}% of the reachable starts touch the object"
        if split.get("arm_on_part", 0) >= 0.5 * probed:
            return "arm_in_sweep", (
                f"{head}, the arm itself on the moving part in {split['arm_on_part']} of "
                f"{d.start_contacts_probed} probed: "
                f"the arm stands in the part's way; remedy: {_placement_remedy(d)}"
            )
        if split.get("ground", 0) >= 0.5 * probed:
            return "ground_contact", (
                f"{head}, the robot on the ground in {split['ground']} of {d.start_contacts_probed} "
                "probed: the part is too low for "
                "the arm; remedy: a pedestal (the object's pedestal_height, or robot_base_height)"
            )
        if d.overlap > 0:
            return "start_collisions", (
                f"{head}: the part is crowded by the body; remedy: {_finer_collision(d.collision)}, "
                "or a task state with the part "
                f"further out (s_init){note}"
            )
        return "start_collisions", (
            f"{head} (no hull swallows the part: overlap 0%): the gripper meets the body around the part; "
            f"remedy: a task state with the part further out (s_init){note}"
        )
    part, region = 100 * max(d.moving_link_size), 100 * max(d.region_size)
    target = "a small target" if part < 0.5 * region else "few start poses pinch the part (an edge or a handle)"
    sampler = ", --sampler surface (starts that straddle the part's thin edges)" if d.sampler == "uniform" else ""
    return "no_grasp", (
        f"no grasp in {d.evaluations} random evaluations (moving link {part:.0f} cm in a {region:.0f} cm region): "
        f"{target}; "
        f"remedy: more budget{sampler}, or robot_pose: auto if the reach is low"
    )


def robot_placement(task) -> str:
    """``auto`` when the loader placed ``task``'s robot base from the geometry (``robot_pose`` among
    its ``remedies``: ``robot_pose: auto``, or no pose given), else ``given``."""
    return "auto" if "robot_pose" in dict(task.remedies) else "given"


def _assess_placement(task, robot: str):
    """The placement model's view of the task's base for ``robot``'s reach
    (:func:`~qdtraj_maniskill.tasks.robot_placement.assess_base`); None where it cannot read the geometry."""
    from qdtraj_maniskill.partnet import URDFError, describe_object
    from qdtraj_maniskill.tasks.robot_placement import ObjectMotion, assess_base, reach_of

    motion = ObjectMotion(
        describe_object(task.urdf_path),
        task.scale,
        task.object_pose,
        task.joint,
        task.s_init,
        task.s_target,
        dict(task.hold),
    )
    try:
        return assess_base(motion, task.robot_pose, reach_of(robot))
    except (URDFError, ValueError):
        return None


def _make_env(task, robot: str | None):
    import gymnasium as gym

    import qdtraj_maniskill  # noqa: F401  (registers the env)

    return gym.make(
        "ArticulationActivation-v0",
        task=task,
        robot_uids=robot,
        sim_backend="physx_cpu",
        render_backend="none",
        obs_mode="none",
    ).unwrapped


def diagnose_task(
    task,
    *,
    robot: str | None = None,
    partnet_dir: str | None = None,
    evaluations: int = DEFAULT_EVALUATIONS,
    seed: int = 0,
    picture: str | Path | None = None,
    genotype_sampler=None,
    sampler: str = DEFAULT_SAMPLER,
    enough_successes: int | None = DEFAULT_INSPECT_ENOUGH_SUCCESSES,
    remedies: bool = True,
    search: dict | None = None,
    num_workers: int | None = 0,
    warm_workers: list | None = None,
) -> Diagnosis:
    """Diagnoses one task (module docstring); no search.

    Args:
        task: a task reference, inline dict or ``ActivationTask``.
        robot: the robot uid; ``None`` takes the task's.
        partnet_dir: the PartNet-Mobility folder for a task on a PartNet object.
        evaluations: random evaluations at most, ``>= 1``.
        seed: seeds the random start poses and every evaluation.
        picture: write :func:`~qdtraj_maniskill.uses.diagnosis_picture.plot_diagnosis`'s figure there
            (a ``.png``); None: no picture.
        genotype_sampler: ``(env, n, generator) -> [n, 7]`` start poses; ``None``: drawn by
            ``sampler``, as a search's random half.
        sampler: one of :data:`~qdtraj_maniskill.qd.initialisation.SAMPLERS` (``RunConfig.sampler``):
            ``uniform`` in the search region with orientations uniform on SO(3), or ``surface``
            (:class:`~qdtraj_maniskill.qd.surface_sampling.SurfaceSampler` on the env's
            ``grasp_candidates()``, ``uniform`` when there are none).
        enough_successes: after the first ``FIRST_ROUND`` evaluations, stop at the one that brings
            the successes to this many (the first evaluations are the same either way);
            ``None`` or ``0``: run all ``evaluations``.
        remedies: the task loads with the loader's own choices (``RunConfig.remedies``).
        search: a run's final counts (``evaluations``, ``grasps``, ``successes``): the verdict
            then speaks of what the search found.
        num_workers: worker processes that take the last random evaluations while this process
            evaluates the first ones (:func:`_random_evaluations`); ``0``: this process alone (the
            default here, for callers that run diagnoses side by side; ``qdtraj inspect`` takes
            ``None``); ``None``: one fewer than the cores. The diagnosis is the same either way.
        warm_workers: those workers, started by the caller before it imported the simulator
            (:func:`~qdtraj_maniskill.evaluation.warm_workers.start_warm_workers`, as ``qdtraj
            inspect`` does); they replace ``num_workers``, and the diagnosis ends them.

    Returns:
        The :class:`Diagnosis`.

    Raises:
        TaskError, URDFError: the task does not load (the errors ``qdtraj run`` gives).
        ValueError: ``evaluations < 1``, ``enough_successes < 0`` or ``num_workers < 0``.
        QDInputError: an unknown ``sampler``.
    """
    from qdtraj_maniskill.core.genotypes import as_genotype_tensor, validate_genotypes
    from qdtraj_maniskill.evaluation.warm_workers import (
        start_warm_workers,
        stop_warm_workers,
        workers_beside_this_process,
    )
    from qdtraj_maniskill.qd.initialisation import check_sampler
    from qdtraj_maniskill.tasks import load_task
    from qdtraj_maniskill.tasks.part_relief import part_relief

    started = time.perf_counter()
    try:
        if int(evaluations) < 1:
            raise ValueError(f"evaluations must be >= 1, got {evaluations}")
        if enough_successes is not None and int(enough_successes) < 0:
            raise ValueError(f"enough_successes must be >= 0, got {enough_successes}")
        check_sampler(sampler)
        if warm_workers is None:  # they import the simulator while this process loads the task
            warm_workers = start_warm_workers(workers_beside_this_process(num_workers))
        task = load_task(task, partnet_dir=partnet_dir, remedies=remedies, robot=robot)
        workers = _start_workers(task, robot, seed, warm_workers)
    except BaseException:
        stop_warm_workers(warm_workers or [])
        raise
    try:
        # The simulator's modules (seconds to import) load once the workers are on their way.
        from qdtraj_maniskill.envs.link_geometry import link_shape_points
        from qdtraj_maniskill.envs.probes import (
            free_motion,
            grasp_release,
            hull_overlap,
            object_shapes,
            reach_along_motion,
            start_contacts,
        )

        placement = _assess_placement(task, robot or task.robot)
        relief = part_relief(task)
        early = _hand_the_last_rows(workers, evaluations, seed, sampler) if genotype_sampler is None else None
        env = _make_env(task, robot)
    except BaseException:
        _close_workers(workers)
        raise
    interaction = env.interaction.name
    covered = env.press_face_covered() if env.interaction.presses else None
    pressable = len(torch.unique(env.grasp_candidates(), dim=0)) if env.interaction.presses else None
    try:
        env.reset(seed=seed)
        motion = free_motion(env)
        shapes_init = object_shapes(env, task.s_init)
        moving_part = [link.name for link in env.moving_part]
        overlap = hull_overlap(shapes_init, moving_part)
        low, high = env.search_region()
        moving = np.concatenate([points for link in moving_part for points in shapes_init.get(link, [])])
        handed = None
        if early is not None:
            genotypes, sampler, handed = early
        elif genotype_sampler is None:
            candidates = env.grasp_candidates() if sampler == "surface" else None
            genotypes, sampler = _draw_genotypes(low, high, candidates, evaluations, seed)
        else:
            genotypes = genotype_sampler(env, int(evaluations), torch.Generator().manual_seed(seed))
        # The evaluations' own genotypes, as a run's Evaluator hands them to its env; the probes
        # below evaluate again what they say (an env normalises the quaternions it is handed once
        # more: a unit quaternion may move by an ulp, core.genotypes.unit_quaternions).
        checked = validate_genotypes(as_genotype_tensor(genotypes, name="genotypes"))
        results = _random_evaluations(env, workers, genotypes, checked, seed, enough_successes, handed)
        successes = sum(bool(r.success[0]) for r in results)
        names = sum((classify(r) for r in results), [])
        partial = [i for i, name in enumerate(names) if name == "partial"]
        release, lost_at = None, None
        if partial and successes == 0:
            best = max(partial, key=lambda i: float(results[i].fitness[0]))
            release = grasp_release(env, checked[best], seed=seed)
            if hasattr(env.robot_setup, "ik_solver"):
                lost = reach_along_motion(env, checked[best : best + 1], count=REACH_POSITIONS).lost_at()[0]
                lost_at = None if np.isnan(lost) else float(lost)
        collided = [i for i, name in enumerate(names) if name == "start_collision"][:START_PROBES]
        contact_counts, kind_counts = collections.Counter(), collections.Counter()
        for i in collided:
            pairs = set(start_contacts(env, checked[i], seed=seed))
            contact_counts.update(pairs)
            kind_counts.update(contact_kinds(pairs, tuple(moving_part)))
        arm_shapes = None
        if picture is not None:
            reached = [i for i, name in enumerate(names) if name not in ("unreachable",)]
            if reached:  # the arm at a sample start: the first reachable one, as the reset placed it
                env.reset(seed=seed, options={"genotypes": checked[reached[0] : reached[0] + 1]})
                arm_shapes = link_shape_points(env.agent.robot.get_links(), _identity_pose())
            sweep_shapes = [object_shapes(env, float(v)) for v in np.linspace(task.s_init, task.s_target, 5)[1:-1]]
        shapes_target = object_shapes(env, task.s_target) if picture is not None else None
        robot_uid = env.agent.uid
        close_steps = env.schedule.close_steps
    finally:
        env.close()
        _close_workers(workers)
    outcomes = {name: names.count(name) for name in OUTCOMES}
    detach = collections.Counter(
        int(r.detach_step[0]) for r, n in zip(results, names) if n in ("grasp_fitness_0", "partial", "success")
    )
    reached = [n for n in names if n != "unreachable"]
    diagnosis = Diagnosis(
        task=task.ref,
        robot=robot_uid,
        evaluations=len(names),
        outcomes=outcomes,
        detach_steps=dict(sorted(detach.items())),
        best_fitness=max(float(r.fitness[0]) for r in results),
        reach=len(reached) / len(names),
        start_collision_share=(reached.count("start_collision") / len(reached)) if reached else 0.0,
        free_motion=motion.fraction,
        free_motion_contacts={
            f"{a} <-> {b}": v for (a, b), v in sorted(motion.contacts.items(), key=lambda kv: -kv[1])
        },
        overlap=overlap.inside_fraction,
        overlap_by_link=overlap.by_link,
        region_size=tuple(float(v) for v in (high - low)),
        moving_link_size=tuple(float(v) for v in moving.max(axis=0) - moving.min(axis=0)),
        sampler=sampler if genotype_sampler is None else "custom",
        collision=task.collision,
        robot_placement=robot_placement(task),
        evaluations_asked=len(genotypes),
        release_contacts=release.contacts if release is not None else {},
        robot_pose=tuple(task.robot_pose),
        placement_note=dict(task.remedies).get("robot_pose", ""),
        held_reach=placement.held_reach if placement is not None else None,
        base_in_sweep=placement.base_in_sweep if placement is not None else False,
        start_contacts=dict(contact_counts.most_common()),
        start_contacts_probed=len(collided),
        start_contact_kinds=dict(kind_counts),
        release_self_contacts=release.self_contacts if release is not None else {},
        release_joint_limits=release.joint_limits if release is not None else (),
        release_reach_lost_at=lost_at,
        release_arm_pushes=release.arm_pushes if release is not None else {},
        search=dict(search) if search is not None else None,
        relief=(
            {"protrusion": relief.protrusion, "inward_stroke": relief.inward_stroke, "footprint": relief.footprint}
            if is_press(relief)
            else None
        ),
        interaction=interaction,
        interaction_note=dict(task.remedies).get("interaction", ""),
        press_face_covered=covered,
        press_candidates=pressable,
    )
    cause, line = verdict(diagnosis, close_steps=close_steps)
    figure_path = None
    if picture is not None:
        figure_path = str(
            plot_diagnosis(
                task,
                shapes_init,
                shapes_target,
                (low.numpy(), high.numpy()),
                picture,
                title=f"{task.ref}: {cause}",
                moving_part=moving_part,
                arm_shapes=arm_shapes,
                sweep_shapes=sweep_shapes,
            )
        )
    return _replace(diagnosis, cause=cause, verdict=line, seconds=time.perf_counter() - started, picture=figure_path)


def _start_workers(task, robot: str | None, seed: int, warm_workers: list):
    """The :class:`~qdtraj_maniskill.evaluation.evaluator.Evaluator` whose workers (``warm_workers``,
    handed the task) take the last random evaluations, building their envs while this process
    builds its own; None without workers: this process evaluates them all."""
    from qdtraj_maniskill.evaluation.evaluator import Evaluator
    from qdtraj_maniskill.runs.fingerprint import evaluated_interaction

    if not warm_workers:
        return None
    interaction = evaluated_interaction(task, "adaptive")  # what this process's env evaluates with
    return Evaluator(
        task, robot=robot, seed=seed, interaction=interaction, background_start=True, warm_workers=warm_workers
    )


def _close_workers(workers) -> None:
    if workers is not None:
        workers.close(wait=False)  # their envs hold nothing the diagnosis needs


def _draw_genotypes(low, high, candidates, evaluations: int, seed: int) -> tuple[torch.Tensor, str]:
    """The random evaluations' start poses, drawn as a search's random half, and the sampler that
    drew them: the surface sampler on ``candidates``, uniform where there are none."""
    from qdtraj_maniskill.qd.initialisation import initial_population
    from qdtraj_maniskill.qd.surface_sampling import SurfaceSampler

    generator = torch.Generator().manual_seed(seed)
    if candidates is not None and len(candidates):
        surface = SurfaceSampler(candidates=candidates, low=low, high=high)
        return surface.sample(int(evaluations), generator=generator), "surface"
    return initial_population(int(evaluations), low=low, high=high, generator=generator), "uniform"


def _hand_the_last_rows(workers, evaluations: int, seed: int, sampler: str):
    """``(genotypes, sampler, handed)``: the start poses drawn from the workers' env (its region
    and candidates are this process's env's), and the last rows handed to the workers at once,
    so that they evaluate while this process builds its own env; None without workers."""
    if workers is None:
        return None
    low, high = workers.search_region()
    candidates = workers.grasp_candidates() if sampler == "surface" else None
    genotypes, sampler = _draw_genotypes(low, high, candidates, evaluations, seed)
    handed = _rows_for_workers(workers, 0, len(genotypes))
    if handed:
        workers.submit(genotypes[handed])
    return genotypes, sampler, handed or None


def _rows_for_workers(workers, front: int, back: int) -> slice | bool:
    """The workers' next rows, the last ones before ``back``: ``WORKER_CHUNK`` per worker, at
    most half of the rows from ``front`` on (near the end this process does not wait long for
    theirs); False when none are left to hand them."""
    size = min(WORKER_CHUNK * workers.num_workers, (back - front) // 2)
    return slice(back - size, back) if size > 0 else False


def _random_evaluations(
    env, workers, genotypes, checked, seed: int, enough_successes: int | None, handed: slice | None = None
) -> list:
    """One result per evaluation of ``genotypes``, in order: the first ``FIRST_ROUND``, then up to
    the one that brings the successes to ``enough_successes``.

    This process evaluates ``checked`` (``genotypes`` validated, what the Evaluator hands its
    envs) from the first row on, one at a time. The workers, once their envs are built (or
    ``handed`` their first rows already), take rows from the last ones backwards
    (:func:`_rows_for_workers`) while this process goes on; it stops where it meets their rows,
    or at the row that brings enough successes (their rows are then dropped). Every evaluation
    starts in a fresh PhysX system, so the list is the one this process's env alone gives.
    """
    from qdtraj_maniskill.evaluation.one_env import evaluate_rows

    results: list = [None] * len(genotypes)
    # This process takes row `front`, the workers took rows >= back; `handed`: the rows they
    # evaluate now (given already, or None), False once none are left to hand them.
    front, back, successes = 0, handed.start if handed else len(genotypes), 0
    while front < back:
        if workers is not None and handed is not False:
            if workers.collected_ready() if handed else workers.workers_ready():
                if handed:
                    results[handed] = _rows_of(workers.collect())
                handed = _rows_for_workers(workers, front, back)
                if handed:
                    workers.submit(genotypes[handed])
                    back = handed.start
        results[front] = evaluate_rows(env, checked[front : front + 1], seed)
        successes += bool(results[front].success[0])
        front += 1
        if _enough(successes, front, enough_successes):
            return results[:front]
    if handed:
        results[handed] = _rows_of(workers.collect())
    return _until_enough(results, enough_successes)


def _enough(successes: int, evaluations: int, enough_successes: int | None) -> bool:
    """The diagnosis may stop: past the first ``FIRST_ROUND`` with ``enough_successes``."""
    return bool(enough_successes) and successes >= enough_successes and evaluations >= FIRST_ROUND


def _rows_of(result) -> list:
    return [result.index(slice(row, row + 1)) for row in range(result.fitness.shape[0])]


def _until_enough(results: list, enough_successes: int | None) -> list:
    """``results`` up to the one that brings the successes to ``enough_successes``, past the
    first ``FIRST_ROUND``; all of them when that never happens."""
    successes = 0
    for count, result in enumerate(results, start=1):
        successes += bool(result.success[0])
        if _enough(successes, count, enough_successes):
            return results[:count]
    return results


def _identity_pose():
    from mani_skill.utils.structs.pose import Pose

    return Pose.create_from_pq(p=torch.zeros(1, 3), q=torch.tensor([[1.0, 0.0, 0.0, 0.0]]))


def _replace(d: Diagnosis, **changes) -> Diagnosis:
    from dataclasses import replace

    return replace(d, **changes)


def check_joint_moves(task, *, robot: str | None = None, partnet_dir: str | None = None) -> float:
    """The free-motion fraction of the task's joint; raises when the drive cannot move it at all.

    ``qdtraj run`` calls this before any search: with the joint blocked every evaluation scores 0.

    Returns:
        The fraction of the travel the drive alone reaches.

    Raises:
        JointBlockedError: below :data:`BLOCKED_FRACTION`, naming what touches.
    """
    from qdtraj_maniskill.envs.probes import free_motion
    from qdtraj_maniskill.tasks import load_task

    task = load_task(task, partnet_dir=partnet_dir, robot=robot)
    env = _make_env(task, robot)
    try:
        env.reset(seed=0)
        motion = free_motion(env)
    finally:
        env.close()
    if motion.fraction < BLOCKED_FRACTION:
        touching = (
            ", ".join(f"{a} <-> {b}" for a, b in motion.contacts) or "nothing (the drive or a joint limit holds it)"
        )
        raise JointBlockedError(
            f"{task.ref}: the object drive alone moves joint '{task.joint}' only {100 * motion.fraction:.1f}% of the "
            "way from "
            f"s_init to s_target (touching: {touching}); no search can succeed. Check s_init/s_target and the held "
            "joints (hold:)."
        )
    return motion.fraction
