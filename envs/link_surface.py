"""Grasp candidates on a link's collision surface: open-gripper start poses that straddle it,
for the surface genotype sampler (:mod:`qdtraj_maniskill.qd.surface_sampling`); and, for the
``press`` interaction, closed-gripper poses that face the part's outer face (:func:`press_candidates`).

PhysX collides convex shapes (boxes, convex meshes, primitives), so the surface of a link is the
union of its shapes' convex hulls. Points are drawn on the hull faces by area (for a part of
several links, half of them in equal shares per link); where the link is
thin enough along the normal for the open fingers, a pose with the fingers closing along the
normal and the approach across it is kept if no part of the gripper starts inside a shape of
the object (:func:`grasp_candidates`). The geometry is read once, at the task's ``s_init`` with
the other joints at their held values: the pose a search starts from.
"""

from __future__ import annotations

import numpy as np
from sapien import physx
from scipy.spatial import ConvexHull, QhullError

from .link_geometry import shape_points

GRASP_CANDIDATES = 2048
"""Start poses in a link's candidate set (a search's fresh genotypes are drawn from them)."""
INSIDE_TOLERANCE = 1e-4
"""Metres: a point counts as inside a convex shape when it is at least this deep."""
PRIMITIVE_SEGMENTS = 24
"""Points around a sphere's, capsule's or cylinder's circle when its surface is sampled."""
PLANES_PER_BATCH = 8
"""Facet planes :meth:`ConvexSet.inside` tests at once before dropping the points outside them."""


def surface_shape_points(shape: physx.PhysxCollisionShape) -> np.ndarray:
    """``[K, 3]`` points, in the shape's frame, whose convex hull is ``shape`` (primitives
    approximated by ``PRIMITIVE_SEGMENTS``-gons; :func:`~.link_geometry.shape_points` keeps only
    their bounding boxes)."""
    angles = np.linspace(0.0, 2 * np.pi, PRIMITIVE_SEGMENTS, endpoint=False)
    ring = np.stack([np.zeros_like(angles), np.cos(angles), np.sin(angles)], axis=1)
    if isinstance(shape, physx.PhysxCollisionShapeSphere):
        rings = [ring * np.sin(polar) + np.array([np.cos(polar), 0.0, 0.0]) for polar in np.linspace(0, np.pi, 13)]
        return np.concatenate(rings) * shape.radius
    if isinstance(shape, physx.PhysxCollisionShapeCylinder):  # axis along x, as PhysX's
        r, h = shape.radius, shape.half_length
        return np.concatenate([ring * r + [-h, 0, 0], ring * r + [h, 0, 0]])
    if isinstance(shape, physx.PhysxCollisionShapeCapsule):
        r, h = shape.radius, shape.half_length
        caps = [
            ring * r * np.sin(polar) + [side * (h + r * np.cos(polar)), 0, 0]
            for side in (-1, 1)
            for polar in np.linspace(0, np.pi / 2, 7)
        ]
        return np.concatenate(caps)
    return shape_points(shape)


def _hull(points: np.ndarray) -> ConvexHull | None:
    """The convex hull of ``points``; joggled for a flat set; ``None`` for fewer than 4 points or
    a degenerate (line-like) set."""
    if len(points) < 4:
        return None
    try:
        return ConvexHull(points)
    except QhullError:
        try:
            return ConvexHull(points, qhull_options="QJ")
        except QhullError:
            return None


