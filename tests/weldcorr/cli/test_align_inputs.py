"""``weldcorr align`` with the files an integrator brings: scene units, intrinsics (depth images,
unorganized clouds projected back), rosbag2 topics, sample models, a rounded calibration and
the aligned model written out; which path ran is in the JSON's ``inputs``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.weldcorr.registration.synthetic import vertex_errors
from tests.weldcorr.sources._writers import (
    write_intrinsics,
    write_organized_pcd,
    write_ply,
    write_pointcloud2_bag,
)
from weldcorr.cli import main


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from cad.scene import displacement, write_scene

    C = displacement(0.025, 0.01, 0.0, math.radians(-7.0), (0.8, 0.0, 0.0))
    return write_scene(tmp_path_factory.mktemp("inputs") / "scene", part="bracket", C=C,
                       n_frames=5, seed=8)


def _frames(scene):
    return [np.load(f) for f in sorted(scene.glob("frame_*.npy"))]


def _truth(scene):
    return np.array(json.loads((scene / "ground_truth.json").read_text())["matrix"])


def _align(capsys, args):
    code = main(["align", *args, "--json"])
    captured = capsys.readouterr()
    data = json.loads(captured.out) if captured.out.strip() else None
    return code, data, captured.err


def _accepted_near_truth(scene, data, max_mm=2.0):
    from cad.mesh import load_mesh

    assert data["accepted"] is True, data["reasons"]
    V = np.asarray(load_mesh(scene / "model.stl").vertices)
    err = vertex_errors(V, _truth(scene), np.array(data["correction"]["matrix"])) * 1e3
    assert err.max() < max_mm


def test_unorganized_ply_is_projected_with_intrinsics_and_said_so(scene, tmp_path, capsys):
    plys = [write_ply(tmp_path / f"f{i}.ply", f) for i, f in enumerate(_frames(scene))]
    base = ["--model", str(scene / "model.stl"), "--calibration", str(scene / "calibration.json")]
    base += [a for p in plys for a in ("--scene", str(p))]
    code, data, err = _align(capsys, [*base, "--intrinsics",
                                      str(write_intrinsics(tmp_path / "intr.json"))])
    assert code == 0 and data["inputs"]["scene"]["layout"] == "projected"
    assert data["inputs"]["scene"]["shape"] == [424, 512, 3]
    assert data["quality"]["free_space"] is not None  # the see-through check ran
    _accepted_near_truth(scene, data)
    assert "reduced path" not in err
    # without intrinsics: the reduced path, named on stderr and in the JSON
    cfg = tmp_path / "fast.toml"
    cfg.write_text('[registration.global_init]\nmode = "never"\n')
    one = ["--model", str(scene / "model.stl"), "--calibration",
           str(scene / "calibration.json"), "--scene", str(plys[0])]
    code, data, err = _align(capsys, [*one, "--config", str(cfg)])
    assert data["inputs"]["scene"]["layout"] == "unorganized"
    assert data["quality"]["free_space"] is None
    assert "unorganized frames take the reduced path" in err and "--intrinsics" in err


def test_millimetre_pcd_is_bad_input_naming_the_flag_and_reads_with_it(scene, tmp_path,
                                                                       capsys):
    pcds = [write_organized_pcd(tmp_path / f"f{i}.pcd", f, scale=1000.0)
            for i, f in enumerate(_frames(scene))]
    args = ["--model", str(scene / "model.stl"), "--calibration", str(scene / "calibration.json")]
    args += [a for p in pcds for a in ("--scene", str(p))]
    code, data, err = _align(capsys, args)
    assert code == 2 and data is None
    assert "--scene-units mm" in err and "Traceback" not in err and len(err.splitlines()) == 1
    code, data, err = _align(capsys, [*args, "--scene-units", "mm"])
    assert code == 0 and data["inputs"]["scene"] == {
        "frames": 5, "layout": "organized", "units": "mm", "shape": [424, 512, 3],
        "median_distance_m": data["inputs"]["scene"]["median_distance_m"]}
    assert 0.5 < data["inputs"]["scene"]["median_distance_m"] < 1.5
    _accepted_near_truth(scene, data)


def test_forgotten_calibration_is_bad_input(scene, capsys):
    code, data, err = _align(capsys, ["--model", str(scene / "model.stl"),
                                      "--scene", str(scene / "frame_000.npy")])
    assert code == 2 and data is None
    assert "need --calibration" in err and "Traceback" not in err


@pytest.mark.parametrize("name", ["bracket", "flange", "tunnel"])
def test_sample_model_names_and_the_bare_name_hint(capsys, name):
    code, _, err = _align(capsys, ["--model", name, "--scene", "nothing.npy"])
    assert code == 2 and f"--model sample:{name}" in err


@pytest.mark.parametrize("model", ["sample:wheel", "wheel"])
def test_an_unknown_sample_name_lists_the_known_ones(capsys, model):
    from cad.parts import ALL_PARTS

    code, _, err = _align(capsys, ["--model", model, "--scene", "nothing.npy"])
    assert code == 2 and "wheel" in err and "Traceback" not in err
    assert all(name in err for name in ALL_PARTS)


@pytest.mark.parametrize("folder", [False, True])
def test_topic_without_a_rosbag_is_bad_input(scene, capsys, folder):
    frames = [str(scene)] if folder else [str(scene / "frame_000.npy"), "--calibration",
                                          str(scene / "calibration.json")]
    code, data, err = _align(capsys, ["--model", "sample:bracket", "--scene", *frames,
                                      "--topic", "/cam/depth/points"])
    assert code == 2 and data is None and "Traceback" not in err
    assert "--topic /cam/depth/points" in err and "rosbag2" in err


def test_a_model_read_in_the_wrong_unit_is_named(scene, capsys):
    """The bracket's STL (millimetres) read as centimetres: refused, and the unit is named."""
    args = ["--model", str(scene / "model.stl"), "--model-units", "cm", "--scene", str(scene)]
    code, data, err = _align(capsys, args)
    assert code == 3 and not data["accepted"]
    assert "may be in millimetres, not centimetres" in err and "--model-units" in err
    hint = data["inputs"]["model_units_hint"]
    assert (hint["given"], hint["likely"]) == ("cm", "mm")
    assert hint["points_likely"] > 10 * max(hint["points_given"], 1)
    assert data["inputs"]["model_units"] == "cm"


