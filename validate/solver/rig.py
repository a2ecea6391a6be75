"""Multi-camera (rig) calibration by bundle adjustment: every camera's intrinsics (any model of
the registry, each optionally fixed), each camera's pose in the rig, the boards' poses.

Frames and names (OpenCV camera frames, metres; X_a = T_a_b X_b). The first camera, cam0, is
the reference: the rig frame is cam0's frame. Unknowns:

* per board view g = (rig pose, target): T_cam0_target = (R_g, t_g), the board in cam0's frame,
  SHARED by every camera that sees that target at that rig pose;
* per camera k >= 1: T_cam0_camk = (R_k, c_k), R_k = R_cam0_camk and c_k the position of camk's
  centre in cam0's frame (the baseline, metres); cam0's is the identity;
* per camera, its free intrinsics (a subset of the model's ``PARAMETER_NAMES``).

A corner X (target frame) of view g seen by camera k is at

    Y = R_g X + t_g                  (cam0 frame)
    P = R_k^T (Y - c_k)              (camk frame: T_camk_cam0 = T_cam0_camk^-1)
    r = project_k(params_k, P) - observed          (pixels, 2 per corner)

Updates on the manifold, rotations from the left in cam0's frame:
R_g <- exp([dw_g]x) R_g, t_g <- t_g + dt_g; R_k <- exp([dw_k]x) R_k, c_k <- c_k + dc_k. With
D = d(u, v)/dP (2 x 3), the Jacobians are

    d r / d(dw_g, dt_g) = D R_k^T [-[R_g X]x | I]
    d r / d(dw_k, dc_k) = D R_k^T [[Y - c_k]x | -I]

D comes from central differences of the model's ``project`` (every model, nothing to derive):
P +- h e_i with h = POINT_STEP |P|, the step that balances the truncation error
(h^2 / 6 |u'''|, u''' ~ f / |P|^3) against rounding (eps |u| / h): about (3 eps)^(1/3) |P|, so
D is good to about 1e-10 relative. d r / d(params_k) likewise, params_j +- PARAM_STEP
max(|params_j|, 1) (a focal length of 300 px moves by 3e-3 px; a distortion term by 1e-5);
where one side leaves the model's valid region the one-sided difference is used. The unified
model (``omnidir``) has both in closed form (:mod:`omnisynth.validate.solver.jacobians`) and
uses them.

Cost: 0.5 sum C^2 rho((r / C)^2) over every residual component (:func:`bundle.loss_rho`,
C = ``f_scale`` pixels), minimised by Levenberg-Marquardt (reweighted Gauss-Newton, Marquardt's
damping H + lambda diag(H), Nielsen's update). A trial step is refused when it takes any
corner out of its camera's valid region or a parameter out of its model's range.

Sparsity: a board view's 6 unknowns touch only its own corners, so the normal equations are
[[A, B], [B^T, C]] with A over the globals (free intrinsics, then extrinsics), C = diag(C_g)
6 x 6 per board view, solved by the Schur complement S = A - sum_g B_g C_g^-1 B_g^T
(:meth:`bundle.Bundle.damped_step`); the blocks are sums over each camera's corners sorted by
board view (``np.add.reduceat``), no Python loop over corners.

Covariance (linear loss): Sigma = s^2 S^-1 over the globals, marginalised over the board poses,
s^2 = SSR / (m - n) (m residual components, n unknowns, board poses included). A camera's
extrinsic covariance is its (dw_k, dc_k) block: the rotation vector in cam0's frame (rad) and
its centre in cam0's frame (m). The relative pose T_cami_camj = T_cami_cam0 T_cam0_camj is
parametrised the same way (rotation from the left in cami's frame, camj's centre in cami's
frame, t_ij = R_i^T (c_j - c_i)); its linearisation

    e_ij = R_i^T (dw_j - dw_i),   dt_ij = R_i^T ([c_j - c_i]x dw_i - dc_i + dc_j)

carries the joint covariance, cross terms included (:meth:`RigSolution.relative_covariance`).
Summary numbers: rotation std = sqrt(trace Sigma_ee) in degrees, the RMS of the error's angle
|e| (not one axis: sqrt(3) times a per-axis RMS for an isotropic error); translation std =
sqrt(trace Sigma_tt) in mm, the RMS length of the translation error.

Initialisation (where ``initial_extrinsics`` / ``initial_board_poses`` do not give them):
each observation's T_camk_target by the plane-to-ray DLT (:func:`calibration.pose_from_rays`)
on its corners' rays unprojected with the initial intrinsics; cameras placed one by one from
hypotheses T_cam0_camj T_camj_target T_camk_target^-1 over shared board views, each scored by
the median reprojection RMS of camera k's other shared views (a few corners at the image's rim
can give a pose 90 degrees off at low RMS), the robust mean of those within 2 x the best
score + 1 px kept; each board view from the camera pose that fits all its observations best.

Observability: camera k's extrinsic is determined only if a chain of board views links it to
cam0, each link a board view two cameras both see (at least MIN_SEEN corners each). Board
views are shared within a rig pose only (the boards may move between rig poses), so a camera
that never sees a target at the same rig pose as a camera linked to cam0 is unobservable:
:class:`RigConnectivityError` names it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from omnisynth.core.geometry import invert, rigid, rodrigues, skew
from omnisynth.render.cameras import CameraModelBase, CameraParameterError
from omnisynth.render.cameras.unified import UnifiedCamera
from omnisynth.validate.solver.bundle import DIAG_FLOOR, LOSS_NAMES, MAX_LAMBDA, Bundle, loss_rho
from omnisynth.validate.solver.calibration import pose_from_rays
from omnisynth.validate.solver.jacobians import project_with_jacobians

MIN_SEEN = 4
"""Fewest seen corners for an observation to be used (a board pose has 6 unknowns)."""
POINT_STEP = 1e-5
"""Central-difference step of d(u, v)/dP, relative to |P| (see the module docstring)."""
PARAM_STEP = 1e-5
"""Central-difference step of d(u, v)/d(params_j), relative to max(|params_j|, 1)."""
PLANAR_TOLERANCE = 1e-9
"""Largest |z| (metres) of a target point for the plane-to-ray initialisation."""


class RigInputError(ValueError):
    """Bad input to :func:`calibrate_rig`; the message names the field."""


class RigConnectivityError(RigInputError):
    """A camera's extrinsic is unobservable: no chain of shared board views links it to cam0."""