def hull_surface_samples(
    shapes: list[np.ndarray], count: int, rng: np.random.Generator, *, with_thickness: bool = False
) -> tuple[np.ndarray, ...]:
    """``count`` points drawn uniformly by area on the union of the shapes' hull surfaces.

    Args:
        shapes: ``[K, 3]`` point sets, one per convex shape, in one frame.
        count: points to draw, ``>= 0``.
        rng: the source of randomness.
        with_thickness: also return each point's thickness: how far the line from it along the
            inward normal runs inside its own shape.

    Returns:
        ``(points, normals)`` (``+ (thickness,)``), ``[count, 3]`` float64 each (``[count]``):
        positions and the outward unit normals of the faces they lie on; no rows if no shape
        has an area.
    """
    triangles, normals, planes, piece = [], [], [], []
    for points in shapes:
        hull = _hull(np.asarray(points, dtype=np.float64))
        if hull is None:
            continue
        triangles.append(hull.points[hull.simplices])
        normals.append(hull.equations[:, :3])
        piece.append(np.full(len(hull.simplices), len(planes)))
        planes.append(hull.equations)
    empty = (np.zeros((0, 3)), np.zeros((0, 3))) + ((np.zeros(0),) if with_thickness else ())
    if not triangles:
        return empty
    triangles, normals, piece = np.concatenate(triangles), np.concatenate(normals), np.concatenate(piece)
    areas = 0.5 * np.linalg.norm(np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]), axis=1)
    if not areas.sum() > 0:
        return empty
    face = rng.choice(len(areas), size=count, p=areas / areas.sum())
    # Uniform barycentric coordinates: fold the unit square's upper half onto the lower one.
    u, v = rng.random(count), rng.random(count)
    fold = u + v > 1
    u, v = np.where(fold, 1 - u, u), np.where(fold, 1 - v, v)
    a, b, c = triangles[face, 0], triangles[face, 1], triangles[face, 2]
    points = a + u[:, None] * (b - a) + v[:, None] * (c - a)
    if not with_thickness:
        return points, normals[face]
    thickness = np.zeros(count)
    for index, equations in enumerate(planes):
        rows = np.flatnonzero(piece[face] == index)
        # Exit of the ray p - s n from the hull: the nearest plane it runs towards.
        towards = -(normals[face[rows]] @ equations[:, :3].T)
        gap = -(points[rows] @ equations[:, :3].T + equations[:, 3])
        with np.errstate(divide="ignore", invalid="ignore"):
            exits = np.where(towards > 1e-9, gap / towards, np.inf)
        thickness[rows] = exits.min(axis=1)
    return points, normals[face], thickness


class ConvexSet:
    """Convex shapes as facet planes with bounding boxes, for fast inside tests.

    Args:
        shapes: ``[K, 3]`` point sets, one per convex shape; flat or degenerate ones are left out.
    """

    def __init__(self, shapes: list[np.ndarray]):
        self.planes, self.low, self.high = [], [], []
        for shape in shapes:
            hull = _hull(np.asarray(shape, dtype=np.float64))
            if hull is None:
                continue
            self.planes.append(hull.equations)
            self.low.append(hull.points.min(axis=0))
            self.high.append(hull.points.max(axis=0))

    def inside(self, points: np.ndarray, tolerance: float = INSIDE_TOLERANCE) -> np.ndarray:
        """``[N]`` bool: each ``[N, 3]`` point at least ``tolerance`` deep inside one of the shapes
        (a negative ``tolerance``: within that distance outside a shape's facet planes too, the
        shapes grown by it)."""
        inside = np.zeros(len(points), dtype=bool)
        grow = max(0.0, -tolerance)
        # Points sorted along x: each shape tests only the slab between its box's x bounds, and
        # only the points no earlier shape holds (an object decomposed into hundreds of parts
        # made the full test per shape the cost of a diagnosis).
        order = np.argsort(points[:, 0], kind="stable")
        xs = points[order, 0]
        for planes, low, high in zip(self.planes, self.low, self.high):
            if grow:
                low, high = low - grow, high + grow
            slab = order[np.searchsorted(xs, low[0], side="right") : np.searchsorted(xs, high[0], side="left")]
            slab = slab[~inside[slab]]
            if len(slab) == 0:
                continue
            p = points[slab]  # low < x < high already
            in_box = (p[:, 1] > low[1]) & (p[:, 1] < high[1]) & (p[:, 2] > low[2]) & (p[:, 2] < high[2])
            inside[_below_planes(slab[in_box], p[in_box], planes, tolerance)] = True
        return inside

    def any_inside(self, groups: np.ndarray, tolerance: float = INSIDE_TOLERANCE) -> np.ndarray:
        """``[N]`` bool: any of the ``[N, P, 3]`` points of group ``n`` is inside a shape as
        :meth:`inside` tests it (the same answer, point for point). A group whose points' box
        misses a shape's box skips that shape, and a group leaves at its first point inside: the
        probes of one candidate pose form a group, and most candidates touch a shape early."""
        count, per_group = groups.shape[:2]
        hit = np.zeros(count, dtype=bool)
        if count == 0 or per_group == 0:
            return hit
        grow = max(0.0, -tolerance)
        group_low, group_high = groups.min(axis=1), groups.max(axis=1)
        for planes, low, high in zip(self.planes, self.low, self.high):
            if grow:
                low, high = low - grow, high + grow
            rows = np.flatnonzero(~hit & (group_high > low).all(axis=1) & (group_low < high).all(axis=1))
            if len(rows) == 0:
                continue
            p = groups[rows].reshape(-1, 3)
            in_box = (p > low).all(axis=1) & (p < high).all(axis=1)
            hit[_below_planes(np.repeat(rows, per_group)[in_box], p[in_box], planes, tolerance)] = True
        return hit


