"""Compare a 3D scan of a fabricated brick with its solved model (the paper's Figure 6).

1. **Initial alignment.** Centroids are matched; orientations are tried from the flat annuli (the wetted ring
   faces are planar, so the scan's face normals peak at the ring axes: that frame is matched with the model's
   in all 24 rotations of the cube), from the principal axes (with their sign/axis permutations) and as given.
   Each candidate gets a short ICP on a subsample; the one with the smallest trimmed RMS distance wins.
2. **Refinement.** Point-to-plane ICP (closest points on the model's liquid surface, libigl AABB), trimmed:
   pairs farther than ``trim`` × the median distance are ignored, so local defects do not pull the fit.
3. **Deviation.** Signed distance of every scan vertex to the model surface (+ outside the liquid); statistics
   over the points nearest the outer free surface (the external surface of Figure 6c) and over all; and the
   deviation at each outer pinning circle (model circle points to the scan surface).

The transform maps scan coordinates into the model's brick frame: ``x_model = R @ x_scan + t``.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bricks.errors import LiquifabError
from liquifab.report.model import LiquidModel
from solver.result import CLOSURE, OUTER, WETTED

__all__ = ["CompareResult", "align", "compare", "cube_rotations", "load_scan", "mismatch_explanation",
           "point_surface_distance", "write_compare_outputs"]


@dataclass(frozen=True)
class Alignment:
    rotation: np.ndarray
    translation: np.ndarray
    rms: float
    iterations: int
    start: str
    candidates: int

    @property
    def matrix(self) -> np.ndarray:
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = self.rotation, self.translation
        return M

    def apply(self, points: np.ndarray) -> np.ndarray:
        return points @ self.rotation.T + self.translation


@dataclass(frozen=True)
class CompareResult:
    alignment: Alignment
    scan_vertices: np.ndarray
    """Scan vertices in the model frame (after alignment)."""
    scan_faces: np.ndarray
    deviation: np.ndarray
    """Signed distance of each scan vertex to the model's liquid surface, mm (+ outside the liquid)."""
    external: np.ndarray
    """True where a scan vertex's nearest model point is on the outer free surface."""
    circles: tuple[dict, ...]
    stats: dict = field(default_factory=dict)

    def summary(self) -> dict:
        a = self.alignment
        angle = math.degrees(math.acos(np.clip((np.trace(a.rotation) - 1) / 2, -1, 1)))
        return {
            "alignment": {"matrix_scan_to_model": np.round(a.matrix, 9).tolist(), "rotation_deg": round(angle, 6),
                          "translation_mm": np.round(a.translation, 6).tolist(), "rms_mm": round(a.rms, 6),
                          "iterations": a.iterations, "initialised_from": a.start, "candidates_tried": a.candidates},
            **self.stats,
            "pinning_circles": list(self.circles),
        }


# ---------------------------------------------------------------------------------------------- geometry


def cube_rotations() -> list[np.ndarray]:
    """The 24 proper rotations of the cube (signed permutation matrices with determinant +1), identity first."""
    rotations = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            M = np.zeros((3, 3))
            M[range(3), perm] = signs
            if np.linalg.det(M) > 0:
                rotations.append(M)
    rotations.sort(key=lambda M: -np.trace(M))
    return rotations