@dataclass(frozen=True)
class RigObservation:
    """One target seen by one camera at one rig pose.

    ``object_points`` (N, 3): the target's corners in its frame (metres); ``image_points``
    (N, 2): their observed pixels (OpenCV convention), a row with NaN where not seen.
    """

    pose: Hashable
    camera: str
    target: Hashable
    object_points: np.ndarray
    image_points: np.ndarray


@dataclass(frozen=True)
class RigIteration:
    """What the progress callback is told after each accepted or final iteration."""

    iteration: int
    cost: float  # 0.5 sum C^2 rho, pixels^2
    rms_px: float  # RMS over seen corners of the Euclidean reprojection error
    damping: float  # Levenberg-Marquardt lambda


@dataclass
class RigSolution:
    """The rig calibration (see the module docstring for frames and units)."""

    reference: str  # cam0's name
    cameras: dict[str, CameraModelBase]  # refined intrinsics (fixed ones unchanged)
    extrinsics: dict[str, np.ndarray]  # name -> T_cam0_camk 4x4 (the identity for cam0)
    board_poses: dict[tuple[Hashable, Hashable], np.ndarray]  # (pose, target) -> T_cam0_target
    rms_px: dict[str, float]  # per camera: RMS of the Euclidean reprojection error, pixels
    observation_rms_px: dict[tuple[Hashable, str, Hashable], float]
    free: dict[str, tuple[str, ...]]  # per camera, the free intrinsics
    covariance: np.ndarray | None  # s^2 S^-1 over the globals (layout: the two index fields)
    intrinsic_index: dict[str, np.ndarray]  # camera -> its free intrinsics' rows in covariance
    extrinsic_index: dict[str, np.ndarray]  # camera k >= 1 -> rows of (dw_k, dc_k)
    extrinsic_covariance: dict[str, np.ndarray]  # 6x6 (rad, m); zeros for cam0
    rotation_std_deg: dict[str, float]  # camera vs cam0: sqrt(trace Sigma_ww), degrees
    translation_std_mm: dict[str, float]  # camera vs cam0: sqrt(trace Sigma_cc), mm
    intrinsic_std: dict[str, dict[str, float]]  # camera -> free parameter -> std
    residual_variance: float  # s^2, pixels^2 per residual component
    n_residuals: int  # m
    n_unknowns: int  # n (board poses included)
    cost: float
    iterations: int
    converged: bool
    ignored: list[tuple[Hashable, str, Hashable, str]] = field(default_factory=list)
    """Observations left out (pose, camera, target, why): fewer than MIN_SEEN seen corners, or
    no initial pose for their board view."""
    dropped_corners: dict[str, int] = field(default_factory=dict)
    """Per camera, corners left out because they projected outside the model's valid region
    at the initial values."""

    def relative_covariance(self, camera_i: str, camera_j: str) -> np.ndarray:
        """6x6 covariance of T_cami_camj: (e, dt), e the rotation error from the left in cami's
        frame (rad), dt the error of camj's centre in cami's frame (m), propagated from the
        joint covariance with its cross terms (module docstring). NaN when there is none."""
        for name in (camera_i, camera_j):
            if name not in self.extrinsics:
                raise RigInputError(f"camera: unknown {name!r}; cameras: "
                                    f"{', '.join(self.extrinsics)}")
        if self.covariance is None:
            return np.full((6, 6), np.nan)
        jac = relative_pose_jacobian(self.extrinsics[camera_i], self.extrinsics[camera_j])
        rows, cols = [], []
        for block, name in ((slice(0, 6), camera_i), (slice(6, 12), camera_j)):
            if name in self.extrinsic_index:
                rows.append(self.extrinsic_index[name])
                cols.append(np.arange(12)[block])
        if not rows:
            return np.zeros((6, 6))
        idx, sel = np.concatenate(rows), np.concatenate(cols)
        j = jac[:, sel]
        return j @ self.covariance[np.ix_(idx, idx)] @ j.T

    def relative_std(self, camera_i: str, camera_j: str) -> tuple[float, float]:
        """(rotation std in degrees, translation std in mm) of T_cami_camj: sqrt of the traces
        of :meth:`relative_covariance`'s blocks (RMS angle, RMS length of the error)."""
        cov = self.relative_covariance(camera_i, camera_j)
        return _stds(cov)


def relative_pose_jacobian(t_cam0_cami: np.ndarray, t_cam0_camj: np.ndarray) -> np.ndarray:
    """d(e_ij, dt_ij) / d(dw_i, dc_i, dw_j, dc_j) (6 x 12) of T_cami_camj at the given poses:
    e_ij = R_i^T (dw_j - dw_i), dt_ij = R_i^T ([c_j - c_i]x dw_i - dc_i + dc_j)."""
    r_i_t = t_cam0_cami[:3, :3].T
    d = t_cam0_camj[:3, 3] - t_cam0_cami[:3, 3]
    jac = np.zeros((6, 12))
    jac[:3, 0:3] = -r_i_t
    jac[:3, 6:9] = r_i_t
    jac[3:, 0:3] = r_i_t @ skew(d)
    jac[3:, 3:6] = -r_i_t
    jac[3:, 9:12] = r_i_t
    return jac


def _stds(cov: np.ndarray) -> tuple[float, float]:
    """(degrees(sqrt(trace cov[:3, :3])), 1000 sqrt(trace cov[3:, 3:]))."""
    rot = math.sqrt(max(float(np.trace(cov[:3, :3])), 0.0))
    trans = math.sqrt(max(float(np.trace(cov[3:, 3:])), 0.0))
    return math.degrees(rot), 1000.0 * trans


# ---------------------------------------------------------------------------------------------
# input
# ---------------------------------------------------------------------------------------------


