"""The rig bundle adjustment on exact and noisy synthetic projections (no rendering): a
T265-like kb4 stereo pair and a four-camera double-sphere surround rig, a planar grid."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from omnisynth.core.geometry import (
    invert,
    rigid,
    rodrigues,
    rotation_error_deg,
)
from omnisynth.render.cameras import DoubleSphereCamera, KannalaBrandtCamera
from omnisynth.validate.solver.rig import (
    RigConnectivityError,
    RigInputError,
    RigObservation,
    calibrate_rig,
    relative_pose_jacobian,
    robust_pose_mean,
)

# -- the synthetic rigs -------------------------------------------------------------------------

GRID = np.stack([g.ravel() for g in np.meshgrid(np.arange(8) * 0.04, np.arange(6) * 0.04)]
                + [np.zeros(48)], axis=1)  # 8 x 6 corners, 4 cm apart, z = 0 (metres)

STEREO = [  # Intel RealSense T265-like: 848 x 800, kb4, fx ~ 286, 6.4 cm baseline
    ("left", KannalaBrandtCamera(848, 800, 286.2, 286.4, 424.5, 399.8,
                                 -0.0078, 0.0425, -0.0405, 0.0077)),
    ("right", KannalaBrandtCamera(848, 800, 285.9, 286.0, 421.3, 402.1,
                                  -0.0069, 0.0411, -0.0388, 0.0071)),
]
STEREO_EXT = {"left": np.eye(4),
              "right": rigid(rodrigues(np.array([0.003, -0.004, 0.002])),
                             np.array([0.064, 0.0005, -0.0003]))}


def _yaw(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


SURROUND = [(f"cam{k}", DoubleSphereCamera(640, 640, 190.0 + k, 189.5 + 0.5 * k, 320.3 - k,
                                           319.1 + k, -0.2 + 0.01 * k, 0.6 - 0.005 * k))
            for k in range(4)]
"""Four fisheyes (about 200 degrees each) looking out every 90 degrees, 5 cm from the centre."""
SURROUND_EXT = {
    f"cam{k}": rigid(_yaw(90 * k) @ rodrigues(np.array([0.002, -0.003, 0.001]) * (k > 0)),
                     0.05 * (np.array([np.sin(np.radians(90 * k)), 0, np.cos(np.radians(90 * k))])
                             - [0, 0, 1]) + [0, 0.001 * k, 0])
    for k in range(4)}


def _board(rng: np.random.Generator, azimuth_deg: float, elevation_deg: float, distance: float,
           centre: np.ndarray) -> np.ndarray:
    """T_cam0_target of the grid at a direction and distance from ``centre`` (cam0 frame),
    facing it, tilted by up to about 40 degrees."""
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    z = np.array([np.sin(a) * np.cos(e), -np.sin(e), np.cos(a) * np.cos(e)])
    x = np.cross([0.0, -1.0, 0.0], z)
    x /= np.linalg.norm(x)
    r = np.stack([x, np.cross(z, x), z], axis=1) @ rodrigues(rng.normal(size=3) * np.radians(20))
    return rigid(r, centre + distance * z - r @ GRID.mean(axis=0))


def stereo_boards(seed: int = 1, n: int = 12) -> dict[int, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {i: _board(rng, rng.uniform(-55, 55), rng.uniform(-45, 45), rng.uniform(0.4, 0.9),
                      np.zeros(3)) for i in range(n)}


def surround_boards(seed: int = 2, n: int = 16) -> dict[int, np.ndarray]:
    """Half the boards on the seams between neighbouring cameras, half straight ahead of one."""
    rng = np.random.default_rng(seed)
    centre = np.array([0.0, 0.0, -0.05])
    return {i: _board(rng, (45 if i < n // 2 else 0) + 90 * (i % 4) + rng.uniform(-10, 10),
                      rng.uniform(-20, 20), rng.uniform(0.5, 0.9), centre) for i in range(n)}


def observe(cams, extrinsics, boards, sigma: float = 0.0, seed: int = 0
            ) -> list[RigObservation]:
    """Exact projections (the truth corners) plus Gaussian noise of ``sigma`` px; corners
    outside the image or the model NaN; observations with fewer than 4 seen corners left out."""
    rng = np.random.default_rng(seed)
    out = []
    for pose, t_cam0_target in boards.items():
        for name, cam in cams:
            t = invert(extrinsics[name]) @ t_cam0_target
            uv, valid = cam.project(GRID @ t[:3, :3].T + t[:3, 3])
            valid &= cam.in_image(uv)
            if valid.sum() < 4:
                continue
            img = uv + sigma * rng.normal(size=uv.shape)
            img[~valid] = np.nan
            out.append(RigObservation(pose, name, "board", GRID, img))
    return out


def perturbed(cams, rng: np.random.Generator, relative: float = 0.01):
    """Every parameter times (1 + N(0, relative))."""
    return [(n, type(c).from_params(c.params() * (1 + relative * rng.normal(size=c.params().size)),
                                    c.width, c.height)) for n, c in cams]


def perturbed_extrinsics(extrinsics, rng: np.random.Generator, deg: float = 3.0,
                         metres: float = 0.02):
    """Each T_cam0_camk (k >= 1) rotated by ``deg`` about a random axis, moved by ``metres``."""
    out = {}
    for k, (name, t) in enumerate(extrinsics.items()):
        if k:
            axis = rng.normal(size=3)
            step = rng.normal(size=3)
            out[name] = rigid(rodrigues(axis / np.linalg.norm(axis) * np.radians(deg)) @ t[:3, :3],
                              t[:3, 3] + metres * step / np.linalg.norm(step))
    return out


def extrinsic_errors(sol, truth) -> dict[str, tuple[float, float]]:
    """Per camera (rotation error in degrees, translation error in mm) of T_cam0_camk."""
    return {n: (rotation_error_deg(t[:3, :3], sol.extrinsics[n][:3, :3]),
                1000 * float(np.linalg.norm(t[:3, 3] - sol.extrinsics[n][:3, 3])))
            for n, t in truth.items()}


def rotation_log(r: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation below pi: v = vee(R - R^T) / 2 = sin(a) k, a by atan2 (exact
    to rounding for tiny angles, where cv2.Rodrigues returns 0 below 1e-5 rad)."""
    v = 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    sin = np.linalg.norm(v)
    angle = np.arctan2(sin, (np.trace(r) - 1.0) / 2.0)
    return v * (angle / sin) if sin > 0 else v