def _below_planes(labels: np.ndarray, points: np.ndarray, planes: np.ndarray, tolerance: float) -> np.ndarray:
    """The ``labels`` of the ``[N, 3]`` points at least ``tolerance`` below every one of a shape's
    ``[F, 4]`` facet planes.

    Planes go a few at a time, each batch on the points still inside all earlier ones: most points
    in a shape's box leave through its first planes. A point's depth below a plane is the same sum
    of products whichever points share the batch (no BLAS call, whose kernel, and so its rounding,
    depends on the matrix size).
    """
    x, y, z = points[:, 0, None], points[:, 1, None], points[:, 2, None]
    for first in range(0, len(planes), PLANES_PER_BATCH):
        if len(labels) == 0:
            break
        batch = planes[first : first + PLANES_PER_BATCH]
        kept = ((x * batch[:, 0] + y * batch[:, 1] + z * batch[:, 2] + batch[:, 3]) <= -tolerance).all(axis=1)
        labels, x, y, z = labels[kept], x[kept], y[kept], z[kept]
    return labels


PANDA_OPENING = 0.08
"""Metres between the panda's open fingers (its description's ``opening``)."""
PANDA_FINGER_DEPTH = 0.04
"""Metres from the panda's TCP back along its fingers to where the hand begins (its description's ``finger_depth``)."""
PALM_BEYOND_FINGERS = 0.015
"""Metres: the palm probes stand this far behind the fingers' depth."""


def gripper_probes(
    opening: float, finger_depth: float = PANDA_FINGER_DEPTH
) -> tuple[np.ndarray, tuple[np.ndarray, ...], float]:
    """``(probes, groups, max_pinch)`` of an open gripper ``opening`` metres wide whose fingers
    or jaws leave room for the part ``finger_depth`` metres behind the TCP.

    ``probes``: points of the open gripper in its TCP frame (z: approach, y: closing axis),
    metres: the two fingers (1 cm outside the opening, from ``finger_depth`` behind the TCP to
    it) and the palm behind them (:data:`PALM_BEYOND_FINGERS` further; the panda's hand is
    about 20 cm wide along the closing axis; a smaller gripper's palm is as much narrower as its
    opening). ``groups``: the probe rows in the order a candidate's collision test takes them:
    the palm's centre (inside the object for most rejected candidates), the fingertips, then the
    rest. ``max_pinch``: the thickest part a grasp candidate straddles (the opening less a
    centimetre of play).
    """
    palm = opening / PANDA_OPENING
    finger = (-finger_depth, -finger_depth / 2, 0.0)
    probes = np.array(
        [[x, side * (opening / 2 + 0.01), z] for side in (-1, 1) for x in (-0.01, 0.01) for z in finger]
        + [
            [x, y * palm, -(finger_depth + PALM_BEYOND_FINGERS)]
            for x in (-0.025, 0.025)
            for y in (-0.09, -0.045, 0.0, 0.045, 0.09)
        ]
    )
    palm_centre = np.flatnonzero((probes[:, 1] == 0) & (probes[:, 2] < -finger_depth))
    fingertips = np.flatnonzero(probes[:, 2] == 0)
    rest = np.setdiff1d(np.arange(len(probes)), np.concatenate([palm_centre, fingertips]))
    return probes, (palm_centre, fingertips, rest), opening - 0.01