def _camera_list(cameras: Mapping[str, CameraModelBase] | Sequence[tuple[str, CameraModelBase]]
                 ) -> list[tuple[str, CameraModelBase]]:
    items = list(cameras.items()) if isinstance(cameras, Mapping) else list(cameras)
    if not items:
        raise RigInputError("cameras: empty; give at least one (name, camera), the first is "
                            "the reference cam0")
    seen: set[str] = set()
    out = []
    for k, item in enumerate(items):
        if not (isinstance(item, tuple) and len(item) == 2):
            raise RigInputError(f"cameras[{k}]: expected a (name, camera) pair, got "
                                f"{type(item).__name__}")
        name, camera = item
        if not isinstance(name, str) or not name:
            raise RigInputError(f"cameras[{k}]: the name must be a non-empty string, got "
                                f"{name!r}")
        if name in seen:
            raise RigInputError(f"cameras[{k}]: duplicate name {name!r}")
        if not isinstance(camera, CameraModelBase):
            raise RigInputError(f"cameras[{name!r}]: expected a camera of the registry "
                                f"(render.cameras), got {type(camera).__name__}")
        seen.add(name)
        out.append((name, camera))
    return out


def _observation_list(observations: Sequence[RigObservation] | Mapping[
        tuple[Hashable, str, Hashable], tuple[np.ndarray, np.ndarray]],
        names: list[str]) -> list[RigObservation]:
    if isinstance(observations, Mapping):
        items = []
        for key, value in observations.items():
            if not (isinstance(key, tuple) and len(key) == 3):
                raise RigInputError(f"observations[{key!r}]: the key must be (pose, camera, "
                                    "target)")
            if not (isinstance(value, tuple | list) and len(value) == 2):
                raise RigInputError(f"observations[{key!r}]: the value must be "
                                    "(object_points, image_points)")
            items.append(RigObservation(key[0], key[1], key[2], value[0], value[1]))
    else:
        items = list(observations)
    out, keys = [], set()
    for k, obs in enumerate(items):
        where = f"observations[{k}]"
        if not isinstance(obs, RigObservation):
            raise RigInputError(f"{where}: expected a RigObservation, got {type(obs).__name__}")
        if obs.camera not in names:
            raise RigInputError(f"{where}.camera: unknown {obs.camera!r}; cameras: "
                                f"{', '.join(names)}")
        try:
            hash((obs.pose, obs.target))
        except TypeError:
            raise RigInputError(f"{where}: pose and target must be hashable ids") from None
        key = (obs.pose, obs.camera, obs.target)
        if key in keys:
            raise RigInputError(f"{where}: duplicate (pose, camera, target) {key!r}")
        keys.add(key)
        try:
            obj = np.asarray(obs.object_points, dtype=np.float64)
            img = np.asarray(obs.image_points, dtype=np.float64)
        except (TypeError, ValueError):
            raise RigInputError(f"{where}: object_points and image_points must be numeric "
                                "arrays") from None
        if obj.ndim != 2 or obj.shape[1] != 3 or len(obj) == 0:
            raise RigInputError(f"{where}.object_points: expected shape (N, 3) with N >= 1, "
                                f"got {obj.shape}")
        if img.shape != (len(obj), 2):
            raise RigInputError(f"{where}.image_points: expected shape ({len(obj)}, 2) "
                                f"(object_points' rows), got {img.shape}")
        if not np.all(np.isfinite(obj)):
            raise RigInputError(f"{where}.object_points: must be finite (metres)")
        if np.any(np.isinf(img)):
            raise RigInputError(f"{where}.image_points: must be finite or NaN (not seen)")
        out.append(RigObservation(obs.pose, obs.camera, obs.target, obj, img))
    return out


def _free_lists(cams: list[tuple[str, CameraModelBase]],
                free_intrinsics: bool | Mapping[str, bool | Sequence[str]]
                ) -> dict[str, tuple[str, ...]]:
    names = [n for n, _ in cams]
    if isinstance(free_intrinsics, bool):
        return {n: tuple(c.PARAMETER_NAMES) if free_intrinsics else () for n, c in cams}
    if not isinstance(free_intrinsics, Mapping):
        raise RigInputError("free_intrinsics: expected True, False or a mapping camera -> "
                            f"True / False / parameter names, got {type(free_intrinsics).__name__}")
    unknown = sorted(map(repr, set(free_intrinsics) - set(names)))
    if unknown:
        raise RigInputError(f"free_intrinsics: unknown camera(s) {', '.join(unknown)}; cameras: "
                            f"{', '.join(names)}")
    out = {}
    for name, cam in cams:
        value = free_intrinsics.get(name, False)
        if isinstance(value, bool):
            out[name] = tuple(cam.PARAMETER_NAMES) if value else ()
            continue
        if isinstance(value, str) or not isinstance(value, Sequence):
            raise RigInputError(f"free_intrinsics[{name!r}]: expected True, False or a list of "
                                f"parameter names, got {value!r}")
        bad = [v for v in value if v not in cam.PARAMETER_NAMES]
        if bad:
            raise RigInputError(f"free_intrinsics[{name!r}]: unknown parameter(s) {bad}; "
                                f"{cam.MODEL} has {', '.join(cam.PARAMETER_NAMES)}")
        out[name] = tuple(n for n in cam.PARAMETER_NAMES if n in value)
    return out


def _rigid_matrix(where: str, value: object) -> np.ndarray:
    try:
        t = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise RigInputError(f"{where}: expected a 4x4 rigid transform") from None
    ok = t.shape == (4, 4) and np.all(np.isfinite(t))
    if ok:
        r = t[:3, :3]
        ok = (np.allclose(r.T @ r, np.eye(3), atol=1e-6) and np.linalg.det(r) > 0
              and np.allclose(t[3], [0, 0, 0, 1]))
    if not ok:
        raise RigInputError(f"{where}: expected a finite 4x4 rigid transform (rotation "
                            f"orthonormal to 1e-6, last row 0 0 0 1), got shape {t.shape}")
    u, _, vt = np.linalg.svd(t[:3, :3])
    return rigid(u @ vt, t[:3, 3])


# ---------------------------------------------------------------------------------------------
# initialisation
# ---------------------------------------------------------------------------------------------


def _rotation_mean(rotations: np.ndarray) -> np.ndarray:
    """Chordal L2 mean: the rotation nearest (Frobenius) to the mean matrix."""
    u, _, vt = np.linalg.svd(rotations.mean(axis=0))
    r = u @ vt
    if np.linalg.det(r) < 0:
        r = u @ np.diag([1.0, 1.0, -1.0]) @ vt
    return r