def error_vector(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(e, dt): rotation error from the left, log(R_est R_true^T), and translation error,
    the solver's covariance parametrisation."""
    return np.r_[rotation_log(estimate[:3, :3] @ truth[:3, :3].T),
                 estimate[:3, 3] - truth[:3, 3]]


# -- exact corners ------------------------------------------------------------------------------

TRUTH_DEG, TRUTH_MM = 1e-4, 1e-3  # the brief's bounds for exact corners
INTRINSIC_REL = 1e-9  # exact data converge to rounding: far below this


def _assert_exact(sol, cams, truth):
    for name, (deg, mm) in extrinsic_errors(sol, truth).items():
        assert deg < TRUTH_DEG and mm < TRUTH_MM, (name, deg, mm)
    for name, cam in cams:
        rel = np.abs(sol.cameras[name].params() - cam.params()) / np.maximum(
            np.abs(cam.params()), 1.0)
        assert rel.max() < INTRINSIC_REL, (name, rel)
    assert max(sol.rms_px.values()) < 1e-8
    assert sol.converged


def test_stereo_exact_corners_recover_extrinsics_and_intrinsics_from_perturbed_start():
    rng = np.random.default_rng(7)
    obs = observe(STEREO, STEREO_EXT, stereo_boards())
    start = perturbed(STEREO, rng)
    ext = perturbed_extrinsics(STEREO_EXT, rng)
    assert rotation_error_deg(STEREO_EXT["right"][:3, :3], ext["right"][:3, :3]) > 2.9
    assert np.linalg.norm(STEREO_EXT["right"][:3, 3] - ext["right"][:3, 3]) > 0.019
    sol = calibrate_rig(start, obs, initial_extrinsics=ext)
    _assert_exact(sol, STEREO, STEREO_EXT)
    assert sol.reference == "left" and np.array_equal(sol.extrinsics["left"], np.eye(4))
    assert set(sol.board_poses) == {(p, "board") for p in range(12)}


def test_stereo_without_initial_extrinsics_initialises_from_board_views():
    obs = observe(STEREO, STEREO_EXT, stereo_boards())
    sol = calibrate_rig(perturbed(STEREO, np.random.default_rng(8)), obs)
    _assert_exact(sol, STEREO, STEREO_EXT)
    for (pose, _target), t in sol.board_poses.items():
        assert rotation_error_deg(stereo_boards()[pose][:3, :3], t[:3, :3]) < TRUTH_DEG


def _surround_observations(sigma: float = 0.0, seed: int = 0) -> list[RigObservation]:
    """The surround rig with cam2's views dropped wherever cam0 sees the same board: cam2 is
    linked to cam0 only through cam1 and cam3."""
    obs = observe(SURROUND, SURROUND_EXT, surround_boards(), sigma, seed)
    cam0_poses = {o.pose for o in obs if o.camera == "cam0"}
    return [o for o in obs if not (o.camera == "cam2" and o.pose in cam0_poses)]


def test_surround_rig_solves_a_camera_linked_to_cam0_only_through_others():
    obs = _surround_observations()
    seen = {}
    for o in obs:
        seen.setdefault(o.pose, set()).add(o.camera)
    assert not any({"cam0", "cam2"} <= s for s in seen.values())  # no direct link
    assert any({"cam1", "cam2"} <= s for s in seen.values())
    rng = np.random.default_rng(9)
    sol = calibrate_rig(perturbed(SURROUND, rng), obs,
                        initial_extrinsics=perturbed_extrinsics(SURROUND_EXT, rng))
    _assert_exact(sol, SURROUND, SURROUND_EXT)
    sol = calibrate_rig(perturbed(SURROUND, rng), obs)  # chained initialisation
    _assert_exact(sol, SURROUND, SURROUND_EXT)


def test_partial_views_at_the_image_rim_do_not_spoil_the_initialisation():
    """40 board views, a third of the observations a few corners at the rim, where a
    plane-to-ray pose can be wrong by 90 degrees at 0.3 px: scored hypotheses keep them out."""
    obs = observe(SURROUND, SURROUND_EXT, surround_boards(n=40))
    assert sum(np.isfinite(o.image_points[:, 0]).sum() <= 12 for o in obs) >= 10
    sol = calibrate_rig(SURROUND, obs, free_intrinsics=False)
    _assert_exact(sol, SURROUND, SURROUND_EXT)
    assert sol.iterations < 20
    noisy = calibrate_rig(SURROUND, observe(SURROUND, SURROUND_EXT, surround_boards(n=40),
                                            SIGMA_PX, 1), free_intrinsics=False)
    for name, (_deg, mm) in extrinsic_errors(noisy, SURROUND_EXT).items():
        assert mm <= 4.0 * noisy.translation_std_mm[name], name  # 4 RMS: not a wrong minimum


def test_a_camera_sharing_no_board_view_is_named_as_unobservable():
    obs = _surround_observations()
    shared = {o.pose for o in obs if o.camera != "cam3"}
    alone = [o for o in obs if not (o.camera == "cam3" and o.pose in shared)]
    assert any(o.camera == "cam3" for o in alone)  # cam3 still has views, none shared
    with pytest.raises(RigConnectivityError, match="'cam3'.*unobservable") as err:
        calibrate_rig(SURROUND, alone)
    assert "\n" not in str(err.value) and "cam1" not in str(err.value)


# -- noise: are the predicted standard deviations honest? ---------------------------------------

SEEDS = range(10)
SIGMA_PX = 0.3
CHI2_LEVEL = 0.999
"""Two-sided: if the covariance is right, e^T Sigma^-1 e of each seed's joint extrinsic error
is chi-square with 6 (K - 1) degrees of freedom (linearisation, Gaussian noise; s^2 from
m - n > 3000 residuals is within a few percent of sigma^2), the seeds are independent, so the
sum over seeds is chi-square with 6 (K - 1) x seeds degrees of freedom. The seeds are fixed:
a correct solver fails this with probability 0.1 % over the choice of seeds, one that is off by
a factor 1.5 in sigma fails it almost surely (chi-square(60) / 2.25 ~ 27 < 31.7)."""


def _chi2_bounds(dof: int) -> tuple[float, float]:
    return (float(chi2.ppf((1 - CHI2_LEVEL) / 2, dof)),
            float(chi2.ppf(1 - (1 - CHI2_LEVEL) / 2, dof)))


def _normalised(sol, truth: dict[str, np.ndarray]) -> tuple[float, float, float]:
    """(joint e^T Sigma^-1 e over every camera k >= 1, its rotation part's mean per camera,
    its translation part's mean per camera)."""
    names = list(truth)[1:]
    err = np.concatenate([error_vector(sol.extrinsics[n], truth[n]) for n in names])
    idx = np.concatenate([sol.extrinsic_index[n] for n in names])
    joint = float(err @ np.linalg.solve(sol.covariance[np.ix_(idx, idx)], err))
    rot = trans = 0.0
    for n in names:
        e, cov = error_vector(sol.extrinsics[n], truth[n]), sol.extrinsic_covariance[n]
        rot += float(e[:3] @ np.linalg.solve(cov[:3, :3], e[:3])) / len(names)
        trans += float(e[3:] @ np.linalg.solve(cov[3:, 3:], e[3:])) / len(names)
    return joint, rot, trans


@pytest.mark.parametrize("free", [False, True])
def test_stereo_noise_errors_match_the_predicted_covariance(free):
    totals = []
    for seed in SEEDS:
        obs = observe(STEREO, STEREO_EXT, stereo_boards(), SIGMA_PX, 100 + seed)
        sol = calibrate_rig(STEREO, obs, free_intrinsics=free)
        assert abs(np.sqrt(sol.residual_variance) - SIGMA_PX) < 0.05 * SIGMA_PX
        totals.append(_normalised(sol, STEREO_EXT))
    joint = sum(t[0] for t in totals)
    lo, hi = _chi2_bounds(6 * len(SEEDS))
    assert lo < joint < hi, (joint, lo, hi)
    # per 3-vector: the mean of chi-square(3) over the seeds, each mean within its own bound
    lo3, hi3 = (b / len(SEEDS) for b in _chi2_bounds(3 * len(SEEDS)))
    for part in (1, 2):
        assert lo3 < np.mean([t[part] for t in totals]) < hi3


@pytest.mark.parametrize("free", [False, True])
def test_surround_noise_errors_and_relative_poses_match_the_prediction(free):
    """The relative pose cam1 -> cam2 with its cross terms is consistent; propagated from the
    two extrinsics' own blocks alone (cross terms dropped) it is not: their errors are
    correlated through cam0, so the naive covariance is too large (about 2 x in std here)."""
    joint_total = pair_total = naive_total = 0.0
    for seed in SEEDS:
        obs = _surround_observations(SIGMA_PX, 200 + seed)
        sol = calibrate_rig(SURROUND, obs, free_intrinsics=free)
        joint_total += _normalised(sol, SURROUND_EXT)[0]
        # cam1 -> cam2: its covariance needs the cross terms of the two extrinsics
        true_12 = invert(SURROUND_EXT["cam1"]) @ SURROUND_EXT["cam2"]
        est_12 = invert(sol.extrinsics["cam1"]) @ sol.extrinsics["cam2"]
        e = error_vector(est_12, true_12)
        pair_total += float(e @ np.linalg.solve(sol.relative_covariance("cam1", "cam2"), e))
        jac = relative_pose_jacobian(sol.extrinsics["cam1"], sol.extrinsics["cam2"])
        blocks = np.zeros((12, 12))
        blocks[:6, :6] = sol.extrinsic_covariance["cam1"]
        blocks[6:, 6:] = sol.extrinsic_covariance["cam2"]
        naive_total += float(e @ np.linalg.solve(jac @ blocks @ jac.T, e))
    lo, hi = _chi2_bounds(18 * len(SEEDS))
    assert lo < joint_total < hi, (joint_total, lo, hi)
    lo, hi = _chi2_bounds(6 * len(SEEDS))
    assert lo < pair_total < hi, (pair_total, lo, hi)
    assert naive_total < lo, (naive_total, lo)


# -- the covariance's algebra -------------------------------------------------------------------


def test_relative_pose_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    t_i = rigid(rodrigues(rng.normal(size=3)), rng.normal(size=3))
    t_j = rigid(rodrigues(rng.normal(size=3)), rng.normal(size=3))
    jac = relative_pose_jacobian(t_i, t_j)
    h = 1e-6
    for col in range(12):
        d = np.zeros(12)
        d[col] = h
        moved = [rigid(rodrigues(d[6 * s: 6 * s + 3]) @ t[:3, :3],
                       t[:3, 3] + d[6 * s + 3: 6 * s + 6]) for s, t in enumerate((t_i, t_j))]
        numeric = error_vector(invert(moved[0]) @ moved[1], invert(t_i) @ t_j) / h
        assert np.allclose(numeric, jac[:, col], atol=1e-5), col  # O(h) of a unit Jacobian


def test_relative_covariance_with_the_reference_is_the_extrinsic_covariance():
    obs = observe(STEREO, STEREO_EXT, stereo_boards(), SIGMA_PX, 5)
    sol = calibrate_rig(STEREO, obs, free_intrinsics=False)
    assert np.allclose(sol.relative_covariance("left", "right"), sol.extrinsic_covariance["right"],
                       rtol=1e-12, atol=0)
    rot, trans = sol.relative_std("left", "right")
    assert rot == pytest.approx(sol.rotation_std_deg["right"], rel=1e-12)
    assert trans == pytest.approx(sol.translation_std_mm["right"], rel=1e-12)
    # right -> left: the same uncertainty seen from the other camera (rotation RMS unchanged)
    assert sol.relative_std("right", "left")[0] == pytest.approx(rot, rel=1e-9)
    assert np.all(sol.relative_covariance("left", "left") == 0)


# -- input, options, progress ------------------------------------------------------------------


def _stereo_obs():
    return observe(STEREO, STEREO_EXT, stereo_boards(n=4))


@pytest.mark.parametrize("change, message", [
    (lambda c, o: (c + [("third", STEREO[0][1])], o), r"cameras\['third'\]: no usable"),
    (lambda c, o: (c, o[:1] + [RigObservation(0, "right", "board", GRID, GRID[:-1, :2])]),
     r"observations\[1\]\.image_points: expected shape \(48, 2\).*got \(47, 2\)"),
    (lambda c, o: (c, [RigObservation(0, "left", "board", GRID[:, :2], GRID[:, :2])]),
     r"observations\[0\]\.object_points: expected shape \(N, 3\)"),
    (lambda c, o: (c, o + [RigObservation(0, "middle", "board", GRID, GRID[:, :2])]),
     r"observations\[\d+\]\.camera: unknown 'middle'; cameras: left, right"),
    (lambda c, o: (c, o + o[:1]), r"observations\[\d+\]: duplicate \(pose, camera, target\)"),
    (lambda c, o: (c + c[:1], o), r"cameras\[2\]: duplicate name 'left'"),
    (lambda c, o: ([("left", "kb4")], o), r"cameras\['left'\]: expected a camera of the registry"),
])
def test_bad_input_is_one_line_naming_the_field(change, message):
    cams, obs = change(list(STEREO), _stereo_obs())
    with pytest.raises(RigInputError, match=message) as err:
        calibrate_rig(cams, obs)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("kwargs, message", [
    ({"free_intrinsics": {"left": ["fx", "zoom"]}},
     r"free_intrinsics\['left'\]: unknown parameter"),
    ({"free_intrinsics": {"centre": True}}, r"free_intrinsics: unknown camera"),
    ({"loss": "l2"}, r"loss: must be one of"),
    ({"f_scale": 0.0}, r"f_scale: must be a finite number > 0"),
    ({"initial_extrinsics": {"right": np.eye(3)}}, r"initial_extrinsics\['right'\]: expected"),
    ({"initial_extrinsics": {"left": STEREO_EXT["right"]}}, r"must be the identity"),
])
def test_bad_option_is_one_line_naming_it(kwargs, message):
    with pytest.raises(RigInputError, match=message) as err:
        calibrate_rig(STEREO, _stereo_obs(), **kwargs)
    assert "\n" not in str(err.value)


def test_fixed_and_partly_free_intrinsics_stay_where_told():
    obs = observe(STEREO, STEREO_EXT, stereo_boards())
    start = perturbed(STEREO, np.random.default_rng(4))
    sol = calibrate_rig(start, obs, free_intrinsics={"right": ["fx", "fy", "cx", "cy"]})
    assert np.array_equal(sol.cameras["left"].params(), start[0][1].params())
    assert np.array_equal(sol.cameras["right"].params()[4:], start[1][1].params()[4:])
    assert sol.free == {"left": (), "right": ("fx", "fy", "cx", "cy")}
    assert set(sol.intrinsic_std["right"]) == {"fx", "fy", "cx", "cy"}
    assert sol.rms_px["left"] > 0.1  # wrong fixed intrinsics: the fit cannot be exact


def test_few_corners_are_ignored_and_listed_and_progress_is_reported():
    obs = _stereo_obs()
    few = obs[0].image_points.copy()
    few[3:] = np.nan
    obs[0] = RigObservation(obs[0].pose, obs[0].camera, obs[0].target, GRID, few)
    seen = []
    sol = calibrate_rig(STEREO, obs, progress=seen.append)
    assert sol.ignored == [(obs[0].pose, obs[0].camera, "board",
                            "3 seen corner(s), fewer than 4")]
    assert [it.iteration for it in seen] == list(range(1, sol.iterations + 1))
    assert all(b.cost <= a.cost for a, b in zip(seen, seen[1:], strict=False))


def test_a_robust_loss_keeps_the_extrinsic_through_outliers():
    obs = observe(STEREO, STEREO_EXT, stereo_boards(), SIGMA_PX, 11)
    bad = obs[3].image_points.copy()
    bad[:5] += 40.0  # five corners 40 px off
    obs[3] = RigObservation(obs[3].pose, obs[3].camera, obs[3].target, GRID, bad)
    plain = extrinsic_errors(calibrate_rig(STEREO, obs, free_intrinsics=False), STEREO_EXT)
    robust = extrinsic_errors(calibrate_rig(STEREO, obs, free_intrinsics=False, loss="cauchy"),
                              STEREO_EXT)
    assert robust["right"][1] < 0.5 * plain["right"][1]


def test_robust_pose_mean_ignores_an_outlier():
    rng = np.random.default_rng(5)
    truth = rigid(rodrigues(np.array([0.1, 0.2, -0.3])), np.array([0.06, 0.0, 0.01]))
    poses = [rigid(rodrigues(rng.normal(size=3) * 1e-3) @ truth[:3, :3],
                   truth[:3, 3] + rng.normal(size=3) * 1e-4) for _ in range(7)]
    poses.append(rigid(rodrigues(np.array([1.0, 0, 0])) @ truth[:3, :3], truth[:3, 3] + 0.2))
    mean = robust_pose_mean(np.stack(poses))
    assert rotation_error_deg(truth[:3, :3], mean[:3, :3]) < 0.1
    assert np.linalg.norm(mean[:3, 3] - truth[:3, 3]) < 1e-3
