"""The page of one run on a viser server: the scene of :mod:`.scene`, a panel, and the playback.

The panel (viser GUI elements, so a script or a test sets their state from Python as a user does
in the browser):

* **Starts**: a fitness filter (``min fitness``), whether grasps without success and starts
  without a grasp are shown, the 30 best TCP paths, and the count shown;
* **Trajectory**: the elite to play (a list of the best and of the most spread successful ones;
  a click in the scene picks the shown start nearest the pointer), ``play``, ``step back`` /
  ``step``, the control ``step`` slider, the ``speed``, and the elite's numbers (fitness, cell,
  generation found, detach step, replay results where ``qdtraj replay`` logged them);
* **Grasp families**: their table (:mod:`.families`), boxes around them in the scene, and a
  filter showing one family's starts.

Playback runs at the control rate, :data:`CONTROL_RATE_HZ` steps per second at speed 1: a
thread advances the step slider, whose update moves the robot's links and the moving part.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np
import viser

from .families import MIN_FAMILY_CELLS
from .scene import (
    BODY_COLOUR,
    GRASP,
    GRASP_COLOUR,
    MOVING_PART_COLOUR,
    NO_GRASP,
    NO_GRASP_COLOUR,
    SUCCESS,
    ViewScene,
    fitness_colours,
    pose_matrices,
    wxyz_position,
)

CONTROL_RATE_HZ = 20
"""ArticulationActivation-v0's control frequency: one recorded step per 1/20 s."""
SPEEDS = {"0.25x": 0.25, "0.5x": 0.5, "1x": 1.0, "2x": 2.0, "4x": 4.0}
POINT_SIZE = 0.008
"""Metres: a start's dot, a little under a 1 cm cell."""
NUM_BEST_PATHS = 30
PATH_COLOUR = (20, 200, 255)
REPLAY_COLOUR = (255, 140, 0)
FAMILY_COLOUR = (40, 40, 40)
CAMERA_DIRECTION = (-0.6, -1.2, 0.8)
CAMERA_DISTANCE = 0.9
"""The first view's eye: this many scene sizes from the scene's centre along CAMERA_DIRECTION,
from the robot's left (objects face the robot, which looks along +x) and above, so the arm does
not stand between the eye and the object."""
GHOST_OPACITY = 0.25
AMBIENT_LIGHT = 0.9
"""Ambient light over viser's default lights (which light surfaces facing up only)."""
ALL_FAMILIES = "all"


def _rgb(colour) -> str:
    return "#%02x%02x%02x" % tuple(int(c) for c in colour)