def robust_pose_mean(poses: np.ndarray) -> np.ndarray:
    """A robust mean of 4x4 poses (V, 4, 4): the medoid (least median distance to the others,
    angle plus metres), then the chordal mean rotation and mean translation of the poses
    within 3 x the median distance of the medoid (and within 1e-9 of it)."""
    rot, trans = poses[:, :3, :3], poses[:, :3, 3]
    rel = np.einsum("aij,bkj->abik", rot, rot)  # R_a R_b^T
    cos = np.clip((np.einsum("abii->ab", rel) - 1.0) / 2.0, -1.0, 1.0)
    dist = np.arccos(cos) + np.linalg.norm(trans[:, None] - trans[None], axis=2)
    medoid = int(np.argmin(np.median(dist, axis=1)))
    keep = dist[medoid] <= 3.0 * np.median(dist[medoid]) + 1e-9
    return rigid(_rotation_mean(rot[keep]), trans[keep].mean(axis=0))


def _observation_pose(obs: RigObservation, camera: CameraModelBase) -> np.ndarray | None:
    """T_camk_target from the plane-to-ray DLT on the seen corners that unproject."""
    seen = np.all(np.isfinite(obs.image_points), axis=1)
    rays, valid = camera.unproject(obs.image_points[seen])
    if valid.sum() < MIN_SEEN:
        return None
    return pose_from_rays(obs.object_points[seen][valid], rays[valid])


def _links(obs_by_cam: list[dict[tuple, RigObservation]]) -> list[set[int]]:
    """Per camera, the cameras it shares a board view with."""
    n = len(obs_by_cam)
    out: list[set[int]] = [set() for _ in range(n)]
    for a in range(n):
        for b in range(a + 1, n):
            if set(obs_by_cam[a]) & set(obs_by_cam[b]):
                out[a].add(b)
                out[b].add(a)
    return out


def _check_connected(names: list[str], obs_by_cam: list[dict[tuple, RigObservation]]) -> None:
    links = _links(obs_by_cam)
    reached, todo = {0}, [0]
    while todo:
        for b in links[todo.pop()] - reached:
            reached.add(b)
            todo.append(b)
    lost = [names[k] for k in range(len(names)) if k not in reached]
    if lost:
        raise RigConnectivityError(
            f"camera(s) {', '.join(map(repr, lost))}: unobservable extrinsic: no chain of "
            f"board views (the same target at the same rig pose, >= {MIN_SEEN} corners seen "
            f"by both cameras) links them to the reference camera {names[0]!r}")


def _reprojection_rms(camera: CameraModelBase, t_cam_target: np.ndarray,
                      obs: RigObservation) -> float:
    """RMS (pixels) of one observation's seen corners under a pose; inf where a corner does
    not project."""
    seen = np.all(np.isfinite(obs.image_points), axis=1)
    pts = obs.object_points[seen] @ t_cam_target[:3, :3].T + t_cam_target[:3, 3]
    uv, valid = camera.project(pts)
    if not valid.all():
        return math.inf
    return float(np.sqrt(np.mean(np.sum((uv - obs.image_points[seen]) ** 2, axis=1))))


def _score(camera: CameraModelBase, t_cam0_camk: np.ndarray,
           tests: list[tuple[np.ndarray, RigObservation]]) -> float:
    """Median over ``tests`` (T_cam0_target, camera k's observation of it) of the RMS with
    camera k at ``t_cam0_camk``: a hypothesis' support, robust to bad board poses."""
    inv = invert(t_cam0_camk)
    return float(np.median([_reprojection_rms(camera, inv @ board, obs)
                            for board, obs in tests]))


def _initial_extrinsics(names: list[str], models: list[CameraModelBase],
                        obs_by_cam: list[dict[tuple, RigObservation]],
                        pose_by_cam: list[dict[tuple, np.ndarray]],
                        given: dict[int, np.ndarray]) -> list[np.ndarray]:
    """T_cam0_camk per camera: given ones kept, the others placed one by one (the camera with
    the most shared board views with placed cameras first).

    Each shared board view g (with placed camera j) gives a hypothesis
    T_cam0_camj T_camj_target T_camk_target^-1; a partial view's plane-to-ray pose can be far
    off (a few corners at the image's rim), so each hypothesis is scored by the median
    reprojection RMS of camera k's other shared views (:func:`_score`) and the robust mean of
    those within 2 x the best score + 1 px is taken.
    """
    placed = {0: np.eye(4), **given}
    while len(placed) < len(names):
        best, best_pairs = -1, []
        for k in range(len(names)):
            if k in placed:
                continue
            pairs = [(j, g) for g in pose_by_cam[k] for j in placed if g in pose_by_cam[j]]
            if len(pairs) > len(best_pairs):
                best, best_pairs = k, pairs
        if best < 0:
            lost = [names[k] for k in range(len(names)) if k not in placed]
            raise RigConnectivityError(
                f"camera(s) {', '.join(map(repr, lost))}: no initial extrinsic: no board view "
                "they share with a placed camera could be posed (plane-to-ray DLT); give "
                "initial_extrinsics or initial_board_poses")
        k = best
        hypotheses = np.stack([placed[j] @ pose_by_cam[j][g] @ invert(pose_by_cam[k][g])
                               for j, g in best_pairs])
        tests = [(placed[j] @ pose_by_cam[j][g], obs_by_cam[k][g]) for j, g in best_pairs]
        scores = np.array([_score(models[k], h, tests) for h in hypotheses])
        good = scores <= 2.0 * scores.min() + 1.0
        placed[k] = robust_pose_mean(hypotheses[good]) if np.isfinite(scores.min()) \
            else robust_pose_mean(hypotheses)
    return [placed[k] for k in range(len(names))]