def test_a_wrong_unit_without_calibration_is_bad_input_naming_the_unit(scene, tmp_path, capsys):
    """Frames in the base frame, no --calibration, model read in inches: exit 2 naming the unit,
    not the forgotten calibration."""
    T = np.array(json.loads((scene / "calibration.json").read_text())["matrix"])
    f = _frames(scene)[0]
    base = tmp_path / "base.npy"
    np.save(base, (f.reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]).reshape(f.shape))
    code, _, err = _align(capsys, ["--model", str(scene / "model.stl"), "--model-units", "in",
                                   "--scene", str(base)])
    assert code == 2 and "may be in millimetres, not inches" in err
    assert "calibration" not in err


def test_a_missing_part_gets_no_unit_hint(tmp_path, capsys):
    from cad.scene import write_scene

    folder = write_scene(tmp_path / "missing", part="bracket", missing_part=True, n_frames=1,
                         seed=2)
    code, data, err = _align(capsys, ["--scene", str(folder)])
    assert code == 3 and data["inputs"]["model_units_hint"] is None
    assert "may be in" not in err


def test_a_benchmark_part_is_a_sample_model(tmp_path, capsys):
    """``--model sample:tunnel`` (a camera-benchmark part) aligns like the cell's sample parts."""
    from cad.parts import sample_part_path
    from cad.scene import displacement, write_scene

    C = displacement(0.01, -0.005, 0.0, math.radians(3.0), (0.8, 0.0, 0.0))
    scene = write_scene(tmp_path / "tunnel", part="tunnel", C=C, n_frames=2, seed=4)
    code, data, err = _align(capsys, ["--model", "sample:tunnel", "--scene", str(scene)])
    assert code in (0, 3), err
    assert data["inputs"]["model"] == str(sample_part_path("tunnel"))