GRIPPER_PROBES, PROBE_GROUPS, MAX_PINCH = gripper_probes(PANDA_OPENING)
"""The panda's (:func:`gripper_probes`)."""
GRIPPER_CLEARANCE = 0.002
"""Metres: a gripper probe this deep inside a shape makes a candidate collide."""
APPROACH_TRIES = 8
"""Approach directions tried per surface point before it is given up."""


def _part_surface_samples(
    shapes: list[np.ndarray], links: list[list[int]] | None, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, ...]:
    """``hull_surface_samples(..., with_thickness=True)`` of a part: with several links, half
    of the ``count`` points by area over every shape, the rest in equal shares per link."""
    links = [link for link in links or [] if link]
    if len(links) <= 1:
        return hull_surface_samples(shapes, count, rng, with_thickness=True)
    by_area = count // 2
    shares = np.diff(np.linspace(0, count - by_area, len(links) + 1).round().astype(int))
    draws = [hull_surface_samples(shapes, by_area, rng, with_thickness=True)]
    for link, share in zip(links, shares.tolist()):
        draws.append(hull_surface_samples([shapes[i] for i in link], share, rng, with_thickness=True))
    return tuple(np.concatenate(columns) for columns in zip(*draws))


def grasp_candidates(
    shapes: list[np.ndarray],
    obstacles: list[np.ndarray],
    *,
    count: int = GRASP_CANDIDATES,
    seed: int = 0,
    links: list[list[int]] | None = None,
    opening: float = PANDA_OPENING,
    finger_depth: float = PANDA_FINGER_DEPTH,
) -> np.ndarray:
    """Open-gripper start poses that straddle the link: antipodal candidates on its surface.

    For a surface point ``p`` (normal ``n``) where the link is at most ``MAX_PINCH`` thick
    along ``n``, the TCP sits midway through it, the fingers close along ``n`` (the pose's y
    axis) and the approach axis (z) is a random direction across ``n``; a candidate is kept
    when none of ``GRIPPER_PROBES`` (fingers and palm) is inside a shape of the object, so the
    fingers straddle an edge, a rim, a handle or a thin panel from outside. Up to
    ``APPROACH_TRIES`` directions are tried per point.

    A part of several links (a door and its lever, a safe door and its knobs) draws half of
    its surface points by area over all its shapes and half in equal shares over its links:
    a handle modelled as a link of its own covers a few % of the part's area, and drawn by area
    alone it got as few of the candidates (8867's lever: 56 of 2,048), though it is where the
    part is grasped.

    Args:
        shapes: the link's convex shapes, ``[K, 3]`` point sets in one frame.
        obstacles: every convex shape of the object (the link's own included), in that frame.
        count: poses returned, ``>= 1``.
        seed: seeds the draw (the same geometry and seed give the same poses).
        links: the indices into ``shapes`` of each link's shapes; None (or one link): the
            points are drawn by area alone.
        opening: metres between the open gripper's contact surfaces (the robot description's);
            the probes and ``MAX_PINCH`` follow it (:func:`gripper_probes`).
        finger_depth: metres behind the TCP the open fingers or jaws leave room for the part
            (the robot description's); the finger and palm probes follow it.

    Returns:
        ``[G, 7]`` float32 poses (x, y, z, qw, qx, qy, qz) in the shapes' frame, ``G = count``
        (kept candidates repeated as needed), or ``G = 0`` when no candidate is collision-free.
    """
    rng = np.random.default_rng(seed)
    probe_points, probe_groups, max_pinch = (
        (GRIPPER_PROBES, PROBE_GROUPS, MAX_PINCH)
        if opening == PANDA_OPENING and finger_depth == PANDA_FINGER_DEPTH
        else gripper_probes(opening, finger_depth)
    )
    solids = ConvexSet(obstacles)
    kept: list[np.ndarray] = []
    total = 0
    for _ in range(4):  # rounds of 2 x count surface points, until count poses are kept
        points, normals, thickness = _part_surface_samples(shapes, links, 2 * count, rng)
        pinch = np.flatnonzero(thickness <= max_pinch)
        if len(pinch) == 0:
            break
        tcp = points[pinch] - normals[pinch] * thickness[pinch, None] / 2
        closing = normals[pinch]
        pending = np.arange(len(pinch))
        for _ in range(APPROACH_TRIES):
            if len(pending) == 0:
                break
            approach = rng.normal(size=(len(pending), 3))
            approach -= (approach * closing[pending]).sum(axis=1, keepdims=True) * closing[pending]
            approach /= np.linalg.norm(approach, axis=1, keepdims=True).clip(1e-12)
            side = np.cross(closing[pending], approach)  # x = y cross z
            frames = np.stack([side, closing[pending], approach], axis=2)  # columns x, y, z
            probes = tcp[pending, None, :] + probe_points @ frames.transpose(0, 2, 1)
            hits = _probes_inside(solids, probes, [(group, GRIPPER_CLEARANCE) for group in probe_groups])
            free = ~hits
            if free.any():
                kept.append(_frame_poses(tcp[pending[free]], frames[free]))
                total += int(free.sum())
            pending = pending[hits]
        if total >= count:
            break
    return _count_of(kept, count, rng)