def _initial_boards(models: list[CameraModelBase], obs_by_cam: list[dict[tuple, RigObservation]],
                    pose_by_cam: list[dict[tuple, np.ndarray]], extrinsics: list[np.ndarray]
                    ) -> dict[tuple, np.ndarray]:
    """T_cam0_target per board view: of the cameras' plane-to-ray poses carried into cam0's
    frame, the one with the least RMS over every camera's observation of that view."""
    boards: dict[tuple, np.ndarray] = {}
    for g in sorted({g for d in obs_by_cam for g in d}, key=repr):
        seers = [k for k in range(len(models)) if g in obs_by_cam[k]]
        options = [extrinsics[k] @ pose_by_cam[k][g] for k in seers if g in pose_by_cam[k]]
        if not options:
            continue

        def rms(board: np.ndarray, g: tuple = g, seers: list[int] = seers) -> float:
            sq = [_reprojection_rms(models[k], invert(extrinsics[k]) @ board,
                                    obs_by_cam[k][g]) for k in seers]
            return float(np.sqrt(np.mean(np.square(sq))))

        boards[g] = min(options, key=rms)
    return boards


# ---------------------------------------------------------------------------------------------
# the problem
# ---------------------------------------------------------------------------------------------


def _central(fn: Callable[[np.ndarray], np.ndarray], plus: np.ndarray, minus: np.ndarray,
             centre: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(f(plus) - f(minus)) / (2 h), one-sided where a side is NaN (outside the valid region);
    ``fn`` maps stacked inputs to pixels with NaN where invalid."""
    fp, fm = fn(plus), fn(minus)
    central = (fp - fm) / (2.0 * step)
    forward = (fp - centre) / step
    backward = (centre - fm) / step
    out = np.where(np.isfinite(central), central, np.where(np.isfinite(forward), forward,
                                                            backward))
    return np.nan_to_num(out)


class _CameraBlock:
    """One camera's corners (sorted by board view) and its model."""

    def __init__(self, camera: CameraModelBase, free: tuple[str, ...], obj: np.ndarray,
                 img: np.ndarray, group: np.ndarray, obs_of_point: np.ndarray):
        order = np.argsort(group, kind="stable")
        self.cls = type(camera)
        self.width, self.height = camera.width, camera.height
        self.free = np.array([camera.PARAMETER_NAMES.index(n) for n in free], dtype=int)
        self.obj, self.img = obj[order], img[order]
        self.group, self.obs = group[order], obs_of_point[order]
        self.starts = np.flatnonzero(np.r_[True, self.group[1:] != self.group[:-1]])
        self.groups = self.group[self.starts]
        self.analytic = self.cls is UnifiedCamera

    def keep(self, mask: np.ndarray) -> None:
        self.obj, self.img, self.group, self.obs = (a[mask] for a in (
            self.obj, self.img, self.group, self.obs))
        self.starts = np.flatnonzero(np.r_[True, self.group[1:] != self.group[:-1]])
        self.groups = self.group[self.starts]

    def project(self, params: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Pixels with NaN where invalid."""
        return self.cls.PROJECT(params, points)[0]

    def in_range(self, params: np.ndarray) -> bool:
        try:
            self.cls.from_params(params, self.width, self.height)
        except CameraParameterError:
            return False
        return True

    def jacobians(self, params: np.ndarray, points: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pixels (m, 2), d(u, v)/dP (m, 2, 3), d(u, v)/d(free params) (m, 2, n_free))."""
        uv = self.project(params, points)
        if self.analytic:
            _, d_point, d_params = project_with_jacobians(params, points)
            return uv, d_point, d_params[:, :, self.free]
        m = len(points)
        h = POINT_STEP * np.linalg.norm(points, axis=1)  # (m,)
        offsets = np.eye(3)[:, None, :] * h[None, :, None]  # (3, m, 3)
        d_point = _central(lambda p: self.project(params, p.reshape(-1, 3)).reshape(3, m, 2),
                           points[None] + offsets, points[None] - offsets, uv[None],
                           h[None, :, None]).transpose(1, 2, 0)
        d_params = np.zeros((m, 2, len(self.free)))
        for col, j in enumerate(self.free):
            step = PARAM_STEP * max(abs(params[j]), 1.0)
            plus, minus = params.copy(), params.copy()
            plus[j] += step
            minus[j] -= step
            d_params[:, :, col] = _central(lambda q: self.project(q, points), plus, minus, uv,
                                           np.float64(step))
        return uv, d_point, d_params


@dataclass
class _State:
    params: list[np.ndarray]  # per camera, every parameter
    ext_r: np.ndarray  # (K, 3, 3) R_cam0_camk
    ext_c: np.ndarray  # (K, 3) camk's centre in cam0's frame
    board_r: np.ndarray  # (G, 3, 3) R_cam0_target
    board_t: np.ndarray  # (G, 3)


class _Rig:
    """The stacked problem: per camera its corners, the layout of the global unknowns."""

    def __init__(self, blocks: list[_CameraBlock], n_groups: int):
        self.blocks = blocks
        self.n_groups = n_groups
        offset = 0
        self.intr_index = []
        for block in blocks:
            self.intr_index.append(np.arange(offset, offset + len(block.free)))
            offset += len(block.free)
        self.ext_index: list[np.ndarray] = [np.zeros(0, dtype=int)]
        for _ in blocks[1:]:
            self.ext_index.append(np.arange(offset, offset + 6))
            offset += 6
        self.n_global = offset

    def points(self, k: int, s: _State) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P in camk's frame, Y in cam0's frame, R_g X) of camera k's corners (metres)."""
        block = self.blocks[k]
        rotated = np.einsum("pij,pj->pi", s.board_r[block.group], block.obj)
        y = rotated + s.board_t[block.group]
        return (y - s.ext_c[k]) @ s.ext_r[k], y, rotated

    def residuals(self, s: _State) -> list[np.ndarray]:
        """Per camera, projected - observed (m_k, 2), NaN where a corner left the model."""
        return [b.project(s.params[k], self.points(k, s)[0]) - b.img
                for k, b in enumerate(self.blocks)]

    def normal_equations(self, s: _State, loss: str, f_scale: float
                         ) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, np.ndarray,
                                    np.ndarray, np.ndarray]:
        """(residuals, A, B (G, n, 6), C (G, 6, 6), g_global, g_board (G, 6)) with the
        loss's weights rho'((r / C)^2) at ``s`` (the module docstring's blocks)."""
        n, g = self.n_global, self.n_groups
        a, b_mat = np.zeros((n, n)), np.zeros((g, n, 6))
        c, g_glob, g_board = np.zeros((g, 6, 6)), np.zeros(n), np.zeros((g, 6))
        res = []
        for k, block in enumerate(self.blocks):
            pts, y, rotated = self.points(k, s)
            uv, d_point, d_params = block.jacobians(s.params[k], pts)
            r = uv - block.img
            res.append(r)
            _, w = loss_rho(loss, (r / f_scale) ** 2)
            dr = d_point @ s.ext_r[k].T  # D R_k^T: (m, 2, 3)
            j_board = np.concatenate([dr @ -skew(rotated), dr], axis=2)
            parts = [d_params]
            if k:
                parts.append(np.concatenate([dr @ skew(y - s.ext_c[k]), -dr], axis=2))
            j_glob = np.concatenate(parts, axis=2)
            idx = np.concatenate([self.intr_index[k], self.ext_index[k]])
            wj_glob, wj_board = j_glob * w[:, :, None], j_board * w[:, :, None]
            a[np.ix_(idx, idx)] += np.einsum("mki,mkj->ij", wj_glob, j_glob)
            g_glob[idx] += np.einsum("mki,mk->i", wj_glob, r)
            per_view = block.groups
            b_mat[per_view[:, None], idx[None, :]] += np.add.reduceat(
                np.einsum("mki,mkj->mij", wj_glob, j_board), block.starts, axis=0)
            c[per_view] += np.add.reduceat(np.einsum("mki,mkj->mij", wj_board, j_board),
                                           block.starts, axis=0)
            g_board[per_view] += np.add.reduceat(np.einsum("mki,mk->mi", wj_board, r),
                                                 block.starts, axis=0)
        return res, a, b_mat, c, g_glob, g_board

    def apply(self, s: _State, d_glob: np.ndarray, d_board: np.ndarray) -> _State:
        """The state after a step (rotations updated from the left, module docstring)."""
        params = []
        for k, block in enumerate(self.blocks):
            p = s.params[k].copy()
            p[block.free] += d_glob[self.intr_index[k]]
            params.append(p)
        ext_r, ext_c = s.ext_r.copy(), s.ext_c.copy()
        for k in range(1, len(self.blocks)):
            d = d_glob[self.ext_index[k]]
            ext_r[k] = rodrigues(d[:3]) @ ext_r[k]
            ext_c[k] = ext_c[k] + d[3:]
        return _State(params, ext_r, ext_c, rodrigues(d_board[:, :3]) @ s.board_r,
                      s.board_t + d_board[:, 3:])

    def cost(self, s: _State, loss: str, f_scale: float) -> tuple[float, list[np.ndarray]]:
        """(0.5 sum C^2 rho((r / C)^2), residuals); inf when a parameter leaves its model's
        range or a corner leaves the valid region."""
        if not all(b.in_range(s.params[k]) for k, b in enumerate(self.blocks)):
            return math.inf, []
        res = self.residuals(s)
        total = 0.0
        for r in res:
            if not np.all(np.isfinite(r)):
                return math.inf, res
            rho, _ = loss_rho(loss, (r / f_scale) ** 2)
            total += 0.5 * f_scale**2 * float(np.sum(rho))
        return total, res

    def solve(self, s: _State, loss: str, f_scale: float, tolerance: float,
              max_iterations: int, progress: Callable[[RigIteration], None] | None
              ) -> tuple[_State, list[np.ndarray], float, int, bool]:
        """Levenberg-Marquardt from ``s`` (stops as :meth:`bundle.Bundle.solve`)."""
        cost, res = self.cost(s, loss, f_scale)
        n_corners = sum(len(b.img) for b in self.blocks)
        lam, nu = 1e-3, 2.0
        iterations, converged = 0, False
        while iterations < max_iterations:
            iterations += 1
            res, a, b_mat, c, g_glob, g_board = self.normal_equations(s, loss, f_scale)
            if not (np.all(np.isfinite(a)) and np.all(np.isfinite(c))):
                break
            damping = np.concatenate([np.maximum(np.diag(a), DIAG_FLOOR),
                                      np.maximum(np.einsum("gii->gi", c), DIAG_FLOOR).ravel()])
            gradient = np.concatenate([g_glob, g_board.ravel()])
            improved = False
            while lam <= MAX_LAMBDA:
                d_glob, d_board = Bundle.damped_step(a, b_mat, c, g_glob, g_board, lam)
                trial = self.apply(s, d_glob, d_board)
                new_cost, new_res = self.cost(trial, loss, f_scale)
                if math.isfinite(new_cost) and new_cost < cost:
                    step = np.concatenate([d_glob, d_board.ravel()])
                    predicted = 0.5 * float(step @ (lam * damping * step) - step @ gradient)
                    gain = (cost - new_cost) / max(predicted, 1e-300)
                    lam *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
                    nu = 2.0
                    scale = (sum(float(np.linalg.norm(p)) for p in s.params)
                             + float(np.linalg.norm(s.ext_c)) + float(np.linalg.norm(s.board_t)))
                    small_step = np.linalg.norm(step) <= tolerance * (scale + tolerance)
                    small_gain = cost - new_cost <= tolerance * cost
                    s, res, cost = trial, new_res, new_cost
                    improved = True
                    converged = bool(small_step or small_gain)
                    break
                lam *= nu
                nu *= 2.0
            if progress is not None:
                sq = sum(float(np.sum(r * r)) for r in res)
                progress(RigIteration(iterations, cost, math.sqrt(sq / max(n_corners, 1)),
                                      lam))
            if not improved:
                converged = True  # no step lowers the cost: a minimum to rounding
                break
            if converged:
                break
        return s, res, cost, iterations, converged

    def covariance(self, s: _State) -> tuple[np.ndarray | None, float, int, int]:
        """(s^2 S^-1 over the globals or None where S is singular, s^2, m, n) at ``s``,
        H = J^T J (no loss weights), s^2 = SSR / max(m - n, 1)."""
        res, a, b_mat, c, _, _ = self.normal_equations(s, "linear", 1.0)
        m = 2 * sum(len(r) for r in res)
        n = self.n_global + 6 * self.n_groups
        s2 = sum(float(np.sum(r * r)) for r in res) / max(m - n, 1)
        try:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                c_inv = np.linalg.inv(c)
                schur = a - np.einsum("gij,gjk,glk->il", b_mat, c_inv, b_mat)
                scale = 1.0 / np.sqrt(np.maximum(np.diag(schur), 1e-300))
                inv = np.linalg.inv(schur * scale[:, None] * scale[None, :])
                cov = s2 * inv * scale[:, None] * scale[None, :]
        except np.linalg.LinAlgError:
            return None, s2, m, n
        if not np.all(np.isfinite(cov)):
            return None, s2, m, n
        return cov, s2, m, n