def _face_normals_areas(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    length = np.linalg.norm(n, axis=1)
    return n / np.where(length > 0, length, 1.0)[:, None], 0.5 * length


def _vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    out = np.zeros_like(V)
    for k in range(3):
        np.add.at(out, F[:, k], n)
    length = np.linalg.norm(out, axis=1)
    return out / np.where(length > 0, length, 1.0)[:, None]


def _surface_centroid(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    _, area = _face_normals_areas(V, F)
    return (V[F].mean(axis=1) * area[:, None]).sum(axis=0) / max(area.sum(), 1e-300)


def flat_frame(V: np.ndarray, F: np.ndarray, *, bin_deg: float = 2.0, window_deg: float = 6.0,
               min_fraction: float = 0.01) -> np.ndarray | None:
    """A frame (rows: axes) from the two strongest mutually perpendicular peaks of the area-weighted face
    normals (flat faces: the wetted annuli); None when the surface has no such flat parts."""
    normals, area = _face_normals_areas(V, F)
    total = area.sum()
    if total <= 0:
        return None
    scale = 1.0 / math.radians(bin_deg)
    keys = np.round(normals * scale).astype(np.int64)
    unique, inverse, _ = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    weight = np.bincount(inverse.reshape(-1), weights=area, minlength=len(unique))
    order = np.argsort(-weight, kind="stable")
    cos_window = math.cos(math.radians(window_deg))

    def refine(direction):
        near = normals @ direction > cos_window
        mean = (normals[near] * area[near, None]).sum(axis=0)
        return mean / np.linalg.norm(mean), area[near].sum()

    first = None
    for k in order[:50]:
        direction, mass = refine(unique[k] / np.linalg.norm(unique[k]))
        if first is None:
            if mass < min_fraction * total:
                return None
            first = direction
            continue
        if abs(direction @ first) < math.sin(math.radians(10.0)) and mass >= 0.25 * min_fraction * total:
            second = direction - (direction @ first) * first
            second /= np.linalg.norm(second)
            return np.array([first, second, np.cross(first, second)])
    return None


def _pca_frame(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, float]:
    """Principal axes (rows) of the surface's area-weighted vertices, and how distinct they are (0: isotropic)."""
    _, area = _face_normals_areas(V, F)
    centres = V[F].mean(axis=1)
    c = (centres * area[:, None]).sum(axis=0) / area.sum()
    X = centres - c
    cov = (X * area[:, None]).T @ X / area.sum()
    values, vectors = np.linalg.eigh(cov)
    gaps = np.diff(values) / max(values[-1], 1e-300)
    frame = vectors.T
    if np.linalg.det(frame) < 0:
        frame[2] *= -1
    return frame, float(gaps.min())


def point_surface_distance(points: np.ndarray, V: np.ndarray, F: np.ndarray, tree=None):
    """(distance, face index, closest point) of each point to the triangle mesh ``(V, F)`` (libigl AABB)."""
    import igl

    V = np.ascontiguousarray(V, float)
    F = np.ascontiguousarray(F, np.int64)
    if tree is None:
        tree = igl.AABB()
        tree.init(V, F)
    squared, face, closest = tree.squared_distance(V, F, np.ascontiguousarray(points, float))
    return np.sqrt(np.maximum(squared, 0.0)), face, closest


def _rotation_from_vector(w: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(w))
    if angle < 1e-15:
        return np.eye(3)
    k = w / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


class _Target:
    """The model surface for ICP: vertices, faces, face normals and an AABB tree built once."""

    def __init__(self, V: np.ndarray, F: np.ndarray):
        import igl

        self.V = np.ascontiguousarray(V, float)
        self.F = np.ascontiguousarray(F, np.int64)
        self.normals, _ = _face_normals_areas(self.V, self.F)
        self.tree = igl.AABB()
        self.tree.init(self.V, self.F)
        self.size = max(float(np.ptp(self.V, axis=0).max()), 1e-9)
        self._kd = None

    def rough_rms(self, points: np.ndarray, trim: float) -> float:
        """Trimmed RMS distance to the nearest model vertex (fast at any distance; for ranking starts)."""
        from scipy.spatial import cKDTree

        if self._kd is None:
            self._kd = cKDTree(self.V)
        distance, _ = self._kd.query(points)
        keep = distance <= max(trim * float(np.median(distance)), 1e-9)
        return float(np.sqrt(np.mean(distance[keep] ** 2)))

    def closest(self, points: np.ndarray):
        return point_surface_distance(points, self.V, self.F, self.tree)


def icp(points: np.ndarray, target: _Target, R: np.ndarray, t: np.ndarray, *, iterations: int = 60, trim: float = 5.0,
        tolerance: float = 1e-7) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Trimmed point-to-plane ICP from ``(R, t)``; returns (R, t, trimmed RMS distance, iterations)."""
    R, t = R.copy(), t.copy()
    rms = math.inf
    done = 0
    for done in range(1, iterations + 1):
        moved = points @ R.T + t
        distance, face, closest = target.closest(moved)
        n = target.normals[face]
        cutoff = max(trim * float(np.median(distance)), 1e-9)
        keep = distance <= cutoff
        if keep.sum() < 6:
            break
        p, c, n = moved[keep], closest[keep], n[keep]
        residual = np.einsum("ij,ij->i", p - c, n)
        A = np.c_[np.cross(p, n), n]
        try:
            x, *_ = np.linalg.lstsq(A, -residual, rcond=None)
        except np.linalg.LinAlgError:
            break
        dR = _rotation_from_vector(x[:3])
        R, t = dR @ R, dR @ t + x[3:]
        previous, rms = rms, float(np.sqrt(np.mean(distance[keep] ** 2)))
        step = float(np.linalg.norm(x[:3]) + np.linalg.norm(x[3:]) / target.size)
        # done when the update is negligible, or when the fit no longer improves (the trimmed set flickers)
        if step < tolerance or (abs(previous - rms) <= 1e-4 * rms and step < 100 * tolerance):
            break
    moved = points @ R.T + t
    distance, _, _ = target.closest(moved)
    keep = distance <= max(trim * float(np.median(distance)), 1e-9)
    return R, t, float(np.sqrt(np.mean(distance[keep] ** 2))), done


def _subsample(points: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    if len(points) <= count:
        return points
    rng = np.random.default_rng(seed)
    return points[np.sort(rng.choice(len(points), count, replace=False))]


def align(scan_V: np.ndarray, scan_F: np.ndarray, model: LiquidModel, *, trim: float = 5.0,
          sample: int = 8000) -> Alignment:
    """The rigid transform taking the scan into the model frame (see the module docstring)."""
    model_F = model.liquid_faces
    target = _Target(model.vertices, model_F)
    model_c = _surface_centroid(model.vertices, model_F)
    scan_c = _surface_centroid(scan_V, scan_F)
    starts: list[tuple[str, np.ndarray]] = [("as given", np.eye(3))]
    model_flat = flat_frame(model.vertices, model.faces[model.labels == WETTED]) if np.any(model.labels == WETTED) else None
    scan_flat = flat_frame(scan_V, scan_F)
    cube = cube_rotations()
    if model_flat is not None and scan_flat is not None:
        starts += [(f"flat annuli, cube rotation {k}", model_flat.T @ Q @ scan_flat) for k, Q in enumerate(cube)]
    model_pca, model_gap = _pca_frame(model.vertices, model_F)
    scan_pca, scan_gap = _pca_frame(scan_V, scan_F)
    if min(model_gap, scan_gap) > 0.02:  # principal axes are defined (not an isotropic body)
        starts += [(f"principal axes, permutation {k}", model_pca.T @ Q @ scan_pca) for k, Q in enumerate(cube)]
    coarse = _subsample(scan_V, 1500, seed=1)
    ranked = sorted(((target.rough_rms(coarse @ R0.T + (model_c - R0 @ scan_c), trim), k) for k, (_, R0) in
                     enumerate(starts)))
    best = None
    for _, k in ranked[:4]:  # a short ICP from the most promising starts; the best trimmed RMS wins
        name, R0 = starts[k]
        R, t, rms, _ = icp(coarse, target, R0, model_c - R0 @ scan_c, iterations=15, trim=trim, tolerance=1e-6)
        if best is None or rms < best[3] - 1e-9:
            best = (name, R, t, rms)
    assert best is not None
    points = _subsample(scan_V, sample, seed=2)
    R, t, rms, iterations = icp(points, target, best[1], best[2], iterations=100, trim=trim, tolerance=1e-6)
    return Alignment(rotation=R, translation=t, rms=rms, iterations=iterations, start=best[0], candidates=len(starts))


def _circle_name(centre: np.ndarray) -> str:
    axis = int(np.argmax(np.abs(centre)))
    return ("+" if centre[axis] >= 0 else "-") + "xyz"[axis]


def compare(scan_V: np.ndarray, scan_F: np.ndarray, model: LiquidModel, *, trim: float = 5.0) -> CompareResult:
    """Align the scan to the model and measure the deviation (module docstring)."""
    scan_V = np.asarray(scan_V, float)
    scan_F = np.asarray(scan_F, np.int64)
    if len(scan_V) < 10 or len(scan_F) < 4:
        raise LiquifabError("scan: too few points to compare (need a surface mesh)")
    alignment = align(scan_V, scan_F, model, trim=trim)
    moved = alignment.apply(scan_V)
    liquid = model.labels != CLOSURE
    F_liquid, labels = model.faces[liquid], model.labels[liquid]
    target = _Target(model.vertices, F_liquid)
    distance, face, closest = target.closest(moved)
    sign = np.where(np.einsum("ij,ij->i", moved - closest, target.normals[face]) >= 0, 1.0, -1.0)
    deviation = sign * distance
    external = labels[face] == OUTER

    def stats(values: np.ndarray) -> dict:
        if len(values) == 0:
            return {"points": 0}
        magnitude = np.abs(values)
        k = int(np.argmax(magnitude))
        return {"points": int(len(values)), "max_abs_mm": float(magnitude.max()), "max_signed_mm": float(values[k]),
                "mean_abs_mm": float(magnitude.mean()), "rms_mm": float(np.sqrt(np.mean(values**2))),
                "mean_signed_mm": float(values.mean())}

    external_stats = stats(deviation[external])
    if external.any():
        k = int(np.flatnonzero(external)[np.argmax(np.abs(deviation[external]))])
        external_stats["max_at_mm"] = np.round(moved[k], 3).tolist()
    # deviation at the pinning circles: model circle points to the (aligned) scan surface, signed along the
    # model's outward normal
    scan_target = _Target(moved, scan_F)
    outer_normals = _vertex_normals(model.vertices, model.faces[model.labels == OUTER])
    circles = []
    for ids in model.pinning_circles():
        points = model.vertices[ids]
        d, _, c = scan_target.closest(points)
        s = np.where(np.einsum("ij,ij->i", c - points, outer_normals[ids]) >= 0, 1.0, -1.0)
        values = s * d
        centre = points.mean(axis=0)
        k = int(np.argmax(np.abs(values)))
        circles.append({"face": _circle_name(centre), "centre_mm": np.round(centre, 3).tolist(),
                        "radius_mm": round(float(np.linalg.norm(points - centre, axis=1).mean()), 3),
                        "points": int(len(ids)), "max_abs_mm": float(np.abs(values).max()),
                        "max_signed_mm": float(values[k]), "mean_signed_mm": float(values.mean()),
                        "rms_mm": float(np.sqrt(np.mean(values**2)))})
    circles.sort(key=lambda c: ("+x", "-x", "+y", "-y", "+z", "-z").index(c["face"]) if c["face"] in
                 ("+x", "-x", "+y", "-y", "+z", "-z") else 6)
    result_stats = {"external_surface": external_stats, "all_surfaces": stats(deviation),
                    "scan": {"vertices": int(len(scan_V)), "faces": int(len(scan_F))}}
    size = float(np.ptp(model.vertices, axis=0).max())
    outer_ids = np.unique(model.faces[model.labels == OUTER])
    reach, _, _ = scan_target.closest(model.vertices[outer_ids])
    near = max(0.025 * size, 3.0 * alignment.rms)
    coverage = float(np.mean(reach <= near)) if len(outer_ids) else 0.0
    result_stats["coverage_of_outer_surface"] = round(coverage, 4)
    problems = []
    if coverage < 0.5:
        problems.append(f"the scan covers only {100 * coverage:.0f} % of the model's outer surface (within {near:.1f} mm)")
    if alignment.rms > 0.05 * size:
        problems.append(f"RMS distance {alignment.rms:.2f} mm after ICP")
    if problems:
        result_stats["warning"] = f"poor alignment: {'; '.join(problems)}; is this a scan of this brick?"
    return CompareResult(alignment=alignment, scan_vertices=moved, scan_faces=scan_F, deviation=deviation,
                         external=external, circles=tuple(circles), stats=result_stats)


def mismatch_explanation(result: CompareResult, model: LiquidModel, response: np.ndarray) -> dict:
    """How much of the external-surface deviation a density mismatch explains (issue 18).

    ``response`` (n, 3) holds the model's normal deviation per kg/m³ of mismatch with gravity along -x, -y, -z
    (:func:`liquifab.tolerance.mismatch_field`; linear in the direction, and the alignment may have turned the
    scan by a cube rotation, so the direction is fitted too). The scan's signed deviation ``d`` is fitted, by least
    squares over the external points, as ``r·c + n·t``: ``r`` the responses interpolated at each point's closest
    model point, ``n·t`` a rigid offset (the alignment absorbs part of a sag). Returns ``mismatch_kg_m3`` = |c|,
    ``gravity_direction`` -c/|c| in the model frame, the ``offset_mm`` t, the RMS and max |d| before and after
    removing the fit, and ``explained_fraction`` ``1 - Σ residual² / Σ d²``::

        explanation = mismatch_explanation(compare(V, F, model), model, mismatch_field(spec, result))
    """
    response = np.asarray(response, float)
    if response.shape != (len(model.vertices), 3):
        raise LiquifabError(f"response: expected ({len(model.vertices)}, 3) (per model vertex and axis), got {response.shape}")
    points = result.scan_vertices[result.external]
    d = result.deviation[result.external]
    if len(d) < 4:
        raise LiquifabError("scan: too few points near the external surface to fit a mismatch")
    F = model.faces[model.labels != CLOSURE]
    target = _Target(model.vertices, F)
    _, face, closest = target.closest(points)
    corners = model.vertices[F[face]]  # barycentric weights of the closest point in its face
    e1, e2, q = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0], closest - corners[:, 0]
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    q1, q2 = (q * e1).sum(1), (q * e2).sum(1)
    det = np.where(np.abs(d11 * d22 - d12**2) > 0, d11 * d22 - d12**2, 1.0)
    b1, b2 = (d22 * q1 - d12 * q2) / det, (d11 * q2 - d12 * q1) / det
    weights = np.stack([1 - b1 - b2, b1, b2], axis=1)
    r = np.einsum("pk,pka->pa", weights, response[F[face]])
    design = np.column_stack([r, target.normals[face]])
    coef, *_ = np.linalg.lstsq(design, d, rcond=None)
    residual = d - design @ coef
    total = float(d @ d)
    magnitude = float(np.linalg.norm(coef[:3]))
    direction = (-coef[:3] / magnitude) if magnitude > 0 else np.zeros(3)
    return {"mismatch_kg_m3": magnitude, "gravity_direction": np.round(direction, 6).tolist(),
            "offset_mm": np.round(coef[3:], 6).tolist(),
            "rms_before_mm": float(np.sqrt(np.mean(d**2))), "rms_after_mm": float(np.sqrt(np.mean(residual**2))),
            "max_abs_before_mm": float(np.abs(d).max()), "max_abs_after_mm": float(np.abs(residual).max()),
            "explained_fraction": 1.0 - float(residual @ residual) / total if total > 0 else 0.0}


def load_scan(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a scan (STL, PLY, OBJ, …: anything trimesh reads as one mesh)."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise LiquifabError(f"{path}: no such scan file")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as error:  # trimesh raises many kinds for unreadable files
        raise LiquifabError(f"{path}: cannot read the scan ({type(error).__name__}: {error})") from error
    if not hasattr(mesh, "faces") or len(mesh.faces) == 0:
        raise LiquifabError(f"{path}: the scan has no triangles")
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)


def write_compare_outputs(directory: Path, result: CompareResult, *, scan_name: str = "scan",
                          mismatch: dict | None = None) -> list[Path]:
    """``compare.json`` (numbers; ``density_mismatch`` from :func:`mismatch_explanation` when given),
    ``deviation.png`` (coloured map with the circle values), ``scan-aligned.ply`` (scan in the model frame with
    per-vertex ``deviation``)."""
    from liquifab.report import render
    from solver.io import ply_bytes

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    summary = {"scan": scan_name, **result.summary()}
    if mismatch is not None:
        summary["density_mismatch"] = mismatch
    paths = [directory / "compare.json", directory / "deviation.png", directory / "scan-aligned.ply"]
    paths[0].write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    ext = result.stats["external_surface"]
    circles = [(np.array(c["centre_mm"]) * 1.08, c["mean_signed_mm"]) for c in result.circles]
    title = (f"{scan_name}: deviation from the model, external surface max |d| {ext.get('max_abs_mm', float('nan')):.2f} mm, "
             f"RMS {ext.get('rms_mm', float('nan')):.2f} mm (labels: mean at pinning circles)")
    render.deviation_map(result.scan_vertices, result.scan_faces, result.deviation, paths[1], circles=circles, title=title)
    paths[2].write_bytes(ply_bytes(result.scan_vertices, result.scan_faces, vertex_scalars={"deviation": result.deviation},
                                   comment="liquifab compare: scan aligned to the model frame, deviation mm"))
    return paths