class RunPage:
    """One run's scene and panel on ``server`` (module docstring).

    Args:
        server: the viser server (its scene and GUI are this page's until :meth:`close`).
        scene: the run's scene data.
        back: shown as a "back to the suite" button when given; called on click.
        playback_thread: advance the playback in a thread at the control rate; ``False``: the
            caller calls :meth:`tick` itself (a script stepping through frames at its own pace).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        scene: ViewScene,
        *,
        back: Callable[[], None] | None = None,
        playback_thread: bool = True,
    ) -> None:
        self.server = server
        self.scene = scene
        self._lock = threading.RLock()
        self._frames = None
        self._advance = 0.0
        self.frame_times: deque[float] = deque(maxlen=400)
        """``time.perf_counter()`` of each step the playback showed (the measured playback rate)."""
        self._build_scene()
        self._build_panel(back)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._playback, name="qdtraj-view-playback", daemon=True)
        if playback_thread:
            self._thread.start()
        best = scene.best_rows(1)
        if len(best):
            self.select(int(best[0]))
        else:
            self._show_rest_robot()

    # ------------------------------------------------------------------ scene

    def _build_scene(self) -> None:
        server, scene = self.server, self.scene
        server.scene.set_up_direction("+z")
        low, high = scene.bounds()
        size = float(max(high - low))
        centre = (low + high) / 2
        floor = max(2.0, 3 * size)
        server.scene.add_grid(
            "/floor",
            width=floor,
            height=floor,
            cell_size=0.1,
            section_size=0.5,
            shadow_opacity=0.0,
            position=(float(centre[0]), float(centre[1]), 0.0),
        )
        # Plain lights, no shadows: the page stays light on a browser without a GPU.
        server.scene.configure_environment_map(hdri=None)
        server.scene.configure_default_lights(enabled=True, cast_shadow=False)
        server.scene.add_light_ambient("/ambient", intensity=AMBIENT_LIGHT)
        poses = scene.object.link_poses()
        self._object_nodes = {}
        for mesh in scene.object.meshes:
            wxyz, position = wxyz_position(poses[mesh.link])
            self._object_nodes[mesh.link] = server.scene.add_mesh_simple(
                f"/object/{mesh.link}",
                mesh.triangles.vertices,
                mesh.triangles.faces,
                color=mesh.colour,
                side="double",
                wxyz=wxyz,
                position=position,
                cast_shadow=False,
                receive_shadow=False,
            )
        # The moving part at s_init, drawn faintly while a path moves it away: the starts lie on it.
        self._ghosts = [
            server.scene.add_mesh_simple(
                f"/ghost/{mesh.link}",
                mesh.triangles.vertices,
                mesh.triangles.faces,
                color=mesh.colour,
                opacity=GHOST_OPACITY,
                side="double",
                wxyz=wxyz_position(poses[mesh.link])[0],
                position=wxyz_position(poses[mesh.link])[1],
                cast_shadow=False,
                receive_shadow=False,
                visible=False,
            )
            for mesh in scene.object.meshes
            if mesh.moving
        ]
        self._robot_nodes = {}
        robot = scene.robot
        if robot is not None:
            files: dict = {}
            for k, visual in enumerate(robot.visuals):
                if visual.link not in self._robot_nodes:
                    self._robot_nodes[visual.link] = server.scene.add_frame(
                        f"/robot/{visual.link}", show_axes=False, visible=False
                    )
                if visual.path not in files:
                    files[visual.path] = visual.glb_bytes()
                data = files[visual.path]
                wxyz, position = wxyz_position(visual.local)
                server.scene.add_glb(
                    f"/robot/{visual.link}/visual{k}",
                    data,
                    scale=visual.scale,
                    wxyz=wxyz,
                    position=position,
                    cast_shadow=False,
                    receive_shadow=False,
                )
        self._tcp = server.scene.add_frame("/tcp", axes_length=0.05, axes_radius=0.003, visible=robot is None)
        self._starts = server.scene.add_point_cloud(
            "/starts", np.zeros((1, 3), np.float32), (0, 0, 0), point_size=POINT_SIZE, point_shape="circle"
        )
        self._best_paths = None
        self._picked = server.scene.add_icosphere(
            "/picked", radius=0.012, color=(255, 255, 255), opacity=0.6, visible=False
        )
        self._path = None
        self._replay_path = None
        self._family_nodes = []
        root = scene.object.root
        wxyz, _ = wxyz_position(root)
        for k, family in enumerate(scene.families):
            low_f, high_f = np.asarray(family.low), np.asarray(family.high)
            centre_f = root[:3, :3] @ ((low_f + high_f) / 2) + root[:3, 3]
            dims = high_f - low_f + scene.archive.cell_size
            box = server.scene.add_box(
                f"/families/{k}",
                color=FAMILY_COLOUR,
                dimensions=tuple(dims),
                wireframe=True,
                wxyz=wxyz,
                position=centre_f,
            )
            top = centre_f + root[:3, :3] @ np.array([0.0, 0.0, dims[2] / 2 + 0.01])
            label = server.scene.add_label(
                f"/families/{k}/label", f"{k + 1}", position=top - centre_f, font_screen_scale=0.7
            )
            self._family_nodes.append((box, label))
        eye = centre + np.array(CAMERA_DIRECTION) * max(size, 0.3) * CAMERA_DISTANCE
        server.initial_camera.position = tuple(eye)
        server.initial_camera.look_at = tuple(centre)
        server.initial_camera.up = (0.0, 0.0, 1.0)
        for client in server.get_clients().values():
            client.camera.position, client.camera.look_at = tuple(eye), tuple(centre)

        @server.scene.on_click()
        def _(event) -> None:
            row = scene.nearest_to_ray(event.ray_origin, event.ray_direction, self._shown_mask())
            if row is not None:
                self.select(row)

        self._click_callback = _

    # ------------------------------------------------------------------ panel

    def _build_panel(self, back: Callable[[], None] | None) -> None:
        gui, scene, archive = self.server.gui, self.scene, self.scene.archive
        # A fixed side panel: the scene's view is the rest of the window, never under the panel.
        gui.configure_theme(control_width="medium", show_share_button=False)
        gui.main_panel.dock_right()
        counts = {kind: int((scene.kind == kind).sum()) for kind in (SUCCESS, GRASP, NO_GRASP)}
        task = scene.task
        if back is not None:
            self.back = gui.add_button("back to the suite")
            self.back.on_click(lambda _: back())
        config = scene.run.config
        gui.add_markdown(
            f"**{config.task}** ({config.robot}, {config.selection}, seed {config.seed})  \n"
            f"{len(archive):,} elites in {archive.num_cells:,} cells of {100 * archive.cell_size:g} cm: "
            f"{counts[SUCCESS]:,} successful trajectories (fitness >= {archive.threshold}), "
            f"{counts[GRASP]:,} grasps without success, {counts[NO_GRASP]:,} starts without a grasp."
        )
        ramp = ", ".join(_rgb(c) for c in fitness_colours(np.linspace(archive.threshold, 1.0, 5), archive.threshold))
        gui.add_html(
            "<div style='font-size:0.8em;line-height:1.6'>"
            "<span style='display:inline-block;width:60px;height:10px;"
            f"background:linear-gradient(to right,{ramp})'></span> "
            f"success, fitness {archive.threshold} to 1<br>"
            f"<span style='color:{_rgb(GRASP_COLOUR)}'>&#9679;</span> grasp, no success &nbsp; "
            f"<span style='color:{_rgb(NO_GRASP_COLOUR)}'>&#9679;</span> no grasp<br>"
            f"<span style='color:{_rgb(BODY_COLOUR)}'>&#9632;</span> object, "
            f"<span style='color:{_rgb(MOVING_PART_COLOUR)}'>&#9632;</span> "
            f"moving part ({task.moving_link}; faint: at s_init); "
            f"<span style='color:{_rgb(PATH_COLOUR)}'>&#9644;</span> TCP path</div>"
        )
        with gui.add_folder("Starts"):
            self.min_fitness = gui.add_slider("min fitness", min=0.0, max=1.0, step=0.01, initial_value=0.0)
            self.show_grasps = gui.add_checkbox("grasps, no success", initial_value=True)
            self.show_no_grasps = gui.add_checkbox("no grasp", initial_value=False)
            self.show_best_paths = gui.add_checkbox(f"{NUM_BEST_PATHS} best paths", initial_value=False)
            self.shown_count = gui.add_markdown("")
        with gui.add_folder("Trajectory"):
            self._choices = self._elite_choices()
            options = list(self._choices) or ["(no grasp in the archive)"]
            self.elite = gui.add_dropdown("elite", options=options, initial_value=options[0])
            self.play = gui.add_checkbox("play", initial_value=False)
            self.step_back = gui.add_button("step back")
            self.step_forward = gui.add_button("step")
            length = archive.trajectory.shape[1] if archive.trajectory is not None else 1
            self.step = gui.add_slider("step", min=0, max=max(length - 1, 1), step=1, initial_value=0)
            self.speed = gui.add_dropdown("speed", options=list(SPEEDS), initial_value="1x")
            self.numbers = gui.add_markdown("")
        with gui.add_folder("Grasp families"):
            self.family = gui.add_dropdown(
                "show",
                options=[ALL_FAMILIES] + [f"family {k + 1}" for k in range(len(scene.families))],
                initial_value=ALL_FAMILIES,
            )
            self.show_family_boxes = gui.add_checkbox("boxes", initial_value=True)
            gui.add_markdown(self._families_table())

        for handle in (self.min_fitness, self.show_grasps, self.show_no_grasps, self.family):
            handle.on_update(lambda _: self._update_starts())
        self.show_best_paths.on_update(lambda _: self._update_best_paths())
        self.show_family_boxes.on_update(lambda _: self._update_family_boxes())
        self.elite.on_update(lambda _: self._on_elite_choice())
        self.step.on_update(lambda _: self.show_step(int(self.step.value)))
        self.step_back.on_click(lambda _: self._nudge(-1))
        self.step_forward.on_click(lambda _: self._nudge(1))
        self._update_starts()

    def _elite_choices(self) -> dict[str, int]:
        scene = self.scene
        choices = {}
        for rank, row in enumerate(scene.best_rows(), start=1):
            choices[f"best {rank}: {self._describe(row)}"] = int(row)
        for rank, row in enumerate(scene.spread_rows(), start=1):
            if int(row) not in choices.values():
                choices[f"spread {rank}: {self._describe(row)}"] = int(row)
        return choices

    def _describe(self, row: int) -> str:
        archive = self.scene.archive
        cell = ",".join(str(int(v)) for v in archive.cell_index[row])
        return f"fitness {archive.fitness[row]:.3f}, cell ({cell})"

    def _families_table(self) -> str:
        grouping = self.scene.families
        families = grouping.families
        scattered = (
            f" {grouping.scattered_starts} more successful starts lie in {grouping.scattered_regions} smaller regions."
            if grouping.scattered_starts
            else ""
        )
        if not families:
            return f"No family: no region of {MIN_FAMILY_CELLS} successful cells.{scattered}"
        lines = [
            f"Regions of at least {MIN_FAMILY_CELLS} successful cells sharing faces, on one link (object frame): "
            f"{len(families)} families.{scattered}",
            "",
            "| # | link | starts | centre (m) | extent (cm) | fitness |",
            "|---:|:---|---:|:---|:---|:---|",
        ]
        for k, family in enumerate(families[:20]):
            centre = ", ".join(f"{v:.2f}" for v in family.centre)
            extent = " x ".join(f"{v:g}" for v in family.extent_cm)
            lines.append(
                f"| {k + 1} | {family.link} | {family.count} | {centre} | {extent} "
                f"| {family.fitness_min:.2f}-{family.fitness_max:.2f} |"
            )
        if len(families) > 20:
            lines.append(f"| | {len(families) - 20} smaller | {sum(f.count for f in families[20:])} | | | |")
        return "\n".join(lines)

    # ------------------------------------------------------------------ filters

    def _shown_mask(self) -> np.ndarray:
        mask = self.scene.shown(
            min_fitness=float(self.min_fitness.value),
            grasps=bool(self.show_grasps.value),
            no_grasps=bool(self.show_no_grasps.value),
        )
        if self.family.value != ALL_FAMILIES:
            mask &= self.scene.family_of == int(self.family.value.split()[-1]) - 1
        return mask

    def _update_starts(self) -> None:
        mask = self._shown_mask()
        points = self.scene.starts[mask].astype(np.float32)
        colours = self.scene.colours[mask]
        if len(points) == 0:
            points, colours = np.zeros((1, 3), np.float32), np.zeros((1, 3), np.uint8)
            self._starts.visible = False
        else:
            self._starts.visible = True
        with self.server.atomic():
            self._starts.points = points
            self._starts.colors = colours
        self.shown_count.content = f"{int(mask.sum()):,} of {len(mask):,} starts shown"

    def _update_best_paths(self) -> None:
        if self._best_paths is None and self.show_best_paths.value and self.scene.archive.trajectory is not None:
            segments, colours = [], []
            archive = self.scene.archive
            for row in self.scene.best_rows(NUM_BEST_PATHS):
                tcp = self.scene.frames(int(row)).tcp[:, :3, 3]
                segments.append(np.stack([tcp[:-1], tcp[1:]], axis=1))
                colour = (
                    fitness_colours(archive.fitness[[row]], archive.threshold)[0]
                    if archive.success[row]
                    else np.asarray(GRASP_COLOUR)
                )
                colours.append(np.broadcast_to(colour, (len(tcp) - 1, 2, 3)))
            if segments:
                self._best_paths = self.server.scene.add_line_segments(
                    "/best_paths",
                    np.concatenate(segments).astype(np.float32),
                    np.concatenate(colours).astype(np.uint8),
                    thickness=2.0,
                    thickness_units="screen",
                )
        if self._best_paths is not None:
            self._best_paths.visible = bool(self.show_best_paths.value)

    def _update_family_boxes(self) -> None:
        for box, label in self._family_nodes:
            box.visible = label.visible = bool(self.show_family_boxes.value)

    # ------------------------------------------------------------------ playback

    def _on_elite_choice(self) -> None:
        row = self._choices.get(self.elite.value)
        if row is not None and (self._frames is None or self._frames.row != row):
            self.select(row)

    def select(self, row: int) -> None:
        """Shows elite ``row``: its path, its numbers, the robot at its start (step 0)."""
        scene = self.scene
        with self._lock:
            frames = scene.frames(row)
            self._frames = frames
            self._advance = 0.0
            label = next((name for name, value in self._choices.items() if value == row), None)
            if label is None:
                label = f"picked: {self._describe(row)}"
                self._choices = {**self._choices, label: row}
                self.elite.options = list(self._choices)
            if self.elite.value != label:
                self.elite.value = label
            self._picked.position = tuple(scene.starts[row])
            self._picked.visible = True
            tcp = frames.tcp[:, :3, 3].astype(np.float32)
            segments = np.stack([tcp[:-1], tcp[1:]], axis=1) if len(tcp) > 1 else np.repeat(tcp[:, None], 2, axis=1)
            self._path = self.server.scene.add_line_segments(
                "/path", segments, PATH_COLOUR, thickness=4.0, thickness_units="screen"
            )
            replays = scene.run.replays_of(row)
            if replays:
                recorded = pose_matrices(np.nan_to_num(replays[0].trajectory.astype(np.float64)))
                replayed = (scene.object.root @ recorded)[:, :3, 3].astype(np.float32)
                self._replay_path = self.server.scene.add_line_segments(
                    "/replay_path",
                    np.stack([replayed[:-1], replayed[1:]], axis=1),
                    REPLAY_COLOUR,
                    thickness=2.0,
                    thickness_units="screen",
                )
            elif self._replay_path is not None:
                self._replay_path.visible = False
            for link, node in self._robot_nodes.items():
                node.visible = link in frames.robot
            self.step.max = max(len(frames) - 1, 1)
            if int(self.step.value) != 0:
                self.step.value = 0  # shows step 0 through the slider's callback
            else:
                self.show_step(0)

    def show_step(self, t: int) -> None:
        """Poses the robot, the TCP and the moving part at control step ``t`` of the selected elite."""
        with self._lock:
            frames = self._frames
            if frames is None:
                return
            t = int(min(max(t, 0), len(frames) - 1))
            with self.server.atomic():
                for link, poses in frames.robot.items():
                    node = self._robot_nodes[link]
                    node.wxyz, node.position = wxyz_position(poses[t])
                for link, poses in frames.moving_part.items():
                    node = self._object_nodes.get(link)
                    if node is not None:
                        node.wxyz, node.position = wxyz_position(poses[t])
                self._tcp.wxyz, self._tcp.position = wxyz_position(frames.tcp[t])
                for ghost in self._ghosts:
                    ghost.visible = t > 0
            self.frame_times.append(time.perf_counter())
            self.numbers.content = self._numbers(frames, t)

    def _numbers(self, frames, t: int) -> str:
        scene, archive, row = self.scene, self.scene.archive, frames.row
        task = scene.task
        unit = "m" if task.joint_type == "prismatic" else "rad"
        kind = "success" if archive.success[row] else "grasp, no success" if archive.grasp[row] else "no grasp"
        cell = ", ".join(str(int(v)) for v in archive.cell_index[row])
        found = f"found in generation {archive.generation[row]}"
        lines = [f"fitness **{archive.fitness[row]:.3f}** ({kind}), cell ({cell}), {found}"]
        detach = archive.extra.get("detach_step")
        if detach is not None:
            lines.append(f"contact until step {int(detach[row])} of {len(frames) - 1}")
        if frames.joint_pos is not None:
            lines.append(
                f"step {t} ({t / CONTROL_RATE_HZ:.2f} s): {task.joint} = {frames.joint_pos[t]:.3f} {unit} "
                f"(s_init {task.s_init:.3f}, s_target {task.s_target:.3f})"
            )
        else:
            lines.append(
                f"step {t} ({t / CONTROL_RATE_HZ:.2f} s); no joint path stored: the moving part stays at s_init"
            )
        for replay in scene.run.replays_of(row):
            outcome = ", success" if replay.fitness >= archive.threshold else ""
            lines.append(f"replay ({replay.variant}): fitness {replay.fitness:.3f}{outcome} (orange path)")
        family = int(scene.family_of[row])
        if family >= 0:
            lines.append(f"in family {family + 1} ({scene.families[family].link})")
        if not frames.whole_arm and scene.robot is not None:
            lines.append("the archive holds no joint path: the gripper alone follows the TCP")
        return "  \n".join(lines)

    def _nudge(self, delta: int) -> None:
        if self._frames is not None:
            self.play.value = False
            self.step.value = int(min(max(int(self.step.value) + delta, 0), len(self._frames) - 1))

    def tick(self) -> None:
        """One playback tick (1 / CONTROL_RATE_HZ s): advances ``speed`` steps, looping at the end."""
        frames = self._frames
        if frames is None or not self.play.value or len(frames) < 2:
            return
        self._advance += SPEEDS.get(self.speed.value, 1.0)
        steps, self._advance = int(self._advance), self._advance - int(self._advance)
        if steps:
            self.step.value = (int(self.step.value) + steps) % len(frames)

    def _playback(self) -> None:
        period = 1.0 / CONTROL_RATE_HZ
        deadline = time.perf_counter()
        while not self._stop.is_set():
            try:
                self.tick()
            except Exception:  # noqa: BLE001  (a closed page mid-tick: the loop ends with the page)
                if self._stop.is_set():
                    return
                raise
            deadline += period
            now = time.perf_counter()
            if deadline < now - period:
                deadline = now  # fell behind (a slow machine): no burst of catch-up steps
            self._stop.wait(max(0.0, deadline - now))

    def _show_rest_robot(self) -> None:
        """An arm (links outside its gripper) at its base in the rest configuration, when no elite
        grasped; a floating gripper has no place to stand without one."""
        robot = self.scene.robot
        if robot is None or {visual.link for visual in robot.visuals} <= robot.gripper_links:
            return
        poses = robot.link_poses(None)
        for link, node in self._robot_nodes.items():
            node.wxyz, node.position = wxyz_position(self.scene.robot_base @ poses[link])
            node.visible = True

    def playback_rate(self) -> float:
        """Steps per second over the last shown steps (``0`` with fewer than two)."""
        times = list(self.frame_times)
        return (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and times[-1] > times[0] else 0.0

    def close(self) -> None:
        """Stops the playback and clears the scene and panel."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.server.scene.remove_click_callback(self._click_callback)
        self.server.scene.reset()
        self.server.gui.reset()