# ---------------------------------------------------------------------------------------------
# the entry
# ---------------------------------------------------------------------------------------------


def _check_settings(loss: str, f_scale: float, tolerance: float, max_iterations: int) -> None:
    if loss not in LOSS_NAMES:
        raise RigInputError(f"loss: must be one of {', '.join(LOSS_NAMES)}, got {loss!r}")
    for name, value in (("f_scale", f_scale), ("tolerance", tolerance)):
        if (isinstance(value, bool) or not isinstance(value, int | float)
                or not math.isfinite(value) or value <= 0):
            raise RigInputError(f"{name}: must be a finite number > 0, got {value!r}")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int) \
            or max_iterations < 1:
        raise RigInputError(f"max_iterations: must be an integer >= 1, got {max_iterations!r}")


def _given_extrinsics(names: list[str], initial: Mapping[str, np.ndarray] | None
                      ) -> dict[int, np.ndarray]:
    if initial is None:
        return {}
    if not isinstance(initial, Mapping):
        raise RigInputError("initial_extrinsics: expected a mapping camera -> T_cam0_camk 4x4")
    out = {}
    for name, value in initial.items():
        if name not in names:
            raise RigInputError(f"initial_extrinsics: unknown camera {name!r}; cameras: "
                                f"{', '.join(names)}")
        t = _rigid_matrix(f"initial_extrinsics[{name!r}]", value)
        if names.index(name) == 0:
            if not np.allclose(t, np.eye(4), atol=1e-12):
                raise RigInputError(f"initial_extrinsics[{name!r}]: the reference camera's "
                                    "T_cam0_cam0 must be the identity")
            continue
        out[names.index(name)] = t
    return out


