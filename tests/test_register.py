"""Registration: transforms recovered from stakes, wrong stakes found, refusals, `fv register`."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
from conftest import SAMPLE_MODELS, shared_data
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import fv_bim.cli as cli
from fv_bim.register import RegistrationError, read_transform, register
from fv_bim.results import Registration
from fv_bim.stakes import StakeSighting, read_stakes
from fv_vision.capture import save_capture
from fv_vision.errors import FvWarning
from fv_vision.output import write_json
from fv_vision.sim import d455_intrinsics, paper_frame, pose_facing, simulate_capture


def rotation_from(quaternion) -> np.ndarray:
    w, x, y, z = np.asarray(quaternion) / np.linalg.norm(quaternion)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def transform(rotation, translation, scale=1.0) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = scale * rotation
    matrix[:3, 3] = translation
    return matrix


def apply(matrix, points) -> np.ndarray:
    return np.asarray(points) @ matrix[:3, :3].T + matrix[:3, 3]


def off_line(points) -> float:
    singular = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return singular[1] / math.sqrt(len(points))


def one_sentence(message: str) -> bool:
    return "\n" not in message and message.endswith(".") and ". " not in message


def looking_at_the_frames() -> np.ndarray:
    """Camera → project for a camera 2.5 m in front of the sample frames' face (README.md).

    The face's normal is (0.5, -0.866, 0) in the project frame; the camera looks back along
    it (its z), its x runs along the frame's width and its y points down.
    """
    forward = np.array([-0.5, math.sqrt(3) / 2, 0.0])
    right = np.array([math.sqrt(3) / 2, 0.5, 0.0])
    down = np.cross(forward, right)
    centre = np.array([12.0, 5.0, 3.0]) + 0.4 * right + [0.0, 0.0, 0.5]
    return transform(np.column_stack([right, down, forward]), centre - 2.5 * forward)


#: Where the camera sits: camera → project.
TRUE = looking_at_the_frames()


#: Stakes 1-3 m in front of the camera, spread so that any first three or more are not on one
#: line (camera frame, metres).
STAKES_IN_VIEW = np.array(
    [
        [-1.2, -0.8, 1.2],
        [1.2, -0.8, 2.8],
        [-1.2, 0.8, 2.8],
        [1.2, 0.8, 1.2],
        [0.0, -0.8, 2.0],
        [0.0, 0.8, 2.0],
        [-1.2, 0.0, 2.0],
        [1.2, 0.0, 2.0],
    ]
)


def staked(n: int, *, noise: float = 0.0015, seed: int = 4):
    """``n`` stakes in view, observed and surveyed with ``noise``: (camera, project) by name."""
    rng = np.random.default_rng(seed)
    camera = STAKES_IN_VIEW[:n] + rng.uniform(-0.1, 0.1, (n, 3))
    project = apply(TRUE, camera) + rng.normal(0.0, noise, (n, 3))
    camera = camera + rng.normal(0.0, noise, (n, 3))
    names = [f"S{i + 1}" for i in range(n)]
    return dict(zip(names, camera, strict=True)), dict(zip(names, project, strict=True))


def fits_without(camera, project, left_out: str, *, max_rms: float) -> bool:
    """Whether the stakes other than ``left_out`` fit one rigid motion within ``max_rms``."""
    try:
        register(
            {k: v for k, v in camera.items() if k != left_out},
            {k: v for k, v in project.items() if k != left_out},
            max_rms=max_rms,
            outlier=1.0,
        )
    except RegistrationError:
        return False
    return True


def assert_near_truth(fit: Registration, limit: float = 0.008) -> None:
    """The fit places points of the working volume (1-3 m in front) within ``limit``."""
    grid = np.stack(np.meshgrid([-1.0, 1.0], [-0.7, 0.7], [1.0, 3.0]), axis=-1).reshape(-1, 3)
    assert np.abs(apply(fit.matrix, grid) - apply(TRUE, grid)).max() < limit


# ----------------------------------------------------------------------------- the fit


@settings(max_examples=40, deadline=None)
@given(
    points=st.lists(st.tuples(*[st.floats(-2.0, 2.0)] * 3), min_size=3, max_size=8),
    quaternion=st.tuples(*[st.floats(-1.0, 1.0)] * 4),
    translation=st.tuples(*[st.floats(-50.0, 50.0)] * 3),
    scale=st.floats(0.5, 2.0),
    similarity=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_a_random_transform_is_recovered_from_3_to_8_stakes(
    points, quaternion, translation, scale, similarity, seed
):
    camera = np.array(points)
    assume(np.linalg.norm(quaternion) > 0.1)
    assume(off_line(camera) > 0.3)
    truth = transform(rotation_from(quaternion), translation, scale if similarity else 1.0)
    noise = 0.0005
    rng = np.random.default_rng(seed)
    names = [f"P{i}" for i in range(len(camera))]
    project = apply(truth, camera) + rng.normal(0.0, noise, camera.shape)
    fit = register(
        dict(zip(names, camera, strict=True)),
        dict(zip(names, project, strict=True)),
        similarity=similarity,
    )
    assert fit.rejected == ()
    assert max(fit.residuals.values()) < 8 * noise
    assert fit.rms < 4 * noise
    assert fit.scale == pytest.approx(scale if similarity else 1.0, rel=0.01)
    assert np.abs(apply(fit.matrix, camera) - apply(truth, camera)).max() < 8 * noise
    rotation = fit.matrix[:3, :3] / fit.scale
    assert np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-9)
    assert np.linalg.det(rotation) == pytest.approx(1.0)


def test_exact_stakes_give_the_exact_matrix_and_zero_residuals():
    camera, project = staked(5, noise=0.0)
    fit = register(camera, project)
    assert np.allclose(fit.matrix, TRUE, atol=1e-12)
    assert fit.rms < 1e-12 and set(fit.residuals) == set(camera)
    assert np.allclose(fit.to_camera(fit.to_project(camera["S1"])), camera["S1"])


def test_surveyed_stakes_that_were_not_observed_are_ignored():
    camera, project = staked(5)
    del camera["S5"]
    fit = register(camera, project)
    assert set(fit.residuals) == {"S1", "S2", "S3", "S4"}
    assert_near_truth(fit)


def test_a_similarity_is_fitted_only_when_asked():
    camera, project = staked(5, noise=0.0)
    scaled = {name: 1.01 * p for name, p in camera.items()}  # a depth scale error of 1 %
    fit = register(scaled, project, similarity=True)
    assert fit.scale == pytest.approx(1 / 1.01, rel=1e-9) and fit.rms < 1e-9
    assert register(scaled, project, max_rms=1.0).scale == 1.0


# ----------------------------------------------------------------------------- wrong stakes


@pytest.mark.parametrize("n", [4, 5, 6])
def test_a_ten_centimetre_typo_is_found_named_and_left_out(n):
    camera, project = staked(n)
    project["S2"] = project["S2"] + [0.0, 0.1, 0.0]
    with pytest.warns(
        FvWarning, match=r"stake S2 is left out .* 9\d\.\d mm|stake S2 .* 1\d\d\.\d mm"
    ):
        fit = register(camera, project)
    assert fit.rejected == ("S2",)
    assert fit.residuals["S2"] == pytest.approx(0.1, abs=0.01)
    assert fit.rms < 0.004
    assert_near_truth(fit)


@pytest.mark.parametrize("n", [4, 5, 6])
def test_an_observation_under_another_stakes_name_is_found(n):
    camera, project = staked(n + 1)
    other = f"S{n + 1}"  # surveyed, not in view ...
    del camera[other]
    camera[other] = camera.pop("S3")  # ... but the stake seen as S3 was written down as it
    assert len(camera) == n
    with pytest.warns(FvWarning, match=f"stake {other} is left out"):
        fit = register(camera, project)
    assert fit.rejected == (other,)
    assert_near_truth(fit)


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(5, 8),
    wrong=st.integers(0, 4),
    direction=st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    seed=st.integers(0, 2**16),
)
def test_a_typo_in_any_direction_among_five_or_more_stakes_is_found(n, wrong, direction, seed):
    assume(np.linalg.norm(direction) > 0.1)
    camera, project = staked(n, seed=seed)
    name = f"S{wrong + 1}"
    project[name] = project[name] + 0.1 * np.asarray(direction) / np.linalg.norm(direction)
    try:
        with pytest.warns(FvWarning, match=f"stake {name} is left out"):
            fit = register(camera, project)
    except RegistrationError as refused:
        # Refused only where the stakes truly cannot tell: some near-collinear three of them
        # leave a turn free that carries the typo, so leaving out another stake instead
        # fits (within the limit / 5 the refusal uses) as well. Never the wrong stake blamed.
        assert f" {name}," in f" {str(refused).split(' is wrong')[0]}," and "survey" in str(refused)
        rivals = [
            other
            for other in camera
            if other != name and fits_without(camera, project, other, max_rms=0.005)
        ]
        assert rivals, "refused although no other stake can be left out instead"
        return
    assert fit.rejected == (name,)
    assert_near_truth(fit)


def test_two_swapped_names_among_six_stakes_are_both_left_out():
    camera, project = staked(6)
    camera["S1"], camera["S4"] = camera["S4"], camera["S1"]
    with pytest.warns(FvWarning):
        fit = register(camera, project)
    assert sorted(fit.rejected) == ["S1", "S4"]
    assert_near_truth(fit)


def test_two_swapped_names_among_four_are_refused_not_guessed():
    camera, project = staked(4)
    camera["S1"], camera["S4"] = camera["S4"], camera["S1"]
    with pytest.raises(RegistrationError, match="RMS") as caught, warnings.catch_warnings():
        warnings.simplefilter("ignore", FvWarning)
        register(camera, project)
    assert one_sentence(str(caught.value))


def test_four_stakes_that_cannot_tell_which_is_wrong_are_refused():
    camera, project = staked(4, noise=0.0005)
    s1, s2, s3 = (project[n] for n in ("S1", "S2", "S3"))
    normal = np.cross(s2 - s1, s3 - s1)
    # Moved off the plane of S1, S2, S3, S2 keeps its distances to S1 and S3 (to 2 mm): the
    # triangle S1 S2 S3 agrees as well as S1 S3 S4 does.
    project["S2"] = s2 + 0.1 * normal / np.linalg.norm(normal)
    with pytest.raises(RegistrationError, match="one of the stakes S2, S4 is wrong") as caught:
        register(camera, project)
    assert one_sentence(str(caught.value))


def test_with_exactly_three_stakes_no_stake_is_judged():
    camera, project = staked(3)
    project["S2"] = project["S2"] + [0.0, 0.0, 0.012]
    with warnings.catch_warnings():
        warnings.simplefilter("error", FvWarning)
        fit = register(camera, project)
    assert fit.rejected == () and fit.rms > 0.003
    along = (project["S2"] - project["S1"]) / np.linalg.norm(project["S2"] - project["S1"])
    project["S2"] = project["S2"] + 0.1 * along  # a typo that changes a distance
    with pytest.raises(RegistrationError, match="RMS"), warnings.catch_warnings():
        warnings.simplefilter("error", FvWarning)
        register(camera, project)


def test_good_stakes_with_survey_noise_are_all_kept():
    for seed in range(20):
        camera, project = staked(6, noise=0.003, seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("error", FvWarning)
            assert register(camera, project).rejected == ()


def test_an_explicit_outlier_limit_is_used():
    camera, project = staked(5)
    project["S5"] = project["S5"] + [0.015, 0.0, 0.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error", FvWarning)
        assert register(camera, project).rejected == ()
    with pytest.warns(FvWarning, match="S5"):
        assert register(camera, project, outlier=0.008).rejected == ("S5",)


# ----------------------------------------------------------------------------- refusals


def test_fewer_than_three_stakes_are_refused():
    camera, project = staked(4)
    with pytest.raises(RegistrationError, match=r"only 2 stakes \(S1, S2\)") as caught:
        register({k: camera[k] for k in ("S1", "S2")}, project)
    assert one_sentence(str(caught.value))


def test_names_that_do_not_join_are_listed():
    camera, project = staked(4)
    camera["s3"] = camera.pop("S3")
    camera["X9"] = camera.pop("S4")
    with pytest.raises(
        RegistrationError, match=r"stakes s3, X9 are not among .*S1, S2, S3, S4"
    ) as e:
        register(camera, project)
    assert one_sentence(str(e.value))


def test_collinear_stakes_are_refused():
    along = np.linspace(0.0, 3.0, 4)[:, None] * [1.0, 0.5, 0.0] + [0.0, 0.0, 2.0]
    camera = {f"S{i}": p for i, p in enumerate(along)}
    project = {name: apply(TRUE, p) for name, p in camera.items()}
    project["S2"] = project["S2"] + [0.0, 0.0, 0.004]  # 4 mm off the line is still on it
    with pytest.raises(RegistrationError, match="lie on one line") as caught:
        register(camera, project)
    assert one_sentence(str(caught.value))


def test_a_fit_over_the_rms_limit_is_refused_with_the_rms_and_the_limit():
    camera, project = staked(5, noise=0.006)
    with pytest.raises(
        RegistrationError, match=r"RMS is \d+\.\d mm, over the limit of 5\.0 mm"
    ) as e:
        register(camera, project, max_rms=0.005)
    assert "worst stake is S" in str(e.value) and one_sentence(str(e.value))


@pytest.mark.parametrize("bad", [0.0, -0.01, math.nan, "0.02", True])
def test_a_limit_that_is_not_a_positive_length_is_refused(bad):
    camera, project = staked(4)
    with pytest.raises(RegistrationError, match="max_rms"):
        register(camera, project, max_rms=bad)


def test_a_point_that_is_not_three_numbers_is_refused():
    camera, project = staked(4)
    camera["S1"] = [1.0, math.nan, 2.0]
    with pytest.raises(RegistrationError, match="observed stake S1"):
        register(camera, project)


# ----------------------------------------------------------------------------- transform JSON


def test_the_transform_json_reads_back_as_written(tmp_path):
    camera, project = staked(5)
    fit = register(camera, project)
    path = write_json(tmp_path / "t.json", fit.to_json())
    again = read_transform(path)
    assert np.array_equal(again.matrix, fit.matrix) and again.rms == fit.rms
    assert again.residuals == fit.residuals and again.rejected == fit.rejected
    assert again.scale == pytest.approx(1.0, abs=1e-12)


def test_a_bare_similarity_matrix_reads_with_its_scale_and_no_rms(tmp_path):
    path = tmp_path / "bare.json"
    path.write_text(json.dumps(transform(TRUE[:3, :3], [1.0, 2.0, 3.0], 2.0).tolist()))
    fit = read_transform(path)
    assert fit.scale == pytest.approx(2.0) and math.isnan(fit.rms) and fit.residuals == {}


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("{not json", "is not JSON"),
        ('{"rms": 0.001}', 'has no "matrix"'),
        ("[[1, 0, 0], [0, 1, 0], [0, 0, 1]]", "not a 4x4"),
        (json.dumps(np.diag([1.0, 1.0, -1.0, 1.0]).tolist()), "mirrors"),
        (json.dumps([[1, 0.3, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), "not a rotation"),
        (json.dumps([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]), "last row"),
        (json.dumps({"matrix": np.eye(4).tolist(), "rms": -1}), '"rms"'),
    ],
)
def test_a_bad_transform_json_is_refused_naming_the_file(tmp_path, content, expected):
    path = tmp_path / "t.json"
    path.write_text(content)
    with pytest.raises(RegistrationError, match=expected) as caught:
        read_transform(path)
    assert str(caught.value).startswith(str(path)) and "\n" not in str(caught.value)


def test_a_missing_transform_file_is_refused(tmp_path):
    with pytest.raises(RegistrationError, match="no such file"):
        read_transform(tmp_path / "none.json")


# ----------------------------------------------------------------------------- fv register


def fv(*argv: str) -> int:
    """``fv`` in-process through its real entry point."""
    return cli.main(list(argv))


WALL_PIXELS = {
    "W1": (40.0, 30.0),
    "W2": (380.0, 25.0),
    "W3": (30.0, 210.0),
    "W4": (390.0, 215.0),
    "W5": (212.0, 120.0),
}


@pytest.fixture(scope="module")
def wall_scene(tmp_path_factory):
    """A square frame 1.5 m away before a wall at 2 m; stakes on the wall, surveyed exactly."""
    folder = tmp_path_factory.mktemp("wall")
    scene = simulate_capture(
        paper_frame("square"),
        pose_facing(1.5),
        frames=6,
        intrinsics=d455_intrinsics(424, 240),
        wall_distance=2.0,
        seed=5,
    )
    cam = scene.capture.intrinsics
    capture = save_capture(scene.capture, folder / "scan.npz")
    truth = {n: cam.rays(np.array(u), np.array(v)) * 2.0 for n, (u, v) in WALL_PIXELS.items()}
    rows = [
        f"{n},{x:.6f},{y:.6f},{z:.6f}"
        for n, (x, y, z) in ((n, apply(TRUE, p)) for n, p in truth.items())
    ]
    (folder / "stakes.csv").write_text("name,x,y,z\n" + "\n".join(rows) + "\n")
    obs = [f"{n},{u},{v}" for n, (u, v) in WALL_PIXELS.items()]
    (folder / "obs.csv").write_text("name,u,v\n" + "\n".join(obs) + "\n")
    assert all(scene.surface[int(v), int(u)] == 1 for u, v in WALL_PIXELS.values())
    return folder, capture


def test_fv_register_prints_the_fit_and_writes_the_transform(wall_scene, capsys):
    folder, capture = wall_scene
    out = folder / "transform.json"
    status = fv(
        "register",
        str(capture),
        "--stakes",
        str(folder / "stakes.csv"),
        "--obs",
        str(folder / "obs.csv"),
        "--json",
        str(out),
    )
    printed = capsys.readouterr().out
    assert status == 0
    assert "5 of 5 stakes used, rigid, RMS" in printed and "W5" in printed
    fit = read_transform(out)
    assert f"the stakes' sigmas predict {1000 * fit.predicted_rms:.1f} mm" in printed
    assert fit.rms < 0.005
    assert_near_truth(fit, limit=0.01)


def test_fv_register_marks_a_rejected_stake(wall_scene, tmp_path, capsys):
    folder, capture = wall_scene
    stakes = read_stakes(folder / "stakes.csv")
    stakes["W2"] = stakes["W2"] + [0.1, 0.0, 0.0]
    rows = [f"{n},{x},{y},{z}" for n, (x, y, z) in stakes.items()]
    (tmp_path / "typo.csv").write_text("name,x,y,z\n" + "\n".join(rows) + "\n")
    status = fv(
        "register",
        str(capture),
        "--stakes",
        str(tmp_path / "typo.csv"),
        "--obs",
        str(folder / "obs.csv"),
    )
    captured = capsys.readouterr()
    assert status == 0
    assert "4 of 5 stakes used" in captured.out
    assert [line.split()[0] for line in captured.out.splitlines() if "rejected" in line] == ["W2"]
    assert "warning: stake W2 is left out" in captured.err


def test_fv_register_uses_the_models_stakes_and_camera_observations(tmp_path, capsys):
    stakes = read_stakes(SAMPLE_MODELS / "square_extrusion_stakes.csv")
    inverse = np.linalg.inv(TRUE)
    rows = [
        f"{n},{x:.6f},{y:.6f},{z:.6f}"
        for n, (x, y, z) in ((n, apply(inverse, p)) for n, p in stakes.items())
    ]
    (tmp_path / "obs.csv").write_text("name,x,y,z\n" + "\n".join(rows) + "\n")
    _, capture = (
        None,
        save_capture(
            simulate_capture(
                paper_frame("square"),
                pose_facing(1.5),
                frames=1,
                intrinsics=d455_intrinsics(106, 60),
                noise=False,
            ).capture,
            tmp_path / "scan.npz",
        ),
    )
    status = fv(
        "register",
        str(capture),
        "--model",
        str(SAMPLE_MODELS / "square_extrusion.ifc"),
        "--obs",
        str(tmp_path / "obs.csv"),
        "--json",
        str(tmp_path / "t.json"),
    )
    assert status == 0 and "5 of 5 stakes used" in capsys.readouterr().out
    assert np.allclose(read_transform(tmp_path / "t.json").matrix, TRUE, atol=2e-6)


def test_fv_register_reads_map_stakes_through_the_models_map_conversion(tmp_path, capsys):
    import ifcopenshell.util.geolocation as geolocation

    from fv_bim.model import open_model

    path = shared_data("ifc/IOS_bonsai-test_geolocation-mapconversion-angle.ifc")
    ifc = open_model(path).file
    camera, project = staked(4, noise=0.0)
    rows, obs = [], []
    for name in camera:
        e, n, h = geolocation.auto_xyz2enh(ifc, *(project[name] * 1000.0))  # map unit: mm
        rows.append(f"{name},{e:.3f},{n:.3f},{h:.3f}")
        obs.append(f"{name},{','.join(f'{c:.6f}' for c in camera[name])}")
    (tmp_path / "map.csv").write_text("name,x,y,z\n" + "\n".join(rows) + "\n")
    (tmp_path / "obs.csv").write_text("name,x,y,z\n" + "\n".join(obs) + "\n")
    capture = save_capture(
        simulate_capture(
            paper_frame("square"),
            pose_facing(1.5),
            frames=1,
            intrinsics=d455_intrinsics(106, 60),
            noise=False,
        ).capture,
        tmp_path / "scan.npz",
    )
    status = fv(
        "register",
        str(capture),
        "--stakes",
        str(tmp_path / "map.csv"),
        "--stakes-crs",
        "map",
        "--model",
        str(path),
        "--obs",
        str(tmp_path / "obs.csv"),
        "--json",
        str(tmp_path / "t.json"),
    )
    assert status == 0, capsys.readouterr().err
    assert np.allclose(read_transform(tmp_path / "t.json").matrix, TRUE, atol=1e-5)


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (lambda f: ["--obs", str(f / "missing.csv")], "missing.csv: no such file"),
        (lambda f: ["--json", str(f / "no" / "t.json")], "output folder"),
        (lambda f: ["--max-rms", "0.0001"], "over the limit of 0.1 mm"),
        (lambda f: ["--stakes-crs", "map"], "--stakes-crs map needs --model"),
        (lambda f: ["--max-rms", "-1"], "--max-rms -1: expected a positive length"),
    ],
)
def test_fv_register_refuses_bad_input_with_one_sentence_and_exit_2(
    wall_scene, capsys, change, expected
):
    folder, capture = wall_scene
    base = {"--stakes": str(folder / "stakes.csv"), "--obs": str(folder / "obs.csv")}
    extra = change(folder)
    base.update(dict(zip(extra[::2], extra[1::2], strict=True)))
    status = fv("register", str(capture), *[item for pair in base.items() for item in pair])
    err = capsys.readouterr().err
    assert status == 2
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and expected in lines[0] and "Traceback" not in err
    assert not (folder / "no").exists()


def test_fv_register_refuses_a_capture_whose_intrinsics_do_not_fit(tmp_path, capsys, wall_scene):
    folder, capture = wall_scene
    with np.load(capture) as data:
        arrays = dict(data)
    arrays["ppx"] = np.float64(900.0)
    np.savez_compressed(tmp_path / "bad.npz", **arrays)
    status = fv(
        "register",
        str(tmp_path / "bad.npz"),
        "--stakes",
        str(folder / "stakes.csv"),
        "--obs",
        str(folder / "obs.csv"),
    )
    assert status == 2 and "principal point" in capsys.readouterr().err


def test_fv_register_runs_as_a_subprocess(wall_scene):
    folder, capture = wall_scene
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "fv_bim.cli",
            "register",
            str(capture),
            "--stakes",
            str(folder / "stakes.csv"),
            "--obs",
            str(folder / "obs.csv"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "RMS" in done.stdout


# ----------------------------------------------------------------------------- pixels and depths

#: A D455-like camera for the sightings tests (848 x 480, fx 428 px).
CAM = d455_intrinsics(848, 480)


def sighted(
    n: int = 4,
    *,
    sigma_px: float = 0.0,
    sigma_depth: float = 0.0,
    sigma_survey: float = 0.0,
    seed: int = 4,
    depth_scale: float = 1.0,
):
    """``n`` stakes in view seen as pixels with depths and surveyed, each with the given noise:
    (sightings, project points) by name. The sightings state the standard deviations (1 px,
    3 mm where no noise is drawn) so that the fit is weighed as a real one would be."""
    rng = np.random.default_rng(seed)
    camera = STAKES_IN_VIEW[:n] + rng.uniform(-0.1, 0.1, (n, 3))
    project = apply(TRUE, camera) + rng.normal(0.0, sigma_survey, (n, 3))
    pixels = CAM.project(camera) + rng.normal(0.0, sigma_px, (n, 2))
    depths = depth_scale * camera[:, 2] + rng.normal(0.0, sigma_depth, n)
    names = [f"S{i + 1}" for i in range(n)]
    seen = {
        name: StakeSighting(
            pixel=pixel,
            point=CAM.deproject(*pixel, depth),
            sigma_px=sigma_px or 1.0,
            sigma_depth=sigma_depth or 0.003,
        )
        for name, pixel, depth in zip(names, pixels, depths, strict=True)
    }
    return seen, dict(zip(names, project, strict=True))


@pytest.mark.parametrize("n", [3, 4, 6])
def test_sightings_without_noise_give_the_exact_pose_from_three_stakes_on(n):
    seen, project = sighted(n)
    fit = register(seen, project, intrinsics=CAM)
    assert np.allclose(fit.matrix, TRUE, atol=1e-9)
    assert fit.rms < 1e-9 and fit.rejected == () and fit.scale == 1.0
    assert fit.covariance.shape == (6, 6)
    assert np.all(np.linalg.eigvalsh(fit.covariance) > 0)
    assert 0.0 < fit.predicted_rms < 0.02


def test_a_depth_scale_error_is_taken_up_by_a_similarity_of_sightings():
    seen, project = sighted(5, depth_scale=1.01)
    fit = register(seen, project, intrinsics=CAM, similarity=True)
    assert fit.scale == pytest.approx(1 / 1.01, rel=1e-9) and fit.rms < 1e-9
    assert fit.covariance.shape == (7, 7)


def test_a_typo_among_sightings_is_found_named_and_left_out():
    seen, project = sighted(5, sigma_px=0.5, sigma_depth=0.002, sigma_survey=0.002)
    project["S2"] = project["S2"] + [0.0, 0.1, 0.0]
    with pytest.warns(FvWarning, match=r"stake S2 is left out"):
        fit = register(seen, project, intrinsics=CAM)
    assert fit.rejected == ("S2",)
    assert fit.residuals["S2"] == pytest.approx(0.1, abs=0.015)
    assert_near_truth(fit)


def test_sightings_weigh_pixels_over_a_poor_depth():
    # Depths 2 cm off at random but honestly stated as such: the fit leans on the pixels and
    # places the working volume far better than a fit of the deprojected points can.
    worse = []
    for seed in range(5):
        seen, project = sighted(6, sigma_px=0.3, sigma_depth=0.02, seed=seed)
        weighed = register(seen, project, intrinsics=CAM, max_rms=0.1)
        points = register({n: s.point for n, s in seen.items()}, project, max_rms=0.1)
        grid = STAKES_IN_VIEW
        errors = [
            np.abs(apply(f.matrix, grid) - apply(TRUE, grid)).max() for f in (weighed, points)
        ]
        worse.append(errors[1] / errors[0])
    assert np.median(worse) > 2


def mahalanobis2(error: np.ndarray, covariance: np.ndarray) -> float:
    """The squared Mahalanobis distance of ``error`` under ``covariance``: chi² with 3 degrees
    of freedom when the covariance is right (mean 3; 7.81 bounds 95 %)."""
    return float(error @ np.linalg.solve(covariance, error))


@pytest.mark.parametrize("kind", ["sightings", "points"])
def test_the_covariance_and_the_predicted_rms_match_a_monte_carlo(kind):
    runs, distances, rms, predicted = 200, [], [], []
    target = np.array([0.2, -0.1, 1.0])  # a point of the frame, 1 m in front of the camera
    for seed in range(runs):
        if kind == "sightings":
            seen, project = sighted(
                4, sigma_px=1.0, sigma_depth=0.003, sigma_survey=0.002, seed=seed
            )
            fit = register(seen, project, intrinsics=CAM)
        else:
            camera, project = staked(4, noise=0.003, seed=seed)
            fit = register(camera, project, sigma_point=0.003, sigma_survey=0.003)
        error = fit.to_project(target) - apply(TRUE, target)
        distances.append(mahalanobis2(error, fit.point_covariance(target)))
        rms.append(fit.rms)
        predicted.append(fit.predicted_rms)
    assert np.mean(np.array(distances) <= 7.8147) >= 0.88  # the 95 % ellipsoid holds ~95 %
    assert 2.2 <= np.mean(distances) <= 3.8  # near 3: neither too small nor too large
    ratio = math.sqrt(np.mean(np.square(rms)) / np.mean(np.square(predicted)))
    assert 0.85 <= ratio <= 1.15


def test_the_camera_frame_covariance_is_the_project_frames_turned():
    seen, project = sighted(4, sigma_px=1.0, sigma_depth=0.003, sigma_survey=0.002)
    fit = register(seen, project, intrinsics=CAM)
    camera = np.array([[0.2, -0.1, 1.0], [-0.4, 0.3, 2.5]])
    in_project = fit.point_covariance(camera)
    in_camera = fit.camera_point_covariance(fit.to_project(camera))
    rotation = fit.matrix[:3, :3]
    assert in_project.shape == in_camera.shape == (2, 3, 3)
    assert np.allclose(in_camera, rotation.T @ in_project @ rotation, rtol=1e-6, atol=1e-12)


def test_sightings_need_the_intrinsics_and_cannot_be_mixed_with_points():
    seen, project = sighted(4)
    with pytest.raises(RegistrationError, match="need the capture's Intrinsics") as caught:
        register(seen, project)
    assert one_sentence(str(caught.value))
    seen["S1"] = seen["S1"].point
    with pytest.raises(RegistrationError, match="mix sightings") as caught:
        register(seen, project, intrinsics=CAM)
    assert one_sentence(str(caught.value))


@pytest.mark.parametrize("name", ["sigma_survey", "sigma_point"])
def test_a_standard_deviation_that_is_not_a_positive_length_is_refused(name):
    camera, project = staked(4)
    with pytest.raises(RegistrationError, match=name):
        register(camera, project, **{name: 0.0})


def test_the_transform_json_carries_the_covariance_and_reads_without_it(tmp_path):
    seen, project = sighted(4, sigma_px=1.0, sigma_depth=0.003, sigma_survey=0.002)
    fit = register(seen, project, intrinsics=CAM)
    path = write_json(tmp_path / "t.json", fit.to_json())
    again = read_transform(path)
    assert np.array_equal(again.covariance, fit.covariance)
    assert again.predicted_rms == fit.predicted_rms
    payload = json.loads(path.read_text())
    del payload["covariance"], payload["predicted_rms"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(payload))
    before = read_transform(old)
    assert before.covariance is None and math.isnan(before.predicted_rms)
    assert "covariance" not in before.to_json() and "predicted_rms" not in before.to_json()
    with pytest.raises(RegistrationError, match="no covariance") as caught:
        before.point_covariance(np.array([0.0, 0.0, 1.0]))
    assert one_sentence(str(caught.value))


@pytest.mark.parametrize(
    "covariance",
    [np.eye(5).tolist(), (np.eye(6) - 2 * np.diag([1, 0, 0, 0, 0, 0])).tolist(), "big", [[1, 2]]],
)
def test_a_bad_covariance_in_a_transform_json_is_refused(tmp_path, covariance):
    path = tmp_path / "t.json"
    path.write_text(json.dumps({"matrix": np.eye(4).tolist(), "covariance": covariance}))
    with pytest.raises(RegistrationError, match='"covariance" is not a symmetric') as caught:
        read_transform(path)
    assert str(caught.value).startswith(str(path)) and one_sentence(str(caught.value))


def test_fv_register_weighs_pixels_and_writes_the_covariance(wall_scene):
    folder, capture = wall_scene
    fv(
        "register",
        str(capture),
        "--stakes",
        str(folder / "stakes.csv"),
        "--obs",
        str(folder / "obs.csv"),
        "--json",
        str(folder / "weighed.json"),
    )
    fit = read_transform(folder / "weighed.json")
    assert fit.covariance.shape == (6, 6) and 0.0005 < fit.predicted_rms < 0.02
    centre = np.array([0.0, 0.0, 1.5])
    error = np.linalg.norm(fit.to_project(centre) - apply(TRUE, centre))
    assert error < 3 * math.sqrt(np.trace(fit.point_covariance(centre)))