def test_rosbag_topic_sample_model_rounded_calibration_and_aligned_out(scene, tmp_path,
                                                                       capsys):
    pytest.importorskip("rosbags", reason="ROS 2 bags need weldcorr[files]")
    bag = write_pointcloud2_bag(tmp_path / "bag", _frames(scene), topic="/cam/depth/points",
                                extra_topic="/cam/other")
    T = np.array(json.loads((scene / "calibration.json").read_text())["matrix"])
    rounded = tmp_path / "calib5.json"
    rounded.write_text(json.dumps({"matrix": np.round(T, 5).tolist()}))
    out = tmp_path / "aligned.ply"
    code, data, err = _align(capsys, [
        "--model", "sample:bracket", "--scene", str(bag), "--topic", "/cam/depth/points",
        "--calibration", str(rounded), "--aligned-out", str(out)])
    assert code == 0, err
    _accepted_near_truth(scene, data)
    assert data["inputs"]["scene"]["frames"] == 5
    assert data["inputs"]["scene"]["layout"] == "organized"
    repaired = data["inputs"]["calibration"]["repaired"]
    assert repaired is not None and repaired["orthonormal_error"] > 1e-6
    assert "re-orthonormalized" in err
    # the aligned model is the sample mesh moved by the correction, in metres
    import trimesh

    from cad.mesh import load_mesh
    from cad.parts import sample_part_path

    assert data["inputs"]["aligned_out"] == str(out)
    moved = trimesh.load(out, process=False)
    nominal = load_mesh(sample_part_path("bracket"))
    C = np.array(data["correction"]["matrix"])
    want = nominal.vertices @ C[:3, :3].T + C[:3, 3]
    np.testing.assert_allclose(np.asarray(moved.vertices), want, atol=1e-6)


def test_depth_png_frames_with_intrinsics(scene, tmp_path, capsys):
    from PIL import Image

    args = ["--model", str(scene / "model.stl"), "--calibration", str(scene / "calibration.json"),
            "--intrinsics", str(write_intrinsics(tmp_path / "intr.json"))]
    for i, f in enumerate(_frames(scene)):
        z = np.where(np.isfinite(f[..., 2]), np.rint(f[..., 2] * 1000.0), 0).astype(np.uint16)
        Image.fromarray(z).save(tmp_path / f"depth{i}.png")
        args += ["--scene", str(tmp_path / f"depth{i}.png")]
    code, data, err = _align(capsys, args)
    assert code == 0, err
    assert data["inputs"]["scene"]["layout"] == "organized"
    _accepted_near_truth(scene, data)
    assert "--intrinsics is not used" not in err  # the depth images needed them


def test_intrinsics_with_organized_point_grids_is_said_to_be_unused(scene, tmp_path, capsys):
    cfg = tmp_path / "fast.toml"
    cfg.write_text('[registration.global_init]\nmode = "never"\n')
    args = ["--model", str(scene / "model.stl"), "--calibration", str(scene / "calibration.json"),
            "--scene", str(scene / "frame_000.npy"), "--config", str(cfg),
            "--intrinsics", str(write_intrinsics(tmp_path / "intr.json"))]
    _, data, err = _align(capsys, args)
    assert data["inputs"]["scene"]["layout"] == "organized"
    assert "--intrinsics is not used: the frames are organized point grids" in err


def test_kuka_form_calibration_gives_the_matrix_files_correction(scene, tmp_path, capsys):
    from weldcorr.kuka import kuka_from_matrix

    T = np.array(json.loads((scene / "calibration.json").read_text())["matrix"])
    kuka = tmp_path / "calib_kuka.json"
    kuka.write_text(json.dumps({"kuka": kuka_from_matrix(T).as_dict()}))
    frames = ["--scene", str(scene / "frame_000.npy"), "--scene", str(scene / "frame_001.npy"),
              "--scene", str(scene / "frame_002.npy"), "--model", str(scene / "model.stl")]
    _, by_matrix, _ = _align(capsys, [*frames, "--calibration", str(scene / "calibration.json")])
    code, by_kuka, err = _align(capsys, [*frames, "--calibration", str(kuka)])
    assert code == 0, err
    assert by_kuka["inputs"]["calibration"]["repaired"] is None
    np.testing.assert_allclose(by_kuka["correction"]["matrix"], by_matrix["correction"]["matrix"],
                               atol=1e-6)
    _accepted_near_truth(scene, by_kuka)