def _initial_poses(observations: list[RigObservation], cams: list[tuple[str, CameraModelBase]],
                   given: Mapping[tuple[Hashable, str, Hashable], np.ndarray] | None
                   ) -> dict[tuple[Hashable, str, Hashable], np.ndarray]:
    """T_camk_target per observation: the given one, else the plane-to-ray DLT with the
    camera's initial intrinsics (planar targets only); observations with neither are absent."""
    keys = {(o.pose, o.camera, o.target) for o in observations}
    if given is not None and not isinstance(given, Mapping):
        raise RigInputError("initial_board_poses: expected a mapping (pose, camera, target) -> "
                            "T_camk_target 4x4")
    out = {}
    for key, value in (given or {}).items():
        if key not in keys:
            raise RigInputError(f"initial_board_poses: {key!r} is no observation's "
                                "(pose, camera, target)")
        out[key] = _rigid_matrix(f"initial_board_poses[{key!r}]", value)
    models = dict(cams)
    for obs in observations:
        key = (obs.pose, obs.camera, obs.target)
        if key in out or np.max(np.abs(obs.object_points[:, 2])) > PLANAR_TOLERANCE:
            continue
        pose = _observation_pose(obs, models[obs.camera])
        if pose is not None:
            out[key] = pose
    return out


def calibrate_rig(
        cameras: Mapping[str, CameraModelBase] | Sequence[tuple[str, CameraModelBase]],
        observations: Sequence[RigObservation] | Mapping[
            tuple[Hashable, str, Hashable], tuple[np.ndarray, np.ndarray]],
        *, free_intrinsics: bool | Mapping[str, bool | Sequence[str]] = True,
        initial_extrinsics: Mapping[str, np.ndarray] | None = None,
        initial_board_poses: Mapping[tuple[Hashable, str, Hashable], np.ndarray] | None = None,
        loss: str = "linear", f_scale: float = 1.0, tolerance: float = 1e-14,
        max_iterations: int = 200,
        progress: Callable[[RigIteration], None] | None = None) -> RigSolution:
    """Calibrate a rig (module docstring): cameras' intrinsics, T_cam0_camk, board poses.

    ``cameras``: (name, initial camera) in order, the first the reference cam0 (a mapping keeps
    its order). ``observations``: :class:`RigObservation` s, or a mapping
    (pose, camera, target) -> (object_points, image_points). ``free_intrinsics``: True (every
    parameter of every camera free), False (all fixed), or per camera True / False / parameter
    names (cameras it does not name are fixed). ``initial_extrinsics``: T_cam0_camk for any
    cameras (the others from shared board views: the robust mean of
    T_cam0_camj T_camj_target T_camk_target^-1); ``initial_board_poses``: T_camk_target per
    observation (e.g. a mono calibration's poses; else the plane-to-ray DLT on the corners'
    unprojected rays, planar targets z = 0 only). ``loss`` / ``f_scale`` (pixels): the robust
    loss; ``tolerance``: relative cost / step; ``progress`` is called after every iteration.

    Raises :class:`RigInputError` (one line naming the field) on bad input and
    :class:`RigConnectivityError` naming the cameras whose extrinsic is unobservable.
    """
    cams = _camera_list(cameras)
    names = [n for n, _ in cams]
    obs_all = _observation_list(observations, names)
    free = _free_lists(cams, free_intrinsics)
    _check_settings(loss, f_scale, tolerance, max_iterations)
    if progress is not None and not callable(progress):
        raise RigInputError("progress: must be callable (it is given a RigIteration)")
    given_ext = _given_extrinsics(names, initial_extrinsics)

    ignored: list[tuple[Hashable, str, Hashable, str]] = []
    usable = []
    for obs in obs_all:
        seen = int(np.all(np.isfinite(obs.image_points), axis=1).sum())
        if seen < MIN_SEEN:
            ignored.append((obs.pose, obs.camera, obs.target,
                            f"{seen} seen corner(s), fewer than {MIN_SEEN}"))
        else:
            usable.append(obs)
    poses = _initial_poses(usable, cams, initial_board_poses)
    by_cam = _by_camera(names, usable)
    _check_connected(names, by_cam)
    pose_by_cam = [{g: poses[(g[0], names[k], g[1])] for g in by_cam[k]
                    if (g[0], names[k], g[1]) in poses} for k in range(len(names))]
    models = [c for _, c in cams]
    extrinsics = _initial_extrinsics(names, models, by_cam, pose_by_cam, given_ext)
    board = _initial_boards(models, by_cam, pose_by_cam, extrinsics)
    group_keys = sorted(board, key=repr)
    kept = []
    for obs in usable:
        if (obs.pose, obs.target) in board:
            kept.append(obs)
        else:
            ignored.append((obs.pose, obs.camera, obs.target,
                            "no initial pose for its board view (no camera could pose it)"))
    by_cam = _by_camera(names, kept)
    _check_connected(names, by_cam)
    group_of = {g: i for i, g in enumerate(group_keys)}
    obs_keys = [(o.pose, o.camera, o.target) for o in kept]

    blocks = []
    for name, camera in cams:
        mine = [(i, o) for i, o in enumerate(kept) if o.camera == name]
        obj, img, grp, idx = [], [], [], []
        for i, o in mine:
            seen = np.all(np.isfinite(o.image_points), axis=1)
            obj.append(o.object_points[seen])
            img.append(o.image_points[seen])
            grp.append(np.full(int(seen.sum()), group_of[(o.pose, o.target)]))
            idx.append(np.full(int(seen.sum()), i))
        blocks.append(_CameraBlock(camera, free[name], np.concatenate(obj), np.concatenate(img),
                                   np.concatenate(grp), np.concatenate(idx)))
    rig = _Rig(blocks, len(group_keys))
    state = _State(params=[c.params() for _, c in cams],
                   ext_r=np.stack([t[:3, :3] for t in extrinsics]),
                   ext_c=np.stack([t[:3, 3] for t in extrinsics]),
                   board_r=np.stack([board[g][:3, :3] for g in group_keys]),
                   board_t=np.stack([board[g][:3, 3] for g in group_keys]))
    dropped = {}
    for k, r in enumerate(rig.residuals(state)):
        ok = np.all(np.isfinite(r), axis=1)
        dropped[names[k]] = int((~ok).sum())
        if not ok.any():
            raise RigInputError(f"cameras[{names[k]!r}]: none of its corners projects into the "
                                "model's valid region at the initial values")
        if not ok.all():
            blocks[k].keep(ok)

    state, res, cost, iterations, converged = rig.solve(state, loss, f_scale, tolerance,
                                                        max_iterations, progress)
    return _solution(rig, state, res, cost, iterations, converged, cams, free, group_keys,
                     obs_keys, ignored, dropped)