PRESS_GAP = (0.002, 0.006)
"""Metres: a press candidate's TCP stands this far (uniform) in front of the face it pushes."""
PRESS_FACING = 0.95
"""A press pushes a face whose outward normal points against the push this closely (cosine):
the part's outer face, a button's cap."""
PRESS_TIP_ZONE = 0.015
"""Metres behind the fingertips within which a press candidate's gripper points are the tips:
they stand ``PRESS_GAP`` from the part, so they are tested against the object's shapes grown by
``PRESS_GAP[0] / 2`` only; the points further back by ``PRESS_CLEARANCE``."""
PRESS_CLEARANCE = 0.003
"""Metres a press candidate's hand and wrist keep from the object: the shapes are grown by this much
for their points (their shapes are tested by points, so a sliver of overlap between two hulls
passes a plain inside test). More keeps no candidate at all for a button under an overhang (a
coffee machine's): the start-collision probe rejects the few that still touch."""


def press_candidates(
    shapes: list[np.ndarray],
    obstacles: list[np.ndarray],
    push: np.ndarray,
    gripper_points: np.ndarray,
    *,
    others: list[np.ndarray] | None = None,
    stroke: float = 0.0,
    tilt_deg: float = 0.0,
    count: int = GRASP_CANDIDATES,
    seed: int = 0,
    links: list[list[int]] | None = None,
) -> np.ndarray:
    """Closed-gripper start poses that face the part's outer face, for the ``press`` interaction.

    For a surface point ``p`` of the part whose face's outward normal points against the push
    (``normal . push <= -PRESS_FACING``), the fingertips stand ``PRESS_GAP`` metres in front of
    it (the TCP at ``p - (gap + tip_reach) * push``, ``tip_reach`` the largest z of
    ``gripper_points``), the approach axis (z) along ``push`` and the closing axis (y) a random
    direction across it. A candidate is kept when none of ``gripper_points`` is inside a shape of
    the object (a push comes straight along the approach, so whatever stands before the part's
    face must leave room for the hand and the wrist), and when its fingertips, carried along the
    push through the gap and the share of the ``stroke`` a success needs, stay out of ``others``
    (a button set in a recess: fingertips wider than it would meet the rim, not the button). Up
    to ``APPROACH_TRIES`` closing axes are tried per point. Points are drawn as
    :func:`grasp_candidates` draws them. With ``tilt_deg`` the approach leans from the push by up
    to that angle (uniform, about a random axis across it) and the leading fingertip point stands
    the gap in front of the face; the push itself still runs along ``push``.

    Args:
        shapes, obstacles, count, seed, links: as :func:`grasp_candidates`'.
        push: ``[3]`` unit direction, in the shapes' frame, that moves the part from s_init to s_target.
        gripper_points: ``[P, 3]`` points of the closed gripper and the links rigid with it, in
            its TCP frame (z: approach, y: closing axis), metres.
        others: the object's shapes but the moving part's (None: no sweep test).
        stroke: metres the part travels from s_init to s_target.
        tilt_deg: degrees the approach may lean from the push (0: along it).

    Returns:
        ``[G, 7]`` float32 poses (x, y, z, qw, qx, qy, qz), ``G = count`` (kept candidates
        repeated as needed), or ``G = 0`` when the part shows no free face against the push.
    """
    from qdtraj_maniskill.core.result import SUCCESS_THRESHOLD

    push = np.asarray(push, dtype=np.float64)
    push = push / np.linalg.norm(push)
    rng = np.random.default_rng(seed)
    solids = ConvexSet(obstacles)
    rims = ConvexSet(others) if others else None
    probe_points = np.asarray(gripper_points, dtype=np.float64)
    tip_reach = float(probe_points[:, 2].max())
    tips = probe_points[:, 2] >= tip_reach - PRESS_TIP_ZONE
    # The fingertips first (most rejections), each group with its clearance (a negative depth grows the shapes).
    probe_groups = ((np.flatnonzero(tips), -PRESS_GAP[0] / 2), (np.flatnonzero(~tips), -PRESS_CLEARANCE))
    kept: list[np.ndarray] = []
    total = 0
    for _ in range(4):  # rounds of 2 x count surface points, until count poses are kept
        points, normals, _ = _part_surface_samples(shapes, links, 2 * count, rng)
        facing = np.flatnonzero(normals @ push <= -PRESS_FACING)
        if len(facing) == 0:
            break
        gap = rng.uniform(*PRESS_GAP, size=len(facing))
        tcp = points[facing] - (gap + tip_reach)[:, None] * push
        pending = np.arange(len(facing))
        for _ in range(APPROACH_TRIES):
            if len(pending) == 0:
                break
            if tilt_deg > 0:
                lean = rng.normal(size=(len(pending), 3))
                lean -= (lean @ push)[:, None] * push
                lean /= np.linalg.norm(lean, axis=1, keepdims=True).clip(1e-12)
                angle = np.radians(rng.uniform(0.0, tilt_deg, size=len(pending)))[:, None]
                approach = np.cos(angle) * push + np.sin(angle) * lean
            else:
                approach = np.broadcast_to(push, (len(pending), 3))
            closing = rng.normal(size=(len(pending), 3))
            closing -= (closing * approach).sum(axis=1, keepdims=True) * approach
            closing /= np.linalg.norm(closing, axis=1, keepdims=True).clip(1e-12)
            frames = np.stack([np.cross(closing, approach), closing, approach], axis=2)  # columns x, y, z
            if tilt_deg > 0:  # the leading fingertip point, not the TCP's axis, stands the gap in front
                lead = (probe_points[tips] @ frames.transpose(0, 2, 1) @ push).max(axis=1)
                tcp[pending] = points[facing[pending]] - (gap[pending] + lead)[:, None] * push
            probes = tcp[pending, None, :] + probe_points @ frames.transpose(0, 2, 1)
            hits = _probes_inside(solids, probes, probe_groups)
            open_rows = np.flatnonzero(~hits)
            if rims is not None and len(open_rows):
                depth = gap[pending[open_rows]] + SUCCESS_THRESHOLD * abs(stroke)
                swept = probes[open_rows][:, tips] + depth[:, None, None] * push
                hits[open_rows] = rims.any_inside(swept)
            free = ~hits
            if free.any():
                kept.append(_frame_poses(tcp[pending[free]], frames[free]))
                total += int(free.sum())
            pending = pending[hits]
        if total >= count:
            break
    return _count_of(kept, count, rng)