def _by_camera(names: list[str], observations: list[RigObservation]
               ) -> list[dict[tuple, RigObservation]]:
    """Per camera, board view (pose, target) -> its observation; a camera with none is an
    error naming it."""
    out: list[dict[tuple, RigObservation]] = [{} for _ in names]
    for obs in observations:
        out[names.index(obs.camera)][(obs.pose, obs.target)] = obs
    for name, d in zip(names, out, strict=True):
        if not d:
            raise RigInputError(f"cameras[{name!r}]: no usable observation (at least one "
                                f"with >= {MIN_SEEN} seen corners and a posable board view)")
    return out


def _solution(rig: _Rig, state: _State, res: list[np.ndarray], cost: float, iterations: int,
              converged: bool, cams: list[tuple[str, CameraModelBase]],
              free: dict[str, tuple[str, ...]], group_keys: list[tuple],
              obs_keys: list[tuple], ignored: list, dropped: dict[str, int]) -> RigSolution:
    names = [n for n, _ in cams]
    cameras = {n: type(c).from_params(state.params[k], c.width, c.height)
               for k, (n, c) in enumerate(cams)}
    extrinsics = {n: rigid(state.ext_r[k], state.ext_c[k]) for k, n in enumerate(names)}
    boards = {g: rigid(state.board_r[i], state.board_t[i]) for i, g in enumerate(group_keys)}
    rms = {n: float(np.sqrt(np.mean(np.sum(r * r, axis=1)))) for n, r in zip(names, res,
                                                                              strict=True)}
    sq = np.zeros(len(obs_keys))
    count = np.zeros(len(obs_keys))
    for block, r in zip(rig.blocks, res, strict=True):
        sq += np.bincount(block.obs, weights=np.sum(r * r, axis=1), minlength=len(obs_keys))
        count += np.bincount(block.obs, minlength=len(obs_keys))
    per_obs = {key: float(np.sqrt(sq[i] / count[i])) if count[i] else math.nan
               for i, key in enumerate(obs_keys)}
    cov, s2, m, n = rig.covariance(state)
    intrinsic_index = {name: rig.intr_index[k] for k, name in enumerate(names)}
    extrinsic_index = {name: rig.ext_index[k] for k, name in enumerate(names) if k}
    ext_cov, rot_std, trans_std, intr_std = {}, {}, {}, {}
    for k, name in enumerate(names):
        if k == 0:
            block = np.zeros((6, 6))
        elif cov is None:
            block = np.full((6, 6), np.nan)
        else:
            idx = rig.ext_index[k]
            block = cov[np.ix_(idx, idx)]
        ext_cov[name] = block
        rot_std[name], trans_std[name] = _stds(block) if np.all(np.isfinite(block)) \
            else (math.nan, math.nan)
        diag = (np.sqrt(np.clip(np.diag(cov)[rig.intr_index[k]], 0, None)) if cov is not None
                else np.full(len(free[name]), np.nan))
        intr_std[name] = dict(zip(free[name], diag.tolist(), strict=True))
    return RigSolution(reference=names[0], cameras=cameras, extrinsics=extrinsics,
                       board_poses=boards, rms_px=rms, observation_rms_px=per_obs, free=free,
                       covariance=cov, intrinsic_index=intrinsic_index,
                       extrinsic_index=extrinsic_index, extrinsic_covariance=ext_cov,
                       rotation_std_deg=rot_std, translation_std_mm=trans_std,
                       intrinsic_std=intr_std, residual_variance=s2, n_residuals=m,
                       n_unknowns=n, cost=cost, iterations=iterations, converged=converged,
                       ignored=ignored, dropped_corners=dropped)