PRESS_TILT_DEG = 30.0
"""Degrees a press candidate's approach may lean from the push where none along it leaves room for
the hand and the wrist (:func:`press_candidates`' ``tilt_deg``)."""


def press_start_candidates(shapes, obstacles, push, gripper_points, **options) -> np.ndarray:
    """:func:`press_candidates` along the push, else, where the body overhangs the part and none
    leaves room for the hand, leaning up to :data:`PRESS_TILT_DEG` from it (the env's press starts)."""
    poses = press_candidates(shapes, obstacles, push, gripper_points, **options)
    if len(poses) == 0:
        poses = press_candidates(shapes, obstacles, push, gripper_points, tilt_deg=PRESS_TILT_DEG, **options)
    return poses


def _probes_inside(solids: ConvexSet, probes: np.ndarray, probe_groups) -> np.ndarray:
    """``[N]`` whether candidate ``n``'s probe points ``probes[n]`` enter ``solids``: the
    ``(probe indices, depth)`` groups are tried in order, and a candidate leaves at its first
    group inside (the groups that reject most come first)."""
    hits = np.zeros(len(probes), dtype=bool)
    for group, depth in probe_groups:
        open_rows = np.flatnonzero(~hits)
        if len(open_rows) == 0:
            break
        hits[open_rows] = solids.any_inside(probes[open_rows][:, group], depth)
    return hits


def _frame_poses(tcp: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """``[N, 7]`` poses (x, y, z, qw, qx, qy, qz) of TCP positions and ``[N, 3, 3]`` frames, qw >= 0."""
    from scipy.spatial.transform import Rotation

    quaternion = Rotation.from_matrix(frames).as_quat()[:, [3, 0, 1, 2]]
    quaternion *= np.where(quaternion[:, :1] < 0, -1.0, 1.0)
    return np.concatenate([tcp, quaternion], axis=1)


def _count_of(kept: list[np.ndarray], count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` float32 poses from the kept ones, shuffled (not the easy first tries first) and
    repeated as needed; ``[0, 7]`` when none was kept."""
    if not kept:
        return np.zeros((0, 7), dtype=np.float32)
    poses = rng.permutation(np.concatenate(kept))
    return poses[np.arange(count) % len(poses)].astype(np.float32)


def covered_face_share(
    shapes: list[np.ndarray],
    others: list[np.ndarray],
    push: np.ndarray,
    *,
    count: int = 2000,
    seed: int = 0,
    links: list[list[int]] | None = None,
) -> float:
    """The share of the part's outer face (its faces against the ``push``, as :func:`press_candidates`
    takes them) that ``others`` cover ``PRESS_GAP[0] / 2`` in front of it: where no fingertip can
    reach the part (a button whose recess the body's collision shapes fill); 0 without such a face."""
    push = np.asarray(push, dtype=np.float64)
    push = push / np.linalg.norm(push)
    points, normals, _ = _part_surface_samples(shapes, links, count, np.random.default_rng(seed))
    face = points[normals @ push <= -PRESS_FACING]
    if len(face) == 0 or not others:
        return 0.0
    return float(ConvexSet(others).inside(face - PRESS_GAP[0] / 2 * push).mean())
